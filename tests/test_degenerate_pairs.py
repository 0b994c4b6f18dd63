"""Degenerate pairs get a defined state, never a guessed class or a NaN: too few points, nothing co-visible and
points on one line are "insufficient overlap"; identical clouds and one plane are judged, with finite
probabilities (the plane also weakly constrained). The state travels through `fact predict`, predictions.json,
the review, its journal and its report."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from simdrive import urban_drive

from fact.cli import app
from fact.cliutil import run_app
from fact.errors import INSUFFICIENT, FactError, InsufficientOverlap
from fact.features.local import FEATURE_NAMES
from fact.geometry import CLASS_BOUNDS_M
from fact.io.pointcloud import read_scan, write_ply
from fact.io.scene import save_scene
from fact.io.transform import read_transform
from fact.learn.model import ModelConfig, build_model
from fact.learn.weights import save_model
from fact.mapping.degeneracy import translation_constraint
from fact.predict import COVISIBLE_REPEATS, Predictor
from fact.sensors import get_sensor
from fact.verdicts import EdgePrediction, Unscorable
from factviz.journal import JOURNAL_NAME
from factviz.report import summary
from factviz.review import Review, read_predictions

PAIR = Path(__file__).resolve().parent.parent / "scenes" / "real" / "hdl32_pair"
N_SAMPLES = 128
FAR = np.eye(4)
FAR[0, 3] = 500.0  # the source half a kilometre away: nothing co-visible


@pytest.fixture(scope="module")
def shipped():
    return Predictor("pcr")


@pytest.fixture(scope="module")
def real_pair():
    T = read_transform(PAIR / "T_target_source.txt")
    return read_scan(PAIR / "target.ply").points, read_scan(PAIR / "source.ply").points, T


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    torch.manual_seed(0)
    cfg = ModelConfig.small(npoints=N_SAMPLES)
    meta = {"task": "pcr", "feature_names": list(FEATURE_NAMES), "class_bounds_m": list(CLASS_BOUNDS_M),
            "feature_settings": {"n_samples": N_SAMPLES, "sinkhorn_max_points": 32}}  # fmt: skip
    return Predictor(save_model(tmp_path_factory.mktemp("m") / "toy.pt", build_model(cfg).eval(), cfg, meta))


def _thin(pred, target, source, T):
    with pytest.raises(InsufficientOverlap) as info:
        pred.score_pair(target, source, T, get_sensor("hdl32"))
    return str(info.value)


def test_too_few_points_nothing_covisible_and_a_line_are_insufficient_overlap(shipped, real_pair):
    target, source, T = real_pair
    rng = np.random.default_rng(0)
    few = 1024 // COVISIBLE_REPEATS - 1  # the shipped model samples 1024 points a cloud
    msg = _thin(shipped, target[rng.choice(len(target), few, replace=False)], source, T)
    assert f"{few} co-visible points in the target" in msg and "needs 512" in msg
    assert "0 co-visible" in _thin(shipped, target, source, FAR)
    line = np.c_[np.linspace(3, 30, 5000), np.zeros(5000), np.zeros(5000)]
    assert "one line or plane" in _thin(shipped, line, line, np.eye(4))
    assert "one line or plane" in _thin(shipped, np.tile([10.0, 0, 0], (5000, 1)), target, T)
    assert "at least 3 points" in _thin(shipped, target[:2], source, T)


def test_identical_clouds_and_one_plane_are_judged_with_finite_probabilities(shipped, toy, real_pair):
    target, _, _ = real_pair
    p, _ = shipped.score_pair(target, target.copy(), np.eye(4), get_sensor("hdl32"))
    assert np.isfinite(p).all() and p.sum() == pytest.approx(1, abs=1e-5)
    assert p.argmax() <= 1  # a cloud on itself is aligned
    xy = np.random.default_rng(1).uniform(-30, 30, (5000, 2))
    plane = np.c_[xy, np.full(len(xy), -1.7)]
    plane = plane[np.linalg.norm(plane, axis=1) > 3]
    p, _ = toy.score_pair(plane, plane + [0.3, 0, 0], np.eye(4), get_sensor("hdl32"))
    assert np.isfinite(p).all() and p.sum() == pytest.approx(1, abs=1e-5)
    assert translation_constraint(plane).weak  # what FACT cannot see on a plane, the constraint check says


def test_points_with_non_finite_coordinates_are_dropped(toy, real_pair):
    target, source, T = real_pair
    target, source = target[::4], source[::4]
    bad = target.copy()
    bad[::50] = np.inf
    bad[1::50] = np.nan
    keep = np.isfinite(bad).all(axis=1)
    p_bad, _ = toy.score_pair(bad, source, T, get_sensor("hdl32"))
    p_clean, _ = toy.score_pair(bad[keep], source, T, get_sensor("hdl32"))
    assert np.isfinite(p_bad).all() and p_bad == pytest.approx(p_clean, abs=1e-6)


@pytest.fixture(scope="module")
def thin_scene(tmp_path_factory):
    """A 3-scan drive whose second edge puts the source half a kilometre off, saved with its predictions."""
    scene = urban_drive("thin", seed=1, n_scans=3)
    scene.edges[1].T = scene.edges[1].T @ FAR
    root = save_scene(scene, tmp_path_factory.mktemp("thin") / "scene")
    return scene, root


def test_predict_writes_the_state_and_the_review_keeps_it(toy, thin_scene, capsys):
    scene, root = thin_scene
    code = run_app(app, "fact", ["predict", str(root), "--model", toy.name])
    assert code == 0 and f"1 edges of {INSUFFICIENT}, not judged: 1-2" in capsys.readouterr().out
    rows = json.loads((root / "predictions.json").read_text())["edges"]
    assert [r.get("error") for r in rows] == [None, INSUFFICIENT] and "co-visible" in rows[1]["reason"]
    read, _, _ = read_predictions(root / "predictions.json", scene)
    assert isinstance(read[0], EdgePrediction) and read[1] == Unscorable(1, 2, "odometry", rows[1]["reason"])

    review = Review(scene, read, predictor=toy)
    s = review.states[1]
    assert s.prediction is None and s.unscorable == rows[1]["reason"] and 1 not in review.unscored
    counts = summary(review)["classes_before"]
    assert counts[INSUFFICIENT] == 1 and counts["unscored"] == 0


def test_an_applied_thin_measurement_is_journalled_in_that_state(toy, thin_scene, tmp_path):
    scene, _ = thin_scene
    root = save_scene(scene, tmp_path / "scene")
    review = Review.open(root, toy)
    k = 0
    review.states[k].prediction = toy.score_edge(scene, scene.edges[k])
    proposal = review.propose_snap(k, review.states[k].edge.T @ FAR)
    assert proposal.prediction is None and proposal.unscorable and proposal.error.startswith(INSUFFICIENT)
    review.apply(proposal, confirm=True)
    assert review.states[k].unscorable == proposal.unscorable and review.states[k].status == "changed"
    again = Review.open(root, toy)  # replayed from the journal, nothing re-scored
    assert again.states[k].unscorable == proposal.unscorable and again.states[k].prediction is None
    journal = root / JOURNAL_NAME
    line = json.loads(journal.read_text().splitlines()[-1])
    assert line["unscorable"] == [proposal.unscorable] and line["scores_after"] == [None]
    bad = tmp_path / "bad"
    shutil.copytree(root, bad)
    (bad / JOURNAL_NAME).write_text(json.dumps(line | {"unscorable": [5]}) + "\n" + journal.read_text())
    with pytest.raises(FactError, match="unscorable must be"):
        Review.open(bad, toy)
    review.undo()
    assert review.states[k].unscorable == "" and review.states[k].prediction is not None


def test_classify_says_insufficient_overlap(tmp_path, capsys):
    line = tmp_path / "line.ply"
    write_ply(line, np.c_[np.linspace(3, 30, 5000), np.zeros(5000), np.zeros(5000)])
    T = tmp_path / "T.txt"
    np.savetxt(T, np.eye(4))
    code = run_app(app, "fact", ["classify", str(line), str(line), "--transform", str(T)])
    assert code == 0 and capsys.readouterr().out.startswith(f"{INSUFFICIENT}: the 5000 points lie on one line")
