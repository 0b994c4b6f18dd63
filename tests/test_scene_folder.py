import numpy as np
import pytest

from fact.errors import FactError
from fact.geometry import from_xyz_rpy, relative
from fact.io.g2o import G2OGraph, g2o_to_rot_first, read_g2o, rot_first_to_g2o, write_g2o
from fact.io.scene import Edge, Scan, Scene, load_scene, odometry_edges, save_scene
from fact.sensors import HDL32E


def random_scene(n=5, seed=0, gt=True):
    rng = np.random.default_rng(seed)
    scans = [
        Scan(rng.normal(size=(200 + 10 * i, 3)).astype(np.float32) * 20, rng.random(200 + 10 * i).astype(np.float32))
        for i in range(n)
    ]
    poses = np.stack([from_xyz_rpy(*(rng.normal(size=3) * 50), *(rng.normal(size=3) * 0.5)) for _ in range(n)])
    edges = odometry_edges(poses)
    A = rng.normal(size=(6, 6))
    edges.append(Edge(0, n - 1, relative(poses[0], poses[-1]), "loop", A @ A.T + np.eye(6)))
    gt_poses = poses.copy() if gt else None
    return Scene(scans, poses, edges, HDL32E, gt_poses, name="rand", timestamps=np.arange(n) * 0.05 + 1e9)


def test_scene_folder_round_trip_exact(tmp_path):
    scene = random_scene()
    save_scene(scene, tmp_path / "s")
    back = load_scene(tmp_path / "s")
    assert back.name == "rand" and back.sensor == HDL32E
    assert len(back) == len(scene)
    for a, b in zip(scene.scans, back.scans, strict=True):
        assert np.array_equal(a.points, b.points) and a.points.dtype == b.points.dtype == np.float32
        assert np.array_equal(a.intensity, b.intensity)
    assert np.array_equal(back.poses, scene.poses)
    assert np.array_equal(back.gt_poses, scene.gt_poses)
    assert np.array_equal(back.timestamps, scene.timestamps)
    assert [(e.target, e.source, e.kind) for e in back.edges] == [(e.target, e.source, e.kind) for e in scene.edges]
    for a, b in zip(scene.edges, back.edges, strict=True):
        assert np.allclose(a.T, b.T, atol=1e-12)
        assert np.array_equal(a.information, b.information)


def test_scene_without_ground_truth_or_intensity(tmp_path):
    scene = random_scene(gt=False)
    scene.scans = [Scan(s.points) for s in scene.scans]
    scene.timestamps = None
    save_scene(scene, tmp_path / "s")
    back = load_scene(tmp_path / "s")
    assert back.gt_poses is None and back.timestamps is None
    assert back.scans[0].intensity is None


def test_failed_save_leaves_no_folder(tmp_path):
    scene = random_scene()
    scene.scans[3].points[5, 1] = np.nan
    with pytest.raises(FactError, match="NaN"):
        save_scene(scene, tmp_path / "s")
    assert list(tmp_path.iterdir()) == []


def test_failed_save_keeps_previous_folder(tmp_path):
    good = random_scene()
    save_scene(good, tmp_path / "s")
    bad = random_scene(seed=1)
    bad.scans[0] = Scan(np.zeros((0, 3), np.float32))
    with pytest.raises(FactError, match="no points"):
        save_scene(bad, tmp_path / "s")
    assert np.array_equal(load_scene(tmp_path / "s").poses, good.poses)
    assert [p.name for p in tmp_path.iterdir()] == ["s"]


def test_g2o_information_is_translation_first_on_disk(tmp_path):
    # Rotation-first information with distinct blocks: rotation 1..3 on the diagonal, translation 10..30.
    info = np.diag([1.0, 2.0, 3.0, 10.0, 20.0, 30.0])
    info[0, 3] = info[3, 0] = 0.5  # couples rx with tx
    write_g2o(tmp_path / "g.g2o", G2OGraph({0: np.eye(4), 1: np.eye(4)}, [(0, 1, np.eye(4), info)]))
    fields = (tmp_path / "g.g2o").read_text().splitlines()[-1].split()
    upper = [float(v) for v in fields[10:]]
    # g2o row 0 is tx: (tx,tx)=10, (tx,ty)=0, (tx,tz)=0, (tx,rx)=0.5, ...
    assert upper[:6] == [10.0, 0.0, 0.0, 0.5, 0.0, 0.0]
    assert upper[15:] == [1.0, 0.0, 0.0, 2.0, 0.0, 3.0]
    back = read_g2o(tmp_path / "g.g2o").edges[0][3]
    assert np.array_equal(back, info)
    assert np.array_equal(g2o_to_rot_first(rot_first_to_g2o(info)), info)


def test_g2o_bad_lines(tmp_path):
    p = tmp_path / "bad.g2o"
    p.write_text("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nEDGE_SE3:QUAT 0 1 0 0 0\n")
    with pytest.raises(FactError, match=r"bad.g2o:2: EDGE_SE3:QUAT needs 30 values"):
        read_g2o(p)
    p.write_text("VERTEX_SE2 0 0 0 0\n")
    with pytest.raises(FactError, match=r":1: unsupported g2o element"):
        read_g2o(p)


def test_g2o_read_at_once_names_the_line_of_a_bad_value(tmp_path):
    ident = "0 0 0 0 0 0 1"
    upper = " ".join(["1"] + ["0"] * 20)
    good = [f"VERTEX_SE3:QUAT {i} {ident}" for i in range(3)] + [
        f"EDGE_SE3:QUAT {i} {i + 1} {ident} {upper}" for i in range(2)
    ]
    p = tmp_path / "g.g2o"
    for k, bad, why in ((1, good[1].replace("0 0 0 0 0 0 1", "0 0 x 0 0 0 1"), "expected numbers"),
                        (2, good[2].replace(" 1", " nan", 1), "values must be finite"),
                        (4, good[4].replace(ident, "0 0 0 0 0 0 0"), "quaternion has zero length"),
                        (3, good[3].replace(upper, "inf" + upper[1:]), "values must be finite")):  # fmt: skip
        p.write_text("\n".join([*good[:k], bad, *good[k + 1 :]]) + "\n")
        with pytest.raises(FactError, match=rf"g.g2o:{k + 1}: {why}"):
            read_g2o(p)
    p.write_text("\n".join(good) + "\n")
    g = read_g2o(p)
    assert sorted(g.vertices) == [0, 1, 2] and [e[:2] for e in g.edges] == [(0, 1), (1, 2)]
    assert np.array_equal(g.edges[1][2], np.eye(4)) and g.edges[0][3][3, 3] == 1.0  # g2o's tx is rotation-first 3
