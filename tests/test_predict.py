"""Prediction API and `fact predict` with an (untrained) model: shapes, JSON document, ground-truth columns."""

import dataclasses
import hashlib
import json
import os
import threading

import numpy as np
import pytest
import torch
from simdrive import urban_drive

from fact import predict as predict_module
from fact.cli import app
from fact.cliutil import run_app
from fact.errors import FactError
from fact.features.local import FEATURE_NAMES
from fact.geometry import CLASS_BOUNDS_M, CLASS_EPS_M
from fact.io.scene import Scan, save_scene
from fact.learn.model import ModelConfig, build_model
from fact.learn.weights import save_model
from fact.predict import Predictor, predict_inputs, predict_scene, scene_inputs
from fact.verdicts import PREDICTIONS_FORMAT, predictions_json, predictions_stamp, summarise


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    torch.manual_seed(0)
    cfg = ModelConfig.small(npoints=128)
    path = tmp_path_factory.mktemp("m") / "toy.pt"
    meta = {"task": "pcr", "feature_names": list(FEATURE_NAMES), "class_bounds_m": list(CLASS_BOUNDS_M),
            "feature_settings": {"n_samples": 128, "sinkhorn_max_points": 32}}  # fmt: skip
    return save_model(path, build_model(cfg).eval(), cfg, meta)


@pytest.fixture(scope="module")
def scene():
    s = urban_drive("p", seed=1, n_scans=3)
    s.edges[1].T[:3, 3] += [0.4, 0.0, 0.0]  # a bad edge: 0.4 m
    return s


def test_summarise_expected_error_and_entropy():
    p = summarise(np.array([0, 0, 1.0, 0, 0]), 3, 4, "loop")
    assert p.predicted_class == 2 and p.expected_error_m == pytest.approx(CLASS_EPS_M[2]) and p.entropy < 1e-9
    u = summarise(np.full(5, 0.2), 0, 1, "odometry")
    assert u.entropy == pytest.approx(np.log(5)) and u.p_bad == pytest.approx(0.4)


def test_score_pair_and_scene(weights, scene):
    pred = Predictor(weights)
    probs, feats = pred.score_pair(scene.scans[0].points, scene.scans[1].points, scene.edges[0].T, scene.sensor)
    assert probs.shape == (5,) and probs.sum() == pytest.approx(1.0, abs=1e-5)
    assert feats.coords.shape == (256, 3)  # the model's feature settings (128 per cloud) are used
    preds = predict_scene(scene, pred, progress=False)
    assert [(p.target, p.source) for p in preds] == [(0, 1), (1, 2)]
    doc = predictions_json("toy", preds, scene)
    assert doc["class_bounds_m"] == list(CLASS_BOUNDS_M)
    e = doc["edges"][1]
    assert set(e) >= {"target", "source", "kind", "probabilities", "predicted_class", "expected_error_m"}
    assert e["true_class"] == 3 and e["true_epsilon_m"] == pytest.approx(0.4, rel=1e-6)
    # Same input, same answer (the viewer re-scores after edits).
    assert pred.score_edge(scene, scene.edges[0]).probabilities == pytest.approx(preds[0].probabilities, abs=1e-6)


def subnormals_kept() -> bool:
    return float(np.float64(1e-300) * np.float64(1e-15)) != 0.0  # 1e-315 is subnormal


def test_scoring_leaves_subnormal_flushing_off(weights, scene):
    """Flushing is on only inside forwards: left on, it crashed scipy's cKDTree on a real scan."""
    pred = Predictor(weights)
    pred.score_pair(scene.scans[0].points, scene.scans[1].points, scene.edges[0].T, scene.sensor)
    assert subnormals_kept()


def _die(scene, e, predictor):
    os._exit(3)  # a worker killed mid-edge, as by a segfault or the out-of-memory killer


def test_a_dead_feature_worker_fails_the_prediction_instead_of_hanging(weights, scene, monkeypatch):
    monkeypatch.setattr(predict_module, "features_or_reason", _die)  # the forked workers inherit the patch
    outcome = []

    def run():
        try:
            predict_scene(scene, Predictor(weights), progress=False)
        except FactError as e:
            outcome.append(str(e))

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(timeout=120)
    assert not t.is_alive(), "predict_scene hung on a dead worker"
    assert outcome and "worker died" in outcome[0] and "edge 0-1" in outcome[0]


def test_predict_cli(weights, scene, tmp_path):
    save_scene(scene, tmp_path / "s")
    assert run_app(app, "fact", ["predict", str(tmp_path / "s"), "--model", str(weights)]) == 0
    doc = json.loads((tmp_path / "s" / "predictions.json").read_text())
    assert doc["model"] == str(weights) and len(doc["edges"]) == 2
    # The file names the exact weights it came from: the sha256 of the file, so that a retrained model's
    # scores are not mistaken for an older version's.
    assert doc["model_id"] == hashlib.sha256(weights.read_bytes()).hexdigest()[:12]
    assert predictions_stamp(tmp_path / "s" / "predictions.json") == (doc["model_id"], PREDICTIONS_FORMAT)
    assert predictions_stamp(tmp_path / "missing.json") is None
    assert all(isinstance(r["drift_m"], float) for r in doc["edges"])  # format 2: the registration drift


def test_predict_missing_model(tmp_path, scene, capsys):
    save_scene(scene, tmp_path / "s")
    assert run_app(app, "fact", ["predict", str(tmp_path / "s"), "--model", str(tmp_path / "none.pt")]) == 2
    assert "none.pt" in capsys.readouterr().err


def test_synthetic_predictions_name_levels_not_class_bounds(scene):
    p = summarise(np.full(10, 0.1), 0, 1, "odometry")
    doc = predictions_json("synthetic", [p, None], scene, task="synthetic")
    assert doc["task"] == "synthetic" and len(doc["levels"]) == 10 and "class_bounds_m" not in doc
    row = doc["edges"][0]
    assert row["expected_error_m"] is None and "true_class" not in row and row["true_epsilon_m"] >= 0
    json.dumps(doc, allow_nan=False)  # valid JSON: no NaN


def test_predictions_are_made_under_the_models_class_prior(weights, scene, tmp_path):
    raw = torch.load(weights, weights_only=True)
    prior = [0.5, 0.2, 0.1, 0.1, 0.1]
    torch.save({**raw, "class_prior": prior}, tmp_path / "prior.pt")
    c, f, _ = scene_inputs(scene, Predictor(weights), tmp_path / "cache", progress=False)
    plain = Predictor(weights).probabilities(c, f)
    under = Predictor(tmp_path / "prior.pt").probabilities(c, f)
    expect = plain * prior / (plain * prior).sum(1, keepdims=True)
    np.testing.assert_allclose(under, expect, rtol=1e-5)


def test_cached_scene_inputs_give_the_same_predictions(weights, scene, tmp_path):
    pred = Predictor(weights)
    direct = predict_scene(scene, pred, progress=False)
    first = scene_inputs(scene, pred, tmp_path / "cache", progress=False)
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1
    again = scene_inputs(scene, pred, tmp_path / "cache", progress=False)  # read back, not recomputed
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    cached = predict_inputs(scene, pred, *again)
    for d, c in zip(direct, cached):
        assert c.probabilities == pytest.approx(d.probabilities, abs=1e-6)
    # the same edges over other scans (a re-simulated scene) are not read from that file
    moved = dataclasses.replace(scene, scans=[Scan(s.points * 1.01, s.intensity) for s in scene.scans])
    scene_inputs(moved, pred, tmp_path / "cache", progress=False)
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 2


def test_eval_cli_reports_every_edge(weights, scene, tmp_path):
    save_scene(scene, tmp_path / "s")
    args = ["eval", str(tmp_path / "s"), "--model", str(weights), "--out", str(tmp_path / "ev")]
    assert run_app(app, "fact", [*args, "--features", str(tmp_path / "cache")]) == 0
    doc = json.loads((tmp_path / "ev" / "report.json").read_text())  # strict JSON: no NaN
    rows = doc["scenes"][str(tmp_path / "s")]["edges"]
    assert [(r["target"], r["source"], r["true_class"]) for r in rows] == [(0, 1, 0), (1, 2, 3)]
    assert rows[1]["true_epsilon_m"] == pytest.approx(0.4, rel=1e-6)
    assert all(isinstance(r["weakly_constrained"], bool) and len(r["weak_axis"]) == 3 for r in rows)
    hits = np.mean([r["true_class"] == r["predicted_class"] for r in rows])
    assert doc["all"]["n"] == 2 and doc["all"]["accuracy"] == pytest.approx(hits) and doc["all"]["n_bad"] == 1
    assert doc["model_id"] == Predictor(weights).model_id and (tmp_path / "ev" / "confusion.png").is_file()
    n_constrained = sum(not r["weakly_constrained"] for r in rows)  # the figures without weakly constrained scans
    assert (doc["constrained"] or {"n": 0})["n"] == n_constrained


def test_a_predictor_finds_its_model_at_once_and_loads_it_on_first_use(weights, tmp_path):
    import pickle

    from fact.learn.weights import load_model

    p = Predictor(weights, task="pcr")
    assert p.model_id == load_model(weights).model_id  # the file's id, before any load
    assert p.loaded is p.loaded and p.loaded.task == "pcr" and p.n_points == 128
    copy = pickle.loads(pickle.dumps(p))  # a Ray task's copy: loaded, with a lock of its own
    assert copy.model_id == p.model_id and copy.loaded.model_id == p.model_id
    with pytest.raises(FactError, match="no such weights file"):
        Predictor(tmp_path / "none.pt")  # a missing file is said at once
    moved = tmp_path / "m.pt"
    moved.write_bytes(weights.read_bytes())
    replaced = Predictor(moved)
    moved.write_bytes(weights.read_bytes() + b"\0")  # replaced between naming and loading
    with pytest.raises(FactError, match="the weights file changed since it was named"):
        replaced.ready()
    other = Predictor(weights, task="synthetic")  # a model of another task: said at its first use
    with pytest.raises(FactError, match="weights are for the 'pcr' task, not 'synthetic'"):
        other.ready()


def test_the_viewer_opens_without_torch():
    """factviz's modules and a named model import no torch: the viewer draws the map before it loads."""
    import subprocess
    import sys

    code = ("import sys, factviz.app, factviz.view, factviz.pairview, factviz.report; from fact.predict import "
            "Predictor; Predictor('pcr', task='pcr'); print(sorted(m for m in ('torch', 'numba') if m in sys.modules))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr + out.stdout
