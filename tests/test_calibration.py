"""Calibration error, temperature scaling and the reliability diagram on constructed cases with known answers."""

import numpy as np
import pytest

from fact.errors import FactError
from fact.eval.calibration import expected_calibration_error, fit_temperature, reliability, reliability_png
from fact.learn.weights import with_temperature


def test_ece_of_a_constructed_case():
    # 10 predictions at confidence 0.9 of which 6 right, 10 at 0.6 of which 6 right: |0.6-0.9| / 2 + 0 = 0.15
    probs = np.array([[0.9, 0.1]] * 10 + [[0.6, 0.4]] * 10)
    labels = np.array([0] * 6 + [1] * 4 + [0] * 6 + [1] * 4)
    assert expected_calibration_error(probs, labels) == pytest.approx(0.15)
    rows = [r for r in reliability(probs, labels) if r["n"]]
    assert [(r["n"], r["confidence"], r["accuracy"]) for r in rows] == [
        (10, pytest.approx(0.6), 0.6),
        (10, pytest.approx(0.9), 0.6),
    ]


def test_a_calibrated_predictor_has_ece_near_zero_and_temperature_one():
    rng = np.random.default_rng(0)
    logits = rng.normal(0, 2, (20000, 5))
    probs = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    labels = np.array([rng.choice(5, p=p) for p in probs])  # drawn from its own probabilities
    assert expected_calibration_error(probs, labels) < 0.02
    assert fit_temperature(probs, labels) == pytest.approx(1.0, abs=0.05)


def test_temperature_undoes_overconfidence_and_keeps_the_class():
    rng = np.random.default_rng(1)
    logits = rng.normal(0, 1.5, (20000, 5))
    true = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    labels = np.array([rng.choice(5, p=p) for p in true])
    sharp = with_temperature(true, 0.5)  # an overconfident model: logits doubled
    T = fit_temperature(sharp, labels)
    assert T == pytest.approx(2.0, rel=0.05)
    fixed = with_temperature(sharp, T)
    assert np.array_equal(fixed.argmax(1), sharp.argmax(1))
    assert expected_calibration_error(fixed, labels) < 0.02 < expected_calibration_error(sharp, labels)
    assert np.allclose(with_temperature(true, 1.0), true)


def test_bad_inputs_and_the_diagram(tmp_path):
    with pytest.raises(FactError, match="labels"):
        expected_calibration_error(np.full((2, 3), 1 / 3), np.array([0, 3]))
    with pytest.raises(FactError, match="temperature"):
        with_temperature(np.full((2, 3), 1 / 3), 0.0)
    probs = np.array([[0.9, 0.1]] * 10 + [[0.6, 0.4]] * 10)
    out = reliability_png(probs, np.zeros(20, int), tmp_path / "r.png", "test")
    assert out.is_file() and out.stat().st_size > 1000


def _network_inputs(loaded, n_pairs: int = 3):
    """Random coords and features of the size the model's network takes (two clouds of its points each)."""
    rng = np.random.default_rng(0)
    n = loaded.config.npoints
    coords = rng.normal(0, 5, (n_pairs, 2 * n, 3)).astype(np.float32)
    return coords, rng.normal(0, 1, (n_pairs, 2 * n, loaded.config.in_features)).astype(np.float32)


def test_a_model_written_with_a_temperature_predicts_at_it(tmp_path):
    from fact.learn.infer import class_probabilities
    from fact.learn.weights import load_model, write_with

    base = load_model("pcr")
    coords, feats = _network_inputs(base)
    hot = load_model(write_with("pcr", tmp_path / "t.pt", temperature=2.0))
    p0, p2 = class_probabilities(base, coords, feats), class_probabilities(hot, coords, feats)
    assert np.allclose(p2, with_temperature(p0, 2.0), atol=1e-5) and np.array_equal(p2.argmax(1), p0.argmax(1))
    with pytest.raises(FactError, match="temperature"):
        write_with("pcr", tmp_path / "bad.pt", temperature=-1.0)


def test_recalibration_undoes_a_shift_of_the_classes():
    # A model that calls every pair one class too high (the real-scan shift): matrix scaling fitted on half the
    # rows puts the other half back in their classes; a temperature could not (it never changes the class).
    from fact.eval.calibration import fit_recalibration
    from fact.learn.weights import with_recalibration

    rng = np.random.default_rng(2)
    labels = rng.integers(0, 4, 2000)
    logits = rng.normal(0, 0.5, (2000, 5))
    logits[np.arange(2000), labels + 1] += 3.0
    probs = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    assert (probs.argmax(1) == labels).mean() < 0.05
    fit = fit_recalibration(probs[:1000], labels[:1000])
    fixed = with_recalibration(probs[1000:], fit)
    assert (fixed.argmax(1) == labels[1000:]).mean() > 0.95
    assert expected_calibration_error(fixed, labels[1000:]) < 0.05
    identity = {"weight": np.eye(5).tolist(), "bias": [0.0] * 5}
    assert np.allclose(with_recalibration(probs, identity), probs, atol=1e-6)


def test_a_calibrated_predictor_keeps_a_near_identity_recalibration():
    from fact.eval.calibration import fit_recalibration
    from fact.learn.weights import with_recalibration

    rng = np.random.default_rng(3)
    logits = rng.normal(0, 2, (5000, 5))
    probs = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    labels = np.array([rng.choice(5, p=p) for p in probs])
    fit = fit_recalibration(probs, labels)
    assert np.abs(np.array(fit["weight"]) - np.eye(5)).max() < 0.1
    assert np.abs(with_recalibration(probs, fit) - probs).mean() < 0.01


def test_a_model_written_with_a_recalibration_predicts_through_it(tmp_path):
    from fact.learn.infer import class_probabilities
    from fact.learn.weights import load_model, with_recalibration, write_with

    base = load_model("pcr")
    coords, feats = _network_inputs(base)
    shift = {"weight": np.roll(np.eye(5), 1, axis=1).tolist(), "bias": [0.0] * 5}  # logit k := log p_(k+1)
    moved = load_model(write_with("pcr", tmp_path / "r.pt", recalibration=shift))
    p0, p1 = class_probabilities(base, coords, feats), class_probabilities(moved, coords, feats)
    assert np.allclose(p1, with_recalibration(p0, shift), atol=1e-5)
    assert np.allclose(p1, np.roll(p0, -1, axis=1), atol=1e-5)
    for bad in ({"weight": np.eye(4).tolist(), "bias": [0.0] * 5}, {"weight": np.eye(5).tolist()},
                {"weight": np.full((5, 5), np.nan).tolist(), "bias": [0.0] * 5}):  # fmt: skip
        with pytest.raises(FactError, match="recalibration"):
            write_with("pcr", tmp_path / "bad.pt", recalibration=bad)
