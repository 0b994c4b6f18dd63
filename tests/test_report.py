"""The review's export: every file written and read back, the report's rows and summary, atomicity, the CLI."""

import csv
import json
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

import fact.io.export
import factviz.report as report
from fact.cliutil import run_app
from fact.errors import FactError
from fact.geometry import from_xyz_rpy, relative
from fact.io.export import merged_map
from fact.io.g2o import read_g2o
from fact.io.kitti_poses import read_kitti_poses
from fact.io.pointcloud import read_pcd, read_ply
from fact.io.scene import Edge, Scan, Scene, odometry_edges, save_scene
from fact.io.tum import read_tum
from fact.sensors import HDL32E
from fact.verdicts import predictions_json, summarise, write_predictions
from factviz.cli import app
from factviz.report import export_review, summary
from factviz.review import Proposal, Review

N = 6
BAD = 2  # the odometry edge made wrong
LOOP = N - 1  # index of the (wrong) loop closure among the edges
NAMES = ("ply", "pcd", "kitti", "tum", "g2o", "csv", "json")


def _world(rng: np.random.Generator) -> np.ndarray:
    """Points on a ground plane and the faces of three boxes."""
    ground = np.column_stack([rng.uniform(-10, 25, 6000), rng.uniform(-12, 12, 6000), np.full(6000, -1.7)])
    boxes = []
    for cx, cy in ((3.0, 6.0), (10.0, -5.0), (17.0, 4.0)):
        u, v = rng.uniform(-1.5, 1.5, (2, 1500))
        face = rng.integers(0, 4, 1500)
        x = np.where(face < 2, cx + np.where(face == 0, -1.5, 1.5), cx + u)
        y = np.where(face < 2, cy + u, cy + np.where(face == 2, -1.5, 1.5))
        boxes.append(np.column_stack([x, y, v]))
    return np.concatenate([ground, *boxes])


def _scene(gt: bool = True) -> Scene:
    rng = np.random.default_rng(0)
    world = _world(rng)
    truth = np.stack([from_xyz_rpy(3.0 * k, 0.2 * k, 0, 0, 0, 0.03 * k) for k in range(N)])
    scans = []
    for T in truth:
        local = (world - T[:3, 3]) @ T[:3, :3]  # world points in the sensor frame
        keep = np.linalg.norm(local[:, :2], axis=1) < 15
        scans.append(Scan(local[keep][rng.permutation(keep.sum())[:3000]].astype(np.float32)))
    edges = odometry_edges(truth)
    edges[BAD].T = edges[BAD].T @ from_xyz_rpy(0.6, -0.3, 0, 0, 0, 0.03)
    edges.append(Edge(0, N - 1, relative(truth[0], truth[-1]) @ from_xyz_rpy(1.0, 0.5, 0, 0, 0, 0.1), "loop"))
    poses = truth.copy()
    for e in edges[: N - 1]:
        poses[e.source] = poses[e.target] @ e.T
    return Scene(scans, poses, edges, HDL32E, truth if gt else None, "report-test")


def _pred(e: Edge, cls: int):
    p = np.full(5, 0.025)
    p[cls] = 0.9
    return summarise(p, e.target, e.source, e.kind)


def _preds(scene: Scene):
    return [_pred(e, 4 if k in (BAD, LOOP) else 0) for k, e in enumerate(scene.edges)]


def _review_actions(r: Review) -> None:
    """Reject the wrong loop, snap the wrong odometry edge to the truth, accept edge 0."""
    r.reject(LOOP)
    T = r.scene.gt_relative(r.states[BAD].edge)
    r.apply(Proposal(BAD, "snap", T, _pred(r.states[BAD].edge, 0), r.states[BAD].revision))
    r.accept(0)


@pytest.fixture
def reviewed() -> Review:
    scene = _scene()
    r = Review(scene, _preds(scene))
    _review_actions(r)
    return r


def _contents(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_every_file_is_written_and_reads_back(reviewed, tmp_path):
    files = export_review(reviewed, tmp_path / "exp", voxel_m=0.3)
    assert set(files) == set(NAMES) and all(p.is_file() and p.parent == tmp_path / "exp" for p in files.values())
    ref, _ = merged_map(reviewed.scene, 0.3, reviewed.poses)
    ply, pcd = read_ply(files["ply"]), read_pcd(files["pcd"])
    np.testing.assert_array_equal(ply.points, ref)
    np.testing.assert_allclose(pcd.points, ref, atol=1e-4)
    assert np.array_equal(read_kitti_poses(files["kitti"]), reviewed.poses)
    np.testing.assert_allclose(read_tum(files["tum"])[1], reviewed.poses, atol=1e-12)
    graph = read_g2o(files["g2o"])
    np.testing.assert_allclose(np.stack([graph.vertices[i] for i in range(N)]), reviewed.poses, atol=1e-12)
    keys = [(a, b) for a, b, _, _ in graph.edges]
    assert keys == [(i, i + 1) for i in range(N - 1)]  # the rejected loop is left out of the graph
    np.testing.assert_allclose(graph.edges[BAD][2], reviewed.scene.gt_relative(reviewed.states[BAD].edge), atol=1e-12)
    assert [p.name for p in (tmp_path).iterdir()] == ["exp"]  # no temporary folder left


def test_the_report_has_one_row_per_edge(reviewed, tmp_path):
    files = export_review(reviewed, tmp_path / "exp")
    with open(files["csv"], newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    probs = [f"p{c}_{w}" for w in ("before", "after") for c in range(5)]
    expected = ["edge", "target", "source", "kind", "status", "action", "change_m", "change_deg", "class_before",
                "expected_error_before_m", "class_after", "expected_error_after_m", "unscorable_before",
                "unscorable_after", "true_epsilon_before_m",
                "true_class_before", "true_epsilon_after_m", "true_class_after"]  # fmt: skip
    assert sorted(reader.fieldnames) == sorted(expected + probs)
    assert len(rows) == len(reviewed) == N
    assert [r["status"] for r in rows] == ["accepted", "unreviewed", "fixed", "unreviewed", "unreviewed", "rejected"]
    assert [r["action"] for r in rows] == ["accept", "", "snap", "", "", "reject"]
    loop, bad = rows[LOOP], rows[BAD]
    assert loop["kind"] == "loop" and loop["class_before"] == loop["class_after"] == "4"
    assert bad["class_before"] == "4" and bad["class_after"] == "0" and float(bad["p0_after"]) == pytest.approx(0.9)
    assert int(bad["true_class_before"]) >= 3 and bad["true_class_after"] == "0"
    assert float(bad["true_epsilon_after_m"]) == pytest.approx(0.0, abs=1e-9) and float(bad["change_m"]) > 0.5
    assert int(loop["true_class_after"]) == 4 and float(rows[1]["change_m"]) == 0.0

    doc = json.loads(files["json"].read_text())
    assert len(doc["edges"]) == N and doc["edges"][BAD]["probabilities_before"][4] == pytest.approx(0.9)
    s = doc["summary"]
    assert s["status"] == {"unreviewed": 3, "accepted": 1, "fixed": 1, "changed": 0, "rejected": 1}
    assert s["classes_before"] == {
        "I0": 4,
        "I1": 0,
        "I2": 0,
        "I3": 0,
        "I4": 2,
        "unscored": 0,
        "insufficient overlap": 0,
    }
    assert s["classes_after"] == {
        "I0": 5,
        "I1": 0,
        "I2": 0,
        "I3": 0,
        "I4": 0,
        "unscored": 0,
        "insufficient overlap": 0,
    }  # the loop is out
    assert s["true_classes_after"]["I0"] == 5 and s["model"] is None
    assert s["ate_after"]["rmse"] < 1e-9 < 0.1 < s["ate_before"]["rmse"]  # corrected poses are the truth
    assert s["rpe_after"]["trans_rmse_m"] < 1e-9 < s["rpe_before"]["trans_rmse_m"]
    assert s == summary(reviewed)


def test_without_ground_truth_or_scores(tmp_path):
    scene = _scene(gt=False)
    r = Review(scene)
    files = export_review(r, tmp_path / "exp")
    row = next(csv.DictReader(open(files["csv"], newline="")))
    assert "true_epsilon_before_m" not in row and row["class_before"] == "" and row["p0_before"] == ""
    s = json.loads(files["json"].read_text())["summary"]
    assert "ate_before" not in s and s["classes_before"]["unscored"] == N
    assert read_kitti_poses(files["kitti"]).shape == (N, 4, 4)


def test_a_failed_export_leaves_the_previous_one(reviewed, tmp_path, monkeypatch):
    out = tmp_path / "exp"
    export_review(reviewed, out)
    before = _contents(out)
    reviewed.accept(1)  # the next export would differ

    def boom(*a, **k):
        raise RuntimeError("disk full")

    for target, name in ((report, "_write_json"), (fact.io.export, "write_tum")):
        with monkeypatch.context() as m:
            m.setattr(target, name, boom)
            with pytest.raises(RuntimeError, match="disk full"):
                export_review(reviewed, out)
        assert _contents(out) == before
        assert [p.name for p in tmp_path.iterdir()] == ["exp"]
    export_review(reviewed, out)
    assert _contents(out) != before


def test_a_foreign_folder_is_refused(reviewed, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(FactError, match="not an export folder"):
        export_review(reviewed, out)
    assert (out / "notes.txt").read_text() == "keep me"
    with pytest.raises(FactError, match="no scene folder"):
        export_review(reviewed)


def _saved_scene(tmp_path):
    scene = _scene()
    root = save_scene(scene, tmp_path / "scene")
    write_predictions(root / "predictions.json", predictions_json("pcr-test", _preds(scene), scene))
    _review_actions(Review.open(root))  # writes corrections.jsonl
    return root


def test_default_folder_is_inside_the_scene(tmp_path):
    root = _saved_scene(tmp_path)
    files = export_review(Review.open(root))
    assert files["json"] == root / "export" / "report.json" and files["ply"].is_file()
    with pytest.raises(FactError, match="cannot be the scene folder"):
        export_review(Review.open(root), root)


def test_cli_export_replays_the_journal(tmp_path):
    root = _saved_scene(tmp_path)
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["export", str(root), "--out", str(out), "--voxel", "0.5"])
    assert res.exit_code == 0, res.output
    assert all((out / name).is_file() for name in ("map.ply", "map.pcd", "graph.g2o", "report.csv", "report.json"))
    assert str(out / "map.ply") in res.output and "ATE rmse before" in res.output and "classes after" in res.output
    doc = json.loads((out / "report.json").read_text())
    assert doc["summary"]["model"] == "pcr-test" and doc["voxel_m"] == 0.5
    assert doc["summary"]["status"] == {"unreviewed": 3, "accepted": 1, "fixed": 1, "changed": 0, "rejected": 1}
    assert len(read_g2o(out / "graph.g2o").edges) == N - 1


def test_cli_missing_scene_is_one_line(tmp_path, capsys):
    code = run_app(app, "factviz", ["export", str(tmp_path / "nope"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("factviz: error:") and "scene.yaml" in err
    assert not (tmp_path / "out").exists()


def test_opening_scores_of_another_model_version_warns(tmp_path):
    root = save_scene(_scene(), tmp_path / "scene")
    scene = _scene()
    doc = predictions_json("pcr", _preds(scene), scene, model_id="aaaaaaaaaaaa")
    write_predictions(root / "predictions.json", doc)
    same, other = (
        SimpleNamespace(name="pcr", model_id="aaaaaaaaaaaa"),
        SimpleNamespace(name="pcr", model_id="bbbbbbbbbbbb"),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Review.open(root, predictor=same)
    with pytest.warns(UserWarning, match="another version of the model"):
        review = Review.open(root, predictor=other)
    assert not review.unscored  # the scores are kept (and shown), only flagged as older
