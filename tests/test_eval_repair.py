"""`factviz eval-repair` on a short drive with two gross errors, FACT stood in for by a scorer of the true error
(every verdict known): the ground-truth replacement brings ATE to ~0, the repair's figures add up, the curves."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from simdrive import urban_drive
from test_review_repair import GROSS, TruthPredictor

from fact.geometry import from_xyz_rpy
from fact.io.scene import save_scene
from fact.mapping.posegraph import rechain
from fact.verdicts import summarise
from factviz.cli import main
from factviz.eval_repair import ORDERS, evaluate, summary_lines, write_report
from factviz.review import Review

BUDGET = 2
BAD = {0: GROSS, 2: from_xyz_rpy(-3.0, 4.0, 0.0, 0.0, 0.0, np.radians(-20))}


@pytest.fixture(scope="module")
def scene():
    """Four scans, three odometry edges: the first and the last grossly wrong, the map chained from them."""
    s = urban_drive("eval-repair", 3, 4)
    for k, err in BAD.items():
        s.edges[k].T = s.edges[k].T @ err
    s.poses = rechain(s.gt_poses, s.edges)
    return s


@pytest.fixture(scope="module")
def doc(scene):
    fake = TruthPredictor(scene)
    preds = [summarise(fake.score_pair(scene.scans[e.target].points, scene.scans[e.source].points, e.T, None)[0],
                       e.target, e.source, e.kind) for e in scene.edges]  # fmt: skip
    return evaluate(lambda: Review(scene, preds, predictor=fake), budget=BUDGET, seed=0)


def test_fix_all_against_the_ground_truth_replacement(doc):
    fx = doc["fix_all"]
    assert fx["n_flagged"] == 2 and fx["before"]["rmse"] > 1.0
    assert fx["gt"]["rmse"] < 1e-6 and fx["gt"]["max"] < 1e-6  # every bad edge flagged and replaced: no error left
    rp = fx["repair"]
    assert (rp["improved"], rp["unchanged"], rp["refused"], rp["changed"]) == (2, 0, 0, 2)
    assert rp["rmse"] < 0.05 and rp["max"] >= rp["rmse"]
    assert fx["repair_over_before"] == pytest.approx(rp["rmse"] / fx["before"]["rmse"])
    assert fx["repair_over_gt"] is None  # no ratio over an ATE of ~0
    assert fx["gt_over_before"] == pytest.approx(fx["gt"]["rmse"] / fx["before"]["rmse"])
    assert sorted(e["edge"] for e in rp["edges"]) == [[0, 1], [2, 3]]
    assert all(e["eps_before"] > 1.0 and e["eps_after"] < 0.03 for e in rp["edges"])
    assert rp["worse"] == 0 and rp["worse_share"] == 0.0 and rp["still_bad"] == 0


def test_detection_of_the_truth_scorer_is_exact(doc):
    det = doc["detection"]
    assert det["n_bad"] == 2 and det["n_edges"] == 3
    assert det["fact"] == {"recall": 1.0, "precision": 1.0, "flagged": 2, "tp": 2, "fp": 0, "fn": 0}
    assert det["any"]["recall"] == 1.0 and det["any"]["tp"] + det["any"]["fp"] == det["any"]["flagged"]


def test_the_budget_curves(doc):
    cv = doc["curve"]
    assert list(cv["orders"]) == list(ORDERS)
    for c in cv["orders"].values():
        assert len(c["ate_rmse"]) == len(c["ate_max"]) == BUDGET + 1 and len(c["steps"]) == BUDGET
        assert c["ate_rmse"][0] == pytest.approx(cv["before"])
    oracle = cv["orders"]["oracle"]
    assert [s["edge"] for s in oracle["steps"]] == [[0, 1], [2, 3]]  # the larger true error first
    for n, step in enumerate(oracle["steps"]):
        assert step["applied"] and oracle["ate_rmse"][n + 1] <= oracle["ate_rmse"][n] + 1e-9
    assert oracle["ate_rmse"][-1] < 0.05 and oracle["shape"]["edges_to_90pct_gap"] == 2
    for name in ("queue", "fact"):  # both bad edges first: the same end as the oracle's, from the same repairs
        assert cv["orders"][name]["ate_rmse"][-1] == pytest.approx(oracle["ate_rmse"][-1], abs=1e-6)
    for name in ("coral", "fitness"):  # 8 m and 5 m off: the classical scores see them too, and put them first
        assert sorted(s["edge"] for s in cv["orders"][name]["steps"]) == [[0, 1], [2, 3]]
    assert cv["cache"]["reused"] >= 4  # queue, FACT and oracle share the two repairs (their inputs are the same)


def test_outputs(doc, tmp_path, capsys):
    js, png = write_report(doc, tmp_path / "out")
    assert json.loads(js.read_text())["scene"] == "eval-repair" and js.stat().st_size < 50_000
    with Image.open(png) as im:
        assert im.size[0] > 400 and im.size[1] > 300
    lines = summary_lines(doc)
    assert len(lines) < 25 and any("repair/gt" in x for x in lines)


def test_cli_needs_ground_truth_and_predictions(scene, tmp_path, capsys):
    s = urban_drive("no-gt", 3, 2)
    s.gt_poses = None
    save_scene(s, tmp_path / "no_gt")
    with pytest.raises(SystemExit) as exc:
        main(["eval-repair", str(tmp_path / "no_gt")])
    assert exc.value.code == 2 and "no ground truth" in capsys.readouterr().err
    save_scene(scene, tmp_path / "unscored")
    with pytest.raises(SystemExit) as exc:
        main(["eval-repair", str(tmp_path / "unscored")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "fact predict" in err and len(err.strip().splitlines()) == 1
