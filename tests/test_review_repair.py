"""Repairs in the review: the candidate search verified by FACT, no silent non-fixes, and fix-every-flagged
by repair; FACT is stood in for by a scorer of the true error, so every verdict has a known answer."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from simdrive import urban_drive

from fact.geometry import epsilon, from_xyz_rpy, pcr_class, relative
from fact.io.scene import load_scene, save_scene
from fact.repair import WEAK_SOURCE
from fact.verdicts import summarise
from factviz.journal import JOURNAL_NAME
from factviz.review import NoImprovement, Review

GROSS = from_xyz_rpy(6.0, 5.0, 0.3, 0.0, 0.0, np.radians(30))


class TruthPredictor:
    """Scores a pair (one-hot) by the class of its true error in one scene."""

    name, model_id = "truth", "truth"

    def __init__(self, scene):
        self.scene = scene

    def score_pair(self, target_pts, source_pts, T, sensor):
        s = self.scene
        i = next(k for k, sc in enumerate(s.scans) if sc.points is target_pts or np.array_equal(sc.points, target_pts))
        j = next(k for k, sc in enumerate(s.scans) if sc.points is source_pts or np.array_equal(sc.points, source_pts))
        probs = np.zeros(5)
        probs[int(pcr_class(epsilon(s.scans[j].points, relative(s.gt_poses[i], s.gt_poses[j]), T)))] = 1.0
        return probs, None


@pytest.fixture(scope="module")
def drive():
    return urban_drive("review-repair", 3, 5)


def _review(scene, bad: dict[int, np.ndarray], root=None) -> Review:
    """A review of the drive's exact odometry with the edges in ``bad`` off by the given errors, scored by truth."""
    scene.edges = [e.__class__(e.target, e.source, scene.gt_relative(e), e.kind) for e in scene.edges]
    for k, err in bad.items():
        scene.edges[k].T = scene.edges[k].T @ err
    fake = TruthPredictor(scene)
    preds = [summarise(fake.score_pair(scene.scans[e.target].points, scene.scans[e.source].points, e.T, None)[0],
                       e.target, e.source, e.kind) for e in scene.edges]  # fmt: skip
    return Review(scene, preds, predictor=fake, root=root)


def test_a_gross_error_is_repaired_and_fixed(drive):
    r = _review(drive, {1: GROSS})
    p = r.propose_repair(1)
    assert p.action == "repair" and p.improves and p.prediction.predicted_class == 0
    assert {v.candidate.source for v in p.candidates} >= {"current"} and len(p.candidates) >= 2
    r.apply(p)
    assert r.states[1].status == "fixed" and r.states[1].settled and r.true_epsilon(1) < 0.03


def test_no_improvement_needs_confirmation(drive):
    r = _review(drive, {})
    p = r.propose_repair(2)
    assert not p.improves and p.prediction.predicted_class == 0
    with pytest.raises(NoImprovement, match="confirm"):
        r.apply(p)
    assert r.states[2].status == "unreviewed" and not r.can_undo
    r.apply(p, confirm=True)
    assert r.states[2].status == "changed" and r.states[2].settled  # the expert's word, and not flagged


def test_an_applied_edge_still_flagged_stays_queued(drive):
    r = _review(drive, {})
    worse = r.propose_snap(0, r.states[0].edge.T @ GROSS)
    assert worse.prediction.predicted_class == 4 and not worse.improves
    r.apply(worse, confirm=True)
    s = r.states[0]
    assert s.status == "changed" and not s.settled and 0 in r.queue(reviewed=False)


def test_fix_every_flagged_edge_repairs_a_run_of_bad_edges(drive, tmp_path):
    save_scene(drive, tmp_path / "s")
    scene = load_scene(tmp_path / "s")
    scene.gt_poses = drive.gt_poses
    r = _review(scene, {1: GROSS, 2: from_xyz_rpy(-3.0, 4.0, 0.0, 0.0, 0.0, np.radians(-20))}, root=tmp_path / "s")
    entry = r.fix_flagged("repair")
    assert entry is not None and sorted(map(tuple, entry.edges)) == [(1, 2), (2, 3)]
    assert entry.note == "repair: 2 improved, 0 unchanged, 0 refused"
    assert all(r.states[k].status == "fixed" and r.true_epsilon(k) < 0.03 for k in (1, 2))
    assert np.allclose(r.poses[:, :3, 3], r.scene.gt_poses[:, :3, 3] - r.scene.gt_poses[0, :3, 3] + r.poses[0, :3, 3],
                       atol=0.1)  # fmt: skip
    assert r.fix_flagged("repair") is None and r.last_fix_note == "nothing flagged"  # nothing flagged is left
    r.undo()
    assert r.states[1].status == r.states[2].status == "unreviewed"
    lines = [json.loads(x) for x in (tmp_path / "s" / JOURNAL_NAME).read_text().splitlines()]
    assert [x["action"] for x in lines] == ["fix_flagged", "undo"]
    again = Review(r.scene, [s.prediction for s in r.original], predictor=r.predictor, root=tmp_path / "s")
    assert [s.status for s in again.states] == [s.status for s in r.states]
    again.redo()
    assert again.states[1].status == "fixed"


def test_a_weak_axis_repair_leaves_that_axis_to_the_graph(drive, tmp_path):
    from fact.mapping.degeneracy import Constraint
    from factviz.review import WEAK_AXIS_KEEP

    save_scene(drive, tmp_path / "s")
    scene = load_scene(tmp_path / "s")
    scene.gt_poses, scene.speeds = drive.gt_poses, None  # no measured speeds: the motion model guesses the axis
    r = _review(scene, {2: from_xyz_rpy(0.6, 0.0, 0.0, 0.0, 0.0, 0.0)}, root=tmp_path / "s")
    for e in r.states:  # an information that constrains every direction alike
        e.edge.information = np.eye(6) * 100.0
    axis = np.array([1.0, 0.0, 0.0])
    scene.constraints[2] = Constraint(0.001, tuple(axis))  # scan 2 as if in a corridor along its x
    found = r.propose_repair(2)
    weak = next(v for v in found.candidates if v.candidate.source == WEAK_SOURCE)
    assert weak.candidate.T[0, 3] == pytest.approx(r._motion_guess(2, {2})[0, 3], abs=1e-9)  # the motion model's
    if found.method == WEAK_SOURCE:
        p = found
    else:  # scan 2 is no real corridor: GICP from the measurement lands as near the motion model's guess
        assert found.improves and r.true_epsilon(2, found.T) < 0.01 and r.true_epsilon(2, weak.candidate.T) < 0.01
        p = replace(found, T=weak.candidate.T, prediction=weak.prediction, method=WEAK_SOURCE, weak_axis=tuple(axis))
    assert p.weak_axis == tuple(axis) and p.improves
    r.apply(p)
    info = r.states[2].edge.information
    b = p.T[:3, :3].T @ axis
    assert np.r_[0, 0, 0, b] @ info @ np.r_[0, 0, 0, b] == pytest.approx(100.0 * WEAK_AXIS_KEEP)
    line = json.loads((tmp_path / "s" / JOURNAL_NAME).read_text().splitlines()[-1])
    assert line["weak_axes"] == [list(axis)]
    again = Review(r.scene, [s.prediction for s in r.original], predictor=r.predictor, root=tmp_path / "s")
    for k, e in enumerate(again.states):
        if k != 2:
            assert np.array_equal(e.edge.information, r.scene.edges[k].information)
    assert np.allclose(again.states[2].edge.T, p.T)
    along = np.r_[0, 0, 0, b]
    assert along @ again.states[2].edge.information @ along == pytest.approx(
        WEAK_AXIS_KEEP * along @ r.scene.edges[2].information @ along
    )  # replayed from the journal: the scene's own information, the axis taken out again


def test_with_measured_speeds_a_weak_axis_repair_keeps_that_axis(drive, tmp_path):
    from fact.mapping.degeneracy import Constraint

    save_scene(drive, tmp_path / "s")
    scene = load_scene(tmp_path / "s")
    scene.gt_poses = drive.gt_poses
    assert scene.speeds is not None  # the simulated speedometer's
    r = _review(scene, {2: from_xyz_rpy(0.6, 0.0, 0.0, 0.0, 0.0, 0.0)})
    for e in r.states:
        e.edge.information = np.eye(6) * 100.0
    scene.constraints[2] = Constraint(0.001, (1.0, 0.0, 0.0))
    assert "kinematics" in r.flags(2) and r.kinematics[2].worst == "measured_speed"  # 0.6 m off the speeds
    p = r.propose_repair(2)
    assert p.weak_axis is None and p.improves and "measured speeds" in p.note
    r.apply(p)
    assert np.array_equal(r.states[2].edge.information, np.eye(6) * 100.0) and r.true_epsilon(2) < 0.1


class BlindPredictor(TruthPredictor):
    """A FACT that sees no error at all (a slide along a weak axis looks aligned to it): always I0."""

    def score_pair(self, target_pts, source_pts, T, sensor):
        return np.eye(5)[0], None


def test_an_edge_only_the_registration_flags_is_fixed_when_the_repair_moves_it(drive):
    r = _review(drive, {2: from_xyz_rpy(0.4, 0.0, 0.0, 0.0, 0.0, 0.0)})
    r.predictor = BlindPredictor(drive)
    for k, s in enumerate(r.states):  # FACT blind on every edge; the registration moves edge 2 on by 0.4 m
        s.prediction = replace(summarise(np.eye(5)[0], s.edge.target, s.edge.source, s.edge.kind),
                               drift_m=0.4 if k == 2 else 0.0)  # fmt: skip
    r._recompute()
    assert r.flags(2) == ("registration", "kinematics") and r.fact_blind(2) and not r.flags(1)  # and the speeds
    same = r.propose_snap(2, r.states[2].edge.T)  # moves nothing: no fix though FACT's verdict holds
    assert not same.improves
    with pytest.raises(NoImprovement, match="does not move the edge"):
        r.apply(same)
    p = r.propose_repair(2)
    assert p.improves and p.prediction.predicted_class == 0
    r.apply(p)
    assert r.states[2].status == "fixed" and r.true_epsilon(2) < 0.03 and not r.flags(2)
    assert not r.propose_repair(1).improves  # an edge nothing flags: FACT alone judges, and sees no gain
