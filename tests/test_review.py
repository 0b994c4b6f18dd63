"""The review model: queue order, snap/accept/reject, undo/redo, propagation, conflicts, journal replay."""

import json
import warnings

import numpy as np
import pytest

from fact.errors import FactError
from fact.geometry import from_xyz_rpy, pose_distance, relative
from fact.io.scene import Edge, Scan, Scene, odometry_edges, save_scene
from fact.mapping.degeneracy import translation_constraint
from fact.sensors import HDL32E
from fact.verdicts import summarise
from factviz.journal import JOURNAL_NAME, Journal
from factviz.review import MOVED_M, Conflict, NoImprovement, Proposal, Review

BAD = 3  # index of the odometry edge made wrong


def _scene(loop: bool = True) -> Scene:
    rng = np.random.default_rng(0)
    n = 8
    scans = [Scan(rng.uniform(-10, 10, size=(300, 3)).astype(np.float32)) for _ in range(n)]
    gt = np.stack([from_xyz_rpy(2.0 * k, 0.1 * k**1.5, 0, 0, 0, 0.05 * k) for k in range(n)])
    edges = odometry_edges(gt)
    edges[BAD].T = edges[BAD].T @ from_xyz_rpy(0.8, 0.0, 0, 0, 0, 0.02)  # a sliding failure
    if loop:
        edges.append(Edge(0, n - 1, relative(gt[0], gt[-1]), "loop"))
    poses = np.empty_like(gt)
    poses[0] = gt[0]
    for e in edges[: n - 1]:
        poses[e.source] = poses[e.target] @ e.T
    return Scene(scans, poses, edges, HDL32E, gt_poses=gt, name="r", timestamps=0.25 * np.arange(n))  # 8 m/s


def _preds(scene: Scene):
    out = []
    for k, e in enumerate(scene.edges):
        p = np.full(5, 0.02)
        p[4 if k == BAD else (1 if k == 5 else 0)] = 0.92
        out.append(summarise(p / p.sum(), e.target, e.source, e.kind))
    return out


def _snap(review: Review, k: int, T: np.ndarray) -> Proposal:
    p = np.array([0.9, 0.04, 0.03, 0.02, 0.01])
    e = review.states[k].edge
    return Proposal(k, "snap", T, summarise(p, e.target, e.source, e.kind), review.states[k].revision)


def test_queue_is_worst_first_and_filters():
    r = Review(_scene(), _preds(_scene()))
    q = r.queue()
    assert q[0] == BAD and len(q) == len(r)
    assert q.index(5) < min(q.index(k) for k in (0, 1, 2, 4, 6))  # I1 before the I0 odometry
    # the one loop, 0.8 m off the chain through BAD, is what the robust solve gives way on: the map flags it
    assert r.flags(len(r) - 1) == ("map",) and q[1] == len(r) - 1
    assert r.queue(classes={4}) == [BAD]
    assert r.queue(kinds={"loop"}) == [len(r) - 1]
    assert r.queue(min_confidence=0.95) == []
    r.accept(BAD)
    assert BAD not in r.queue(reviewed=False) and r.queue(reviewed=True) == [BAD]


def test_snap_rechains_an_odometry_only_graph_and_undo_restores():
    scene = _scene(loop=False)
    r = Review(scene, _preds(scene))
    before = r.poses.copy()
    r.apply(_snap(r, BAD, scene.gt_relative(scene.edges[BAD])))
    assert np.allclose(r.poses, scene.gt_poses, atol=1e-9)  # the only bad edge fixed: the chain is the truth
    assert r.states[BAD].status == "fixed" and r.states[BAD].prediction.predicted_class == 0
    assert r.affected == {BAD}  # re-chained: the other pairs keep their relative placement
    r.undo()
    assert np.array_equal(r.poses, before) and r.states[BAD].status == "unreviewed"
    r.redo()
    assert np.allclose(r.poses, scene.gt_poses, atol=1e-9)


def test_with_loops_the_graph_is_optimised_and_the_expert_edge_is_hard():
    scene = _scene()
    r = Review(scene, _preds(scene))
    T_fix = scene.gt_relative(scene.edges[BAD])
    r.apply(_snap(r, BAD, T_fix))
    assert np.allclose(r.implied(BAD), T_fix, atol=1e-5)  # hard: the optimiser does not bend it
    assert np.abs(r.poses[:, :3, 3] - scene.gt_poses[:, :3, 3]).max() < 1e-4  # consistent graph: the truth


def test_optimisation_spreads_a_remaining_error_until_the_loop_is_rejected():
    scene = _scene()
    r = Review(scene, _preds(scene))
    r.accept(0)  # any change triggers the solve: the loop pulls against the bad edge
    moved = r.implied(BAD)
    assert not np.allclose(moved, scene.edges[BAD].T, atol=1e-3)
    r.reject(len(r) - 1)
    assert np.allclose(r.poses, scene.poses, atol=1e-6)  # no loop: the chain again
    with pytest.raises(FactError, match="only loop closures"):
        r.reject(BAD)


def test_a_stale_proposal_conflicts():
    scene = _scene()
    r = Review(scene, _preds(scene))
    tab1 = _snap(r, BAD, scene.gt_relative(scene.edges[BAD]))
    tab2 = _snap(r, BAD, np.eye(4))
    r.apply(tab1, client="tab1")
    with pytest.raises(Conflict):
        r.apply(tab2, client="tab2")
    r.undo()  # undo also changes the edge: a proposal made before it is stale too
    with pytest.raises(Conflict):
        r.apply(tab1)


def test_journal_replay_resumes_exactly(tmp_path):
    scene = _scene()
    save_scene(scene, tmp_path / "s")
    from fact.io.scene import load_scene

    s = load_scene(tmp_path / "s")
    r = Review(s, _preds(s), root=tmp_path / "s")
    r.apply(_snap(r, BAD, s.gt_relative(s.edges[BAD])))
    r.accept(2)
    r.reject(len(r) - 1)
    r.undo()
    r.accept(6)  # clears the redo stack
    lines = (tmp_path / "s" / JOURNAL_NAME).read_text().splitlines()
    assert [json.loads(x)["action"] for x in lines] == ["snap", "accept", "reject", "undo", "accept"]
    undo = json.loads(lines[3])  # names what it took back: the reject, entry 3, of the loop edge
    assert undo["reverts"] == 3 and undo["edges"] == [list(s.edges[-1].key)] and "undo of reject #3" in undo["note"]
    first = json.loads(lines[0])
    assert first["edges"] == [[BAD, BAD + 1]] and np.allclose(first["T_before"][0], s.edges[BAD].T)
    again = Review(load_scene(tmp_path / "s"), _preds(s), root=tmp_path / "s")
    assert [x.status for x in again.states] == [x.status for x in r.states]
    assert np.array_equal(again.poses, r.poses)
    # the re-scoring they await resumes on open: the edges the journal moved as a whole (solved once, at the end)
    opened = Review(load_scene(tmp_path / "s"), _preds(s))
    ends = np.array([e.key for e in s.edges])
    implied = [relative(P[ends[:, 0]], P[ends[:, 1]]) for P in (opened.poses, again.poses)]
    moved = set(np.flatnonzero(pose_distance(*implied) > MOVED_M).tolist())
    assert again.affected == moved and moved and moved <= r.affected
    assert not again.can_redo and again.can_undo
    again.undo()
    assert again.states[6].status == "unreviewed" and again.states[len(r) - 1].status == "unreviewed"


def test_a_replayed_journal_solves_the_map_once(tmp_path, monkeypatch):
    """A sequence's graph takes seconds to solve: reopening a journal of many changes solves it once, at the end,
    to the map the live session had."""
    import shutil

    import factviz.review as review
    from fact.io.scene import load_scene

    save_scene(_scene(), tmp_path / "s")
    s = load_scene(tmp_path / "s")
    r = Review(s, _preds(s), root=tmp_path / "s")
    assert r.has_loops
    r.apply(_snap(r, BAD, s.gt_relative(s.edges[BAD])))
    r.accept(2)
    r.reject(len(r) - 1)
    r.undo()
    r.accept(6)
    shutil.rmtree(tmp_path / "s" / review.CACHE_DIR)  # no solved map on disk to read instead
    calls = []
    solve = review.solve_map
    monkeypatch.setattr(review, "solve_map", lambda *a: calls.append(1) or solve(*a))
    again = Review(load_scene(tmp_path / "s"), _preds(s), root=tmp_path / "s")
    assert len(calls) == 1
    assert np.allclose(again.poses, r.poses, atol=1e-9)
    assert [x.status for x in again.states] == [x.status for x in r.states]


def test_a_cut_last_journal_line_is_set_aside_and_a_bad_middle_line_is_an_error(tmp_path):
    path = tmp_path / JOURNAL_NAME
    j = Journal(path)
    from factviz.journal import Entry

    j.append(Entry(1, "accept", [(0, 1)], [None], [None], [None], [None]))
    with open(path, "a") as f:
        f.write('{"seq": 2, "action": "acc')
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        assert len(j.read()) == 1
    assert "moved to" in str(w[0].message)
    assert (tmp_path / (JOURNAL_NAME + ".torn")).read_text().startswith('{"seq": 2')
    j.append(Entry(2, "accept", [(1, 2)], [None], [None], [None], [None]))
    assert [e.seq for e in j.read()] == [1, 2]
    path.write_text(path.read_text().replace('"seq":1', '"seq":1,,'))
    with pytest.raises(FactError, match="unreadable journal entry"):
        j.read()


def test_fix_flagged_with_ground_truth_is_one_undoable_step():
    scene = _scene(loop=False)
    r = Review(scene, _preds(scene))
    r.fix_flagged("gt")
    assert r.states[BAD].status == "fixed" and np.allclose(r.poses, scene.gt_poses, atol=1e-9)
    r.undo()
    assert np.allclose(r.poses, scene.poses)


def test_motion_guess_comes_from_the_good_neighbours():
    scene = _scene(loop=False)
    steady = from_xyz_rpy(2.0, 0.0, 0.0, 0.0, 0.0, 0.05)  # a constant-velocity drive, edge BAD slid by 0.8 m
    for k, e in enumerate(scene.edges):
        e.T = steady @ from_xyz_rpy(0.8, 0.0, 0, 0, 0, 0.02) if k == BAD else steady.copy()
    r = Review(scene, _preds(scene))
    assert np.allclose(r._motion_guess(BAD, {BAD}), steady, atol=1e-9)
    assert np.allclose(r._motion_guess(BAD, {BAD - 1, BAD, BAD + 1}), steady, atol=1e-9)  # across a run


def test_reregister_recovers_a_perturbed_edge_of_real_scans():
    from simdrive import urban_drive

    s = urban_drive("rr", seed=3, n_scans=2)
    s.edges[0].T = s.edges[0].T @ from_xyz_rpy(0.3, -0.2, 0.0, 0.0, 0.0, 0.02)
    r = Review(s)
    assert r.true_epsilon(0) > 0.3
    p = r.propose_reregister(0, "gicp")
    assert r.true_epsilon(0, p.T) < 0.03 and p.fitness_after > p.fitness_before
    assert p.prediction is None and p.error == "no model loaded"
    with pytest.raises(NoImprovement):  # no model loaded: FACT cannot judge it, so it needs the expert's word
        r.apply(p)
    r.apply(p, confirm=True)
    assert r.states[0].status == "changed" and r.states[0].action == "reregister" and r.true_epsilon(0) < 0.03


def test_constraint_is_the_target_scans_and_computed_once():
    s = _scene()
    r = Review(s, _preds(s))
    c = r.constraint(0)
    assert c == translation_constraint(s.scans[0].points) and r.constraint(0) is c
    # Edge 1's target is scan 1: its own entry.
    assert r.constraint(1) == translation_constraint(s.scans[1].points) and set(s.constraints) == {0, 1}


def test_undo_names_its_target_and_a_journal_that_disagrees_with_itself_is_refused(tmp_path):
    scene = _scene()
    save_scene(scene, tmp_path / "s")
    from fact.io.scene import load_scene

    s = load_scene(tmp_path / "s")
    r = Review(s, _preds(s), root=tmp_path / "s")
    assert r.undo_target is None and r.redo_target is None
    accepted = r.accept(2)
    r.accept(5)
    assert r.undo_target.seq == accepted.seq + 1
    r.undo()
    assert r.redo_target.edges == [s.edges[5].key] and r.undo_target.seq == accepted.seq
    path = tmp_path / "s" / JOURNAL_NAME
    lines = path.read_text().splitlines()
    tampered = json.loads(lines[-1]) | {"reverts": accepted.seq}  # claims to undo the first accept, not the last
    path.write_text("\n".join(lines[:-1] + [json.dumps(tampered)]) + "\n")
    with pytest.raises(
        FactError, match=f"undo of entry {accepted.seq}, but the last change is entry {accepted.seq + 1}"
    ):
        Review(load_scene(tmp_path / "s"), _preds(s), root=tmp_path / "s")


def test_the_history_buttons_say_whose_edit_they_take_back():
    from factviz.journal import Entry
    from factviz.view import _describe

    tab = "tab-1@2026-12-22T08:00:00"
    assert _describe(Entry(3, "snap", [(3, 4)], client=tab), tab) == "snap 3-4 (this tab)"
    many = Entry(4, "fix_flagged", [(1, 2), (3, 4), (5, 6), (7, 8)], client="tab-2@2026-12-22T08:00:00")
    assert _describe(many, tab) == "fix_flagged 1-2, 3-4, 5-6 and 1 more (another tab, tab-2)"
    assert _describe(Entry(5, "accept", [(1, 2)], client="tab-1@2026-12-21T09:00:00"), tab).endswith(
        "(an earlier session)"
    )


def test_scores_arriving_in_chunks_are_written_as_they_come(tmp_path):
    from types import SimpleNamespace

    from fact.io.scene import load_scene

    scene = _scene()
    root = save_scene(scene, tmp_path / "s")
    r = Review(load_scene(root), root=root, predictor=SimpleNamespace(name="m", model_id="abc"))
    preds = _preds(scene)
    r.set_predictions(preds[:4], [0, 1, 2, 3])
    rows = json.loads((root / "predictions.json").read_text())["edges"]
    assert ["probabilities" in x for x in rows] == [True] * 4 + [False] * (len(r) - 4)
    assert r.unscored == list(range(4, len(r)))  # what a stopped viewer scores on the next open
    r.accept(5)  # accepted before its score arrived: it keeps its status and gets the score of its measurement
    r.set_predictions(preds[4:], list(range(4, len(r))))
    assert all("probabilities" in x for x in json.loads((root / "predictions.json").read_text())["edges"])
    assert r.states[5].status == "accepted" and r.states[5].prediction == preds[5] and r.unscored == []
    assert Review.open(root).unscored == []


class _RecordingPredictor:
    """Scores every pair I0 and records which edges (by their scans) it was asked for, in order."""

    name, model_id = "recording", "0"

    def __init__(self, scene: Scene):
        self.scene, self.calls = scene, []

    def score_pair(self, target_pts, source_pts, T, sensor):
        ids = [next(i for i, s in enumerate(self.scene.scans) if s.points is pts) for pts in (target_pts, source_pts)]
        self.calls.append(next(k for k, e in enumerate(self.scene.edges) if [e.target, e.source] == ids))
        return np.array([0.9, 0.04, 0.03, 0.02, 0.01]), None


def test_rescoring_goes_on_screen_first_then_flagged_then_by_how_far_an_edge_moved():
    scene = _scene()
    pred = _RecordingPredictor(scene)
    r = Review(scene, _preds(scene), predictor=pred)
    r.accept(0)  # the first change solves the map: the loop pulls against the bad edge, every edge moves
    assert len(r.affected) >= 4 and BAD in r.affected
    order = r.rescore_order(on_screen=[6])
    flagged = [k for k in order if r.flags(k)]
    assert BAD in flagged and 6 not in flagged  # FACT calls BAD I4
    assert order[: 1 + len(flagged)] == [6, *flagged]  # on screen, then flagged, ...
    for group in (flagged, order[1 + len(flagged) :]):  # ... each by how far it moved
        assert [r.moved[k] for k in group] == sorted((r.moved[k] for k in group), reverse=True)
    shown = [6]
    done = r.rescore_affected(on_screen=lambda: shown)
    assert done == pred.calls == order and not r.affected and not r.moved
    assert all(r.states[k].map_prediction.predicted_class == 0 for k in done)
