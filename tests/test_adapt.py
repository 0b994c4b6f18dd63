"""Self-supervised adaptation: injected errors around anchors, and `fact adapt` end to end on a simulated sensor
the shipped model has not seen."""

import numpy as np
import pytest
import torch

from fact.adapt import AdaptSettings, adapt_scene, checking_anchors, choose_candidate, injected_edges
from fact.errors import FactError
from fact.geometry import N_CLASSES, pcr_class
from fact.io.scene import Edge
from fact.mapping.anchors import AnchorCheck
from tests.simdrive import urban_drive


def test_injected_errors_fall_in_their_classes_around_each_anchor():
    scene = urban_drive("inject", seed=5, n_scans=3)
    edges, eps = injected_edges(scene, scene.edges, per_class=3, seed=0)
    assert len(edges) == len(scene.edges) * (1 + 3 * N_CLASSES)
    per_anchor = np.asarray(pcr_class(eps)).reshape(len(scene.edges), -1)
    expected = [0] + [k for k in range(N_CLASSES) for _ in range(3)]  # the anchor itself, then each class
    assert (per_anchor == expected).all()
    assert [e.kind for e in edges[:2]] == ["anchor", "injected"]


def test_the_last_third_checks_and_shares_no_scan_with_the_adapting_anchors():
    chain = [Edge(i, i + 1, np.eye(4)) for i in range(9)]
    # (6, 7) shares scan 6 with the adapting (5, 6): left out, so the check sees clouds the adaptation did not
    assert checking_anchors(chain).tolist() == [0] * 6 + [-1, 1, 1]
    # too few to keep them apart: the shared one checks rather than none
    assert checking_anchors(chain[:3]).tolist() == [0, 0, 1]
    assert checking_anchors(chain[:2]).tolist() == [0, 1]


def test_a_fine_tune_must_lead_the_recalibration_by_a_standard_error():
    def figures(accuracy, score, nll=1.0, n=121):
        return {"n": n, "accuracy": accuracy, "score": score, "nll": nll}

    checked = {"start": figures(0.84, 0.80), "recalibrate": figures(0.86, 0.83, 0.5), "fine-tune": figures(0.86, 0.85)}
    # the lead 0.02 is under one standard error, sqrt(0.86 * 0.14 / 121) = 0.0315
    assert choose_candidate(checked) == "recalibrate"
    assert choose_candidate({**checked, "fine-tune": figures(0.90, 0.87)}) == "fine-tune"  # 0.04 > 0.027
    # the same lead on many checking pairs is no longer chance
    many = {k: {**v, "n": 2000} for k, v in checked.items()}
    assert choose_candidate(many) == "fine-tune"
    # a recalibration no better than the start does not take the place of a fine-tune that is
    assert choose_candidate({**checked, "recalibrate": figures(0.84, 0.80)}) == "fine-tune"
    # without a fine-tune the best score wins, ties by the lower negative log likelihood
    assert choose_candidate({"start": figures(0.8, 0.8, 0.9), "recalibrate": figures(0.8, 0.8, 0.7)}) == "recalibrate"
    assert choose_candidate({"start": figures(0.8, 0.81), "recalibrate": figures(0.8, 0.8)}) == "start"


def test_settings_and_too_few_anchors_are_refused(monkeypatch):
    with pytest.raises(FactError, match="method"):
        AdaptSettings(method="guess")
    with pytest.raises(FactError, match="positive"):
        AdaptSettings(per_class=0)
    scene = urban_drive("few", seed=6, n_scans=3)
    from fact.mapping import anchors

    refused = [AnchorCheck(e, 0.2, False, False, failed="converges", reason="moves it") for e in scene.edges]
    monkeypatch.setattr(anchors, "check_anchors", lambda scene, progress: refused)
    with pytest.raises(FactError, match="0 of 2 edges qualify as anchors"):
        adapt_scene(scene, "unused.pt")


@pytest.mark.slow
def test_fact_adapt_end_to_end_on_a_sensor_the_model_has_not_seen(tmp_path):
    # An HDL-32E unit with noisier, per-beam biased ranges: its scans look rougher than the training data's.
    from fact.adapt import adaptation_samples
    from fact.io.scene import odometry_edges
    from fact.learn.weights import load_model
    from fact.predict import Predictor
    from fact.sim.recipe import Recipe
    from fact.sim.simulate import simulate_scans

    def drive(name: str, seed: int):
        rec = Recipe.model_validate({
            "name": name, "seed": seed, "sensor": "hdl32", "world": {"style": "urban", "seed": seed, "length_m": 200},
            "drive": {"speed_mps": 8, "n_scans": 10, "scan_every": 4}, "registration": {"loop_radius_m": 0},
            "lidar": {"range_noise_m": 0.03, "beam_range_bias_m": 0.02},
        })  # fmt: skip
        s = simulate_scans(rec, progress=False)
        s.edges = odometry_edges(s.gt_poses)  # the user's registration, here exact
        return s

    out = tmp_path / "adapted.pt"
    report = adapt_scene(drive("user", 21), out, "pcr", AdaptSettings(max_anchors=9, per_class=2, epochs=3),
                         progress=False)  # fmt: skip
    d = torch.load(out, map_location="cpu", weights_only=True)
    assert d["adaptation"]["chosen"] == report["chosen"] and len(d["adaptation"]["anchors"]) == 9
    assert {a["role"] for a in d["adaptation"]["anchors"]} <= {"adapts", "checks", "left out"}
    adapted = load_model(out)
    # scored on another drive of the same unit (errors injected around its exact edges): better than the start
    other = drive("other", 22)
    samples = adaptation_samples(other, other.edges, Predictor("pcr"), AdaptSettings(per_class=2, seed=1), False)
    figures = {}
    for name, model in (("start", "pcr"), ("adapted", adapted)):
        p = Predictor(model).probabilities(samples.coords, samples.features)
        nll = -np.log(np.clip(p[np.arange(len(p)), samples.labels], 1e-12, 1)).mean()
        figures[name] = ((p.argmax(1) == samples.labels).mean(), nll)
    print(report["checked"], figures)
    assert report["chosen"] != "start"
    assert figures["adapted"][1] < figures["start"][1]  # the log likelihood of the true classes: better
    assert figures["adapted"][0] >= figures["start"][0] - 0.03  # exact over ~100 pairs: one s.e. is ~0.04


def test_one_trusted_pair_checks_a_third_of_each_class(monkeypatch):
    from types import SimpleNamespace

    from fact import adapt

    scene = urban_drive("one", seed=7, n_scans=2)

    def fake_features(scene, predictor, edges, workers):
        for _ in edges:
            yield SimpleNamespace(coords=np.zeros((2048, 3)), features=np.zeros((2048, 8)))

    monkeypatch.setattr(adapt, "parallel_edge_features", fake_features)
    predictor = SimpleNamespace(loaded=SimpleNamespace(meta={}))
    s = adapt.adaptation_samples(scene, scene.edges, predictor, AdaptSettings(per_class=6), progress=False)
    assert len(s) == 1 + 6 * N_CLASSES and s.adapting[0]
    checking = s.labels[~s.adapting]
    assert sorted(checking.tolist()) == [k for k in range(N_CLASSES) for _ in range(2)]
