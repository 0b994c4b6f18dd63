"""Repair candidates and FACT's verdict on them, on simulated pairs with known errors."""

from __future__ import annotations

import numpy as np
import pytest
from simdrive import urban_drive

from fact.geometry import epsilon, from_xyz_rpy, pcr_class, pose_distance, rotation_angle
from fact.io.scene import Edge
from fact.mapping.candidates import (
    global_registration,
    information_without_axis,
    keep_along_axis,
    refine_holding_axis,
    refine_hypotheses,
)
from fact.mapping.degeneracy import Constraint
from fact.mapping.registration import crop_range
from fact.repair import WEAK_SOURCE, improves, repair_edge
from fact.verdicts import EdgePrediction, summarise

GROSS = from_xyz_rpy(6.0, 5.0, 0.3, 0.0, 0.0, np.radians(30))  # ~8 m and 30 deg


@pytest.fixture(scope="module")
def drive():
    return urban_drive("repair", 3, 3)


def _pair(s):
    return crop_range(s.scans[1].points, s.sensor), crop_range(s.scans[0].points, s.sensor)


def _eps(s, T):
    return epsilon(s.scans[1].points, s.gt_relative(s.edges[0]), T)


class TruthPredictor:
    """Scores a pair by its true error (one-hot on its class): the verifier's logic without the network."""

    def __init__(self, scene):
        self.scene = scene
        self.calls = 0

    def score_pair(self, target_pts, source_pts, T, sensor):
        self.calls += 1
        probs = np.zeros(5)
        probs[int(pcr_class(_eps(self.scene, T)))] = 1.0
        return probs, None


def test_global_registration_needs_no_guess(drive):
    src, tgt = _pair(drive)
    T = global_registration(src, tgt)
    assert T is not None and _eps(drive, T) < 1.0  # near enough for GICP to finish
    (c,) = [c for c in refine_hypotheses(src, tgt, {}) if c.source == "global"]
    assert _eps(drive, c.T) < 0.03 and c.fitness > 0.5


def test_hypotheses_that_meet_are_one_candidate(drive):
    src, tgt = _pair(drive)
    T_true = drive.gt_relative(drive.edges[0])
    near = T_true @ from_xyz_rpy(0.2, -0.1, 0.0, 0.0, 0.0, 0.01)
    cands = refine_hypotheses(src, tgt, {"current": T_true @ GROSS, "motion": T_true, "map": near}, global_search=False)
    motion = next(c for c in cands if c.source == "motion")
    assert motion.also_from == ["map"] and _eps(drive, motion.T) < 0.03
    assert all(pose_distance(a.T, b.T) >= 0.05 for a in cands for b in cands if a is not b)


def test_the_verifier_picks_the_candidate_fact_scores_best(drive):
    T_true = drive.gt_relative(drive.edges[0])
    bad = Edge(0, 1, T_true @ GROSS, "odometry")
    fake = TruthPredictor(drive)
    r = repair_edge(fake, drive, bad, global_search=False)  # from the bad estimate alone GICP stays stuck
    assert r.before.predicted_class == 4 and not r.improves and r.best.prediction.predicted_class == 4
    r = repair_edge(fake, drive, bad, motion=T_true @ from_xyz_rpy(0.5, 0.3, 0, 0, 0, 0.02))
    assert r.improves and r.best.prediction.predicted_class == 0 and r.best.candidate.source in ("motion", "global")
    assert _eps(drive, r.best.candidate.T) < 0.03 and len(r.verdicts) >= 2
    assert [v.prediction.expected_error_m for v in r.verdicts] == sorted(
        v.prediction.expected_error_m for v in r.verdicts
    )


def test_no_improvement_on_a_correct_edge(drive):
    good = Edge(0, 1, drive.gt_relative(drive.edges[0]), "odometry")
    r = repair_edge(TruthPredictor(drive), drive, good, global_search=False)
    assert r.before.predicted_class == 0 and not r.improves


def test_improvement_rule():
    def pred(p):
        return summarise(np.asarray(p, float), 0, 1, "odometry")

    i4, i0 = pred([0, 0, 0, 0, 1]), pred([1, 0, 0, 0, 0])
    assert improves(i0, i4) and not improves(i4, i0) and not improves(i4, i4)
    assert not improves(pred([0, 0, 0, 0.02, 0.98]), i4)  # a hair less sure is no repair
    assert not improves(pred([0.6, 0.4, 0, 0, 0]), pred([0.5, 0.5, 0, 0, 0]))  # under a centimetre
    assert improves(pred([0, 0, 0, 0, 1]), None) and not improves(None, i4)
    assert isinstance(i4, EdgePrediction)


class _Blind(TruthPredictor):
    """A FACT that sees no error (as along a weak axis): I0 for every pose."""

    def score_pair(self, target_pts, source_pts, T, sensor):
        return np.eye(5)[0], None


def test_weak_axis_candidate_takes_the_motion_model_along_the_axis_and_the_evidence_chooses(drive):
    T_true = drive.gt_relative(drive.edges[0])
    axis = np.array([1.0, 0.0, 0.0])
    motion = T_true.copy()
    motion[:3, 3] += 0.7 * axis  # the motion model says 0.7 m further along the weak axis
    drive.constraints[0] = Constraint(0.001, tuple(axis))  # target scan 0 as if in a corridor along x
    edge, speeds = Edge(0, 1, T_true, "odometry"), drive.speeds
    try:
        drive.speeds = None  # a motion model from the neighbours alone
        by_fact = repair_edge(TruthPredictor(drive), drive, edge, motion=motion, global_search=False)
        by_evidence = repair_edge(_Blind(drive), drive, edge, motion=motion, global_search=False, near=motion)
        drive.speeds = speeds  # and with the simulated speedometer's
        measured = repair_edge(_Blind(drive), drive, edge, motion=motion, global_search=False, near=motion)
    finally:
        drive.constraints.pop(0)
        drive.speeds = speeds
    weak = next(v for v in by_fact.verdicts if v.candidate.source == WEAK_SOURCE)
    assert weak.candidate.T[0, 3] == pytest.approx(motion[0, 3], abs=1e-9)  # along the axis: the motion model's
    assert abs(weak.candidate.T[1, 3] - T_true[1, 3]) < 0.03  # across it: the registration's
    # the scene is not really a corridor: GICP from the motion guess returns to the truth, which FACT prefers
    assert by_fact.weak_axis is None and by_fact.best.candidate.source != WEAK_SOURCE
    assert np.linalg.norm(by_fact.best.candidate.T[:3, 3] - T_true[:3, 3]) < 0.03
    # a FACT that sees nothing: the candidate nearest the motion model's guess, whose weak axis the graph decides
    assert by_evidence.best.candidate.source == WEAK_SOURCE and by_evidence.weak_axis == tuple(axis)
    assert not by_evidence.measured_axis
    # with measured speeds the motion model's distance along the axis is a measurement: the edge keeps it
    assert (
        speeds is not None
        and measured.best.candidate.source == WEAK_SOURCE
        and measured.weak_axis is None
        and measured.measured_axis
    )


def test_keep_along_axis_and_information_without_axis():
    T = from_xyz_rpy(1.0, 2.0, 3.0, 0.1, -0.2, 0.3)
    ref = from_xyz_rpy(5.0, -1.0, 0.0, 0.0, 0.0, 0.0)
    axis = np.array([0.0, 3.0, 4.0]) / 5.0
    out = keep_along_axis(T, ref, axis)
    assert out[:3, :3] == pytest.approx(T[:3, :3])
    assert axis @ out[:3, 3] == pytest.approx(axis @ ref[:3, 3])
    assert np.cross(axis, out[:3, 3] - T[:3, 3]) == pytest.approx(np.zeros(3))  # moved along the axis only
    info = information_without_axis(np.diag([4.0, 4, 4, 9, 9, 9]), T, axis)
    b = T[:3, :3].T @ axis  # the axis seen in the source frame (right perturbation)
    assert info @ np.r_[0, 0, 0, b] == pytest.approx(np.zeros(6), abs=1e-12)
    ortho = np.cross(b, [1.0, 0, 0])
    ortho /= np.linalg.norm(ortho)
    assert np.r_[0, 0, 0, ortho] @ info @ np.r_[0, 0, 0, ortho] == pytest.approx(9.0)
    assert info == pytest.approx(info.T)


def test_the_shipped_model_verifies_a_gross_repair(drive):
    """An 8 m / 30 deg error recovered by the candidate search and judged I0-I1 by the shipped model."""
    from fact.predict import Predictor

    T_true = drive.gt_relative(drive.edges[0])
    r = repair_edge(Predictor("pcr"), drive, Edge(0, 1, T_true @ GROSS, "odometry"))
    assert r.before.predicted_class == 4 and r.improves
    assert r.best.prediction.predicted_class <= 1 and _eps(drive, r.best.candidate.T) < 0.05


def corridor(rng, n=6000, half_width=2.0, length=40.0):
    """Points on a straight corridor along x: floor, ceiling and two walls, nothing that fixes x."""
    x = rng.uniform(-length / 2, length / 2, n)
    u = rng.uniform(-1, 1, n)
    side = rng.integers(0, 4, n)
    y = np.where(side < 2, np.where(side == 0, -half_width, half_width), u * half_width)
    z = np.where(side < 2, 1.5 + 1.5 * u, np.where(side == 2, 0.0, 3.0))
    return np.stack([x, y, z], 1)


def test_refine_holding_axis_fixes_the_five_constrained_degrees_and_keeps_the_sixth():
    rng = np.random.default_rng(3)
    target = corridor(rng)
    T_true = from_xyz_rpy(1.2, 0.0, 0.0, 0.0, 0.0, 0.0)  # the source scan 1.2 m further along
    source = (target - T_true[:3, 3]) + rng.normal(0, 0.005, target.shape)
    start = from_xyz_rpy(1.2, 0.3, -0.1, 0.01, -0.01, 0.04)  # right along x, off across it and in rotation
    T, fitness = refine_holding_axis(source, target, start, np.array([1.0, 0.0, 0.0]))
    assert pose_distance(T, T_true) < 0.02 and fitness > 0.85  # the 1.2 m past the end and the corners miss
    held = from_xyz_rpy(0.7, 0.3, -0.1, 0.01, -0.01, 0.04)  # 0.5 m short along x: held there, the rest fixed
    T, _ = refine_holding_axis(source, target, held, np.array([1.0, 0.0, 0.0]))
    assert T[0, 3] == pytest.approx(0.7, abs=1e-3)
    assert np.linalg.norm(T[1:3, 3]) < 0.01 and rotation_angle(T) < 1e-3
