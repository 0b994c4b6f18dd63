"""The report's tables (fact.eval.tables) and CorAl's tuning against constructed rows with known answers."""

import numpy as np
import pytest

from fact.baselines.coral import CoralFeatures, CoralSettings, PointEntropies, aggregate, tune
from fact.eval import tables

SETTING = "r0.3-2_q0.1"


def test_aggregate_rejects_the_lowest_joint_entropies_of_the_points_that_count():
    pts = PointEntropies(h_joint=np.arange(10.0), h_own=np.zeros(10), counts=np.r_[np.ones(8, bool), False, False])
    f = aggregate(pts, CoralSettings(reject_share=0.25))  # of the 8 counted (0..7), the lowest 2 rejected
    assert f.h_joint == pytest.approx(np.mean([2, 3, 4, 5, 6, 7])) and f.n_counted == 6
    assert f.overlap_share == pytest.approx(0.8) and not f.enough_overlap  # fewer than 10 counted points


def test_tune_picks_the_setting_that_separates_the_classes():
    rng = np.random.default_rng(0)
    y = np.repeat([0, 1], 30)
    good = [CoralFeatures(2.0 * c + rng.normal(0, 0.1), 0.0, 1.0, 100, True) for c in y]
    noise = [CoralFeatures(rng.normal(), rng.normal(), 1.0, 100, True) for _ in y]
    best, scores = tune({"noise": noise, "good": good}, y, 2)
    assert best == "good" and scores["good"] > 0.95 > scores["noise"] + 0.2


def test_xi_counts_the_predictions_k_or_more_classes_off():
    true = np.array([0, 1, 2, 3, 4])
    pred = np.array([0, 2, 0, 0, -1])  # off by 0, 1, 2, 3, unscored
    assert tables.xi(true, pred) == [0.8, 0.6, 0.4, 0.2]


def _synthetic_row(level: int, predicted: int, h_joint: float) -> dict:
    probs = np.full(10, 0.01)
    probs[predicted] = 0.91
    return {
        "kind": "synthetic",
        "level": level,
        "synthetic": probs.tolist(),
        "coral": {SETTING: [h_joint, 0.0, 1.0, True]},
    }


def test_table1_maps_the_ten_levels_to_the_nearer_of_aligned_and_k():
    val = [_synthetic_row(lv, lv, 3.0 * (lv > 0) + 0.01 * i) for i in range(10) for lv in (0, 3)]
    test = [_synthetic_row(0, 0, 0.0), _synthetic_row(0, 1, 0.0),  # level 1 is nearer 0 than 3: right
            _synthetic_row(3, 2, 3.0), _synthetic_row(3, 1, 3.0)]  # 2 is nearer 3: right; 1 is wrong  # fmt: skip
    tuned = tables.tuned_settings(val, levels=(3,))
    t = tables.table1(val, test, tuned, levels=(3,))[3]
    assert t["fact"] == pytest.approx(0.75) and t["coral"] == 1.0 and t["coral_setting"] == SETTING
    assert t["fact_exact_levels"] == pytest.approx(0.25)


def test_a_perfect_predictor_correlates_fully_and_the_others_are_measured():
    rows = []
    for c in range(5):
        for _ in range(4):
            p = np.zeros(5)
            p[c] = 1.0
            rows.append({"kind": "edge", "true_class": c, "pcr": p.tolist(), "fitness": 1.0 - 0.1 * c,
                         "point_rmse": 0.1, "coral": {SETTING: [float(c), 0.0, 1.0, True]}})  # fmt: skip
    corr = tables.correlations(rows, SETTING)
    assert corr["fact_class"]["pearson"] == pytest.approx(1.0) and corr["coral_gain"]["spearman"] == pytest.approx(1.0)
    assert corr["fitness"]["pearson"] == pytest.approx(-1.0)
    assert corr["point_rmse"]["pearson"] is None  # constant: no correlation to speak of


def test_collapsed_merges_the_two_lowest_classes():
    rows = [{"kind": "edge", "sensor": "hdl64", "true_class": t, "pcr": p}
            for t, p in ((0, [0.3, 0.3, 0.4, 0, 0]), (1, [0.6, 0.0, 0.4, 0, 0]), (4, [0, 0, 0, 0, 1.0]))]  # fmt: skip
    c = tables.collapsed(rows, "hdl64")
    assert c["n"] == 3 and c["fact"]["exact"] == pytest.approx(1.0)  # 0.6 > 0.4 in the first; 0.6 in the second
    assert "fact_finetuned" not in c  # no fine-tuned outputs in these rows
    for r, p in zip(rows, ([0, 0, 1.0, 0, 0], [0.5, 0.5, 0, 0, 0], [0, 0, 0, 1.0, 0])):
        r["finetuned"] = p  # wrong (I2 for I0+I1), right, one off (I3 for I4)
    f = tables.collapsed(rows + [{**rows[0], "sensor": "hdl32"}], "hdl64")["fact_finetuned"]  # other sensor: out
    assert f["exact"] == pytest.approx(1 / 3) and f["within_one"] == pytest.approx(1.0)
    assert np.array(f["confusion"]).tolist() == [[1, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 1, 0]]


def test_budget_saving():
    curves = {"queue": {"ate_rmse": [5.0, 1.0, 0.5, 0.5]}, "coral": {"ate_rmse": [5.0, 4.0, 2.0, 1.0]}}
    s = tables.budget_saving(curves)
    assert s["edges_coral"] == 3 and s["edges_queue"] == 1 and s["saving"] == pytest.approx(2 / 3)
    assert tables.budget_saving({"queue": curves["queue"]}) is None
    # a flat curve's late millimetres do not count: CorAl's order made its improvement at the first edge
    jitter = {"queue": {"ate_rmse": [5.0, 3.0, 1.0]}, "coral": {"ate_rmse": [5.0, 2.0, 2.0, 1.99]}}
    s = tables.budget_saving(jitter)
    assert s["edges_coral"] == 1 and s["edges_queue"] == 2 and s["saving"] == pytest.approx(-1.0)
    assert s["goal_ate_m"] == pytest.approx(1.99 + 0.05 * 3.01)
    clean = {"queue": {"ate_rmse": [0.107, 0.102, 0.094]}, "coral": {"ate_rmse": [0.107, 0.108, 0.102]}}
    assert tables.budget_saving(clean)["saving"] is None  # millimetres on a map with nothing to repair
