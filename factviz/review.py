"""The review model: one scene's edges, their scores and review status, the expert's actions, undo/redo.

Plain Python, no drawing: the viser app calls it and redraws from it; tests drive it directly. One
``Review`` is shared by every browser tab of a server; mutations hold a lock, and a proposal made on an
edge that has changed since (another tab applied first) is refused with ``Conflict``.

Semantics:
- an edge's score is FACT's verdict on its measurement ``T`` (what ``fact predict`` scores);
- the map is the pose graph solved from the active (not rejected) edges: re-chained when it has no
  loop closures, optimised by gtsam Levenberg-Marquardt when it has, with every expert edge (fixed,
  changed or accepted) a hard constraint and the other loop closures robust (Cauchy kernel). Before any
  change the map is the scene's own poses;
- edges whose pose-implied transform the last change moved are ``affected``; ``rescore_affected``
  scores the pair as the map now places it (``map_prediction``), for the background thread;
- an expert edge keeps its information matrix (it is a hard constraint: only its T matters), but for a
  repair along a weak axis, where it keeps a trace of it (WEAK_AXIS_KEEP) so that the graph decides there;
- an applied proposal makes the edge "fixed" only when FACT scores it better than the measurement
  (fact.repair.improves) or, for an edge only the graph's evidence flags, when it moves the edge and FACT's
  verdict holds (fact.repair.holds); otherwise applying needs ``confirm`` and the edge is "changed";
- listeners are called after every change, with the lock held and from any thread: they must only
  note that a redraw is due (no blocking, no other locks);
- every action goes to the journal before it returns; reopening replays it (no re-scoring, no
  registration: the journal holds the results; the map solved once at the end, or where an entry's status
  needs the graph's evidence of its moment), and the edges whose implied transform the whole journal moved
  are ``affected``.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from fact.errors import INSUFFICIENT, FactError, FactWarning, InsufficientOverlap
from fact.geometry import BAD_CLASS, N_CLASSES, pose_distance, relative
from fact.io.scene import Edge, Scene, load_scene
from fact.mapping.degeneracy import Constraint, scan_constraint
from fact.predict import Predictor
from fact.triage import Evidence, flags, pair_flags, priority
from fact.verdicts import PREDICTIONS_FORMAT, EdgePrediction, Scored, Unscorable, summarise
from factviz.journal import JOURNAL_NAME, Entry, Journal, finite, matrix

CACHE_DIR = ".factviz_cache"  # in a scene folder: what the viewer computes once (solved map, overview, map level)

# fixed: applied and better than before (Review._improves); changed: applied on the expert's word though it is not
Status = Literal["unreviewed", "accepted", "fixed", "changed", "rejected"]
RegisterMethod = Literal["gicp", "icp_p2l"]
MOVED_M = 0.01  # an implied transform moved by more than this (translation + 10 m x angle) is affected
WEAK_AXIS_KEEP = 1e-6  # of an expert edge's information along a weak axis: x the hard scale, about a normal edge's


class Conflict(FactError):
    """The edge changed after the proposal was made (another tab applied an edit first)."""


@dataclass
class EdgeState:
    """What the review knows of one edge now."""

    edge: Edge  # T is the current measurement
    prediction: EdgePrediction | None  # score of edge.T
    unscorable: str = ""  # why FACT cannot judge the measurement (insufficient overlap); then prediction is None
    status: Status = "unreviewed"
    revision: int = 0  # bumped by every change of this edge
    action: str = ""  # the journal action that last changed it (snap, reregister, fix_flagged, accept, reject)
    map_prediction: EdgePrediction | None = None  # score of the pair as the current map places it

    @property
    def verdict(self) -> Scored:
        """FACT's verdict on the measurement: its prediction, Unscorable, or None (not scored yet)."""
        return Unscorable.of(self.edge, self.unscorable) if self.unscorable else self.prediction

    @property
    def verdict_label(self) -> str:
        """The verdict in a word: "I<class>", "insufficient overlap" or "unscored"."""
        if self.prediction is not None:
            return f"I{self.prediction.predicted_class}"
        return INSUFFICIENT if self.unscorable else "unscored"

    @property
    def expert(self) -> bool:
        return self.status in ("accepted", "fixed", "changed")

    @property
    def still_flagged(self) -> bool:
        """Applied (fixed or changed) and still flagged by FACT: it stays in the queue."""
        return self.status in ("fixed", "changed") and flagged(self.prediction)

    @property
    def settled(self) -> bool:
        """Reviewed and done with: accepted, rejected, or applied and no longer flagged (else it stays queued)."""
        return self.status in ("accepted", "rejected") or (self.status != "unreviewed" and not flagged(self.prediction))

    @property
    def active(self) -> bool:
        return self.status != "rejected"


@dataclass
class Proposal:
    """A candidate new measurement for one edge, scored, not yet applied."""

    index: int
    action: Literal["snap", "reregister", "repair"]
    T: np.ndarray
    prediction: EdgePrediction | None
    revision: int
    features: object | None = None  # PairFeatures of the new estimate, for display
    fitness_before: float | None = None
    fitness_after: float | None = None
    method: str = ""
    error: str = ""  # why it could not be scored (e.g. nothing co-visible)
    unscorable: str = ""  # why the pair has insufficient overlap at T: applied, the edge is in that state
    improves: bool = False  # better than the measurement (Review._improves)
    candidates: list = field(default_factory=list)  # repair: fact.repair.Verdict of every candidate, best first
    note: str = ""  # e.g. the weak axis whose translation the motion model gave
    weak_axis: tuple[float, float, float] | None = None  # that axis (target frame): the graph decides along it


class NoImprovement(FactError):
    """Applying a proposal that FACT does not score better than the measurement, without confirmation."""


@dataclass
class _Change:
    """One undoable step: the states of the edges it touched, before and after."""

    entry: Entry
    before: dict[int, EdgeState]
    after: dict[int, EdgeState] = field(default_factory=dict)


def _verdict(p: Scored) -> tuple[EdgePrediction | None, str]:
    """(prediction, why unscorable) of a verdict."""
    return (None, p.reason) if isinstance(p, Unscorable) else (p, "")


def _row_verdict(r: dict, e: Edge) -> Scored:
    """An edge's verdict from its predictions.json row."""
    if "probabilities" in r:
        return replace(summarise(r["probabilities"], e.target, e.source, e.kind), drift_m=r.get("drift_m"))
    if r.get("error") == INSUFFICIENT:
        return Unscorable.of(e, str(r.get("reason", "")))
    return None


def read_predictions(path: Path, scene: Scene) -> tuple[list[Scored] | None, str, str]:
    """Predictions, model name and model_id from predictions.json if it is for this scene's edges (else None, with
    a warning)."""
    if not path.is_file():
        return None, "", ""
    try:
        doc = json.loads(path.read_text())
        if not isinstance(doc, dict) or not isinstance(doc.get("edges"), list):
            raise ValueError("not a predictions document")
        if doc.get("task", "pcr") != "pcr":
            raise ValueError(f"it holds {doc.get('task')} levels, not the five PCR classes")
        rows = doc["edges"]
        if not all(isinstance(r, dict) and _row_ok(r) for r in rows):
            raise ValueError(f"an edge's probabilities are not {N_CLASSES} finite numbers or its drift_m not one")
        if [(r.get("target"), r.get("source")) for r in rows] != [e.key for e in scene.edges]:
            raise ValueError("its edges are not the scene's")
    except (ValueError, KeyError, TypeError, RecursionError) as exc:
        warnings.warn(f"{path}: ignored ({exc}); the scene will be re-scored", FactWarning, stacklevel=2)
        return None, "", ""
    preds = [_row_verdict(r, e) for r, e in zip(rows, scene.edges)]
    if not isinstance(fmt := doc.get("format", 1), int) or fmt < PREDICTIONS_FORMAT:
        warnings.warn(f"{path} has no registration drift (an older format); re-run `fact predict` for that "
                      "evidence", FactWarning, stacklevel=2)  # fmt: skip
    return preds, str(doc.get("model", "")), str(doc.get("model_id", ""))


def _row_ok(r: dict) -> bool:
    """Whether a predictions.json row's probabilities and drift, where given, are finite numbers."""
    probs_ok = "probabilities" not in r or finite(r["probabilities"], (N_CLASSES,))
    return probs_ok and (r.get("drift_m") is None or finite(r["drift_m"], ()))


class Review:
    """The review of one scene."""

    def __init__(
        self,
        scene: Scene,
        predictions: list[Scored] | None = None,
        *,
        root: str | Path | None = None,
        predictor: Predictor | None = None,
        model_name: str = "",
    ):
        self.scene = scene
        self.model_name = model_name or (predictor.name if predictor is not None else "")
        self.root = Path(root) if root is not None else None
        self.predictor = predictor
        preds = predictions if predictions is not None else [None] * len(scene.edges)
        if len(preds) != len(scene.edges):
            raise FactError(f"{len(preds)} predictions for {len(scene.edges)} edges")
        self.states = [EdgeState(replace(e, T=e.T.copy()), *_verdict(p)) for e, p in zip(scene.edges, preds)]
        self.original = [replace(s) for s in self.states]
        self.index = {s.edge.key: k for k, s in enumerate(self.states)}
        self.poses = np.array(scene.poses, dtype=np.float64)
        self.affected: set[int] = set()
        # of each affected edge: how far (m, pose_distance) its implied transform moved
        self.moved: dict[int, float] = {}
        self.lock = threading.RLock()
        self.listeners: list[Callable[[Review], None]] = []
        self._done: list[_Change] = []
        self._undone: list[_Change] = []
        self._seq = 0
        self._replaying = False  # True while the journal is re-applied: nothing is logged or announced
        # the map and evidence not solved for the edges as they are: solved when next read, or once the journal
        # is replayed (a sequence's graph takes seconds to solve)
        self._stale = True
        self._solved: dict[str, np.ndarray] = {}  # _solve's last results, by what they were solved from
        self.last_fix_note = ""  # what the last fix_flagged did, also when it applied nothing
        self.journal = Journal(self.root / JOURNAL_NAME) if self.root is not None else None
        if self.journal is not None:
            self._replay(self.journal.read())
        if self._stale:
            self._recompute()

    @classmethod
    def open(cls, root: str | Path, predictor: Predictor | None = None) -> Review:
        """A scene folder with its predictions.json (when it matches) and its journal replayed."""
        root = Path(root)
        scene = load_scene(root)
        preds, name, made_by = read_predictions(root / "predictions.json", scene)
        if preds is not None and predictor is not None and predictor.model_id not in ("", made_by):
            warnings.warn(f"{root / 'predictions.json'} was made by another version of the model "
                          f"({made_by or 'unknown'}, loaded {predictor.model_id}); re-run `fact predict` "
                          "to refresh the scores", FactWarning, stacklevel=2)  # fmt: skip
        return cls(scene, preds, root=root, predictor=predictor, model_name=name)

    # ---- reading -------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.states)

    @property
    def has_loops(self) -> bool:
        return any(s.edge.kind == "loop" and s.active for s in self.states)

    @property
    def unscored(self) -> list[int]:
        """Edges not scored yet (those of insufficient overlap are judged: not to be scored again)."""
        return [k for k, s in enumerate(self.states) if s.prediction is None and not s.unscorable and s.active]

    def evidence(self, k: int) -> Evidence:
        """What FACT and the graph say of edge k now (fact.triage.Evidence)."""
        if self._stale:
            self._recompute()
        return Evidence(self.states[k].prediction, self.kinematics[k], self.cycles[k], self.map_moves[k])

    def priority(self, k: int) -> tuple[float, ...]:
        """Sort key, larger is worse: FACT and the graph's evidence together (fact.triage.priority)."""
        return priority(self.evidence(k))

    def flags(self, k: int) -> tuple[str, ...]:
        """What flags edge k: "fact", "registration", "map", "kinematics", "cycles" (fact.triage.flags)."""
        return flags(self.evidence(k))

    def _solve(self) -> np.ndarray:
        """The map of the active edges, expert edges hard (solve_map); the last few kept, and the latest in the
        scene folder (a sequence's graph takes seconds to optimise: a reopened scene finds it there)."""
        active = [s.edge for s in self.states if s.active]
        hard = {s.edge.key for s in self.states if s.expert}
        h = hashlib.sha1(np.ascontiguousarray(self.scene.poses, np.float64).tobytes())
        for e in active:
            h.update(repr((e.target, e.source, e.kind, e.key in hard)).encode())
            h.update(np.ascontiguousarray(e.T, np.float64).tobytes() + np.ascontiguousarray(e.information).tobytes())
        key = h.hexdigest()[:20]
        if key in self._solved:
            return self._solved[key].copy()
        path = None if self.root is None else self.root / CACHE_DIR / f"solved_{key}.npy"
        solved = None
        if path is not None and path.is_file():
            try:
                solved = np.load(path)
                solved = solved if solved.shape == self.poses.shape else None
            except (OSError, ValueError):
                solved = None  # unreadable: solve again
        if solved is None:
            solved = solve_map(self.scene.poses, active, hard)
            if path is not None:
                try:
                    _keep_only(path, solved)
                except OSError:
                    pass  # a read-only scene folder: no cache
        self._solved = {**dict(list(self._solved.items())[-3:]), key: solved}
        return solved.copy()

    def _evidence(self, solved: np.ndarray | None = None) -> None:
        """The graph's evidence on the edges as they are measured now (fact.mapping.evidence): how far the solved
        map (``solved``, solved here when None) moves each edge not the expert's, with loops; kinematics against
        the neighbours nothing else flags; the loops' cycles."""
        from fact.mapping.evidence import VehicleLimits, cycle_evidence, kinematic_evidence, map_disagreement

        edges = [s.edge for s in self.states]
        moves: list[float | None] = [None] * len(edges)
        if self.has_loops:
            moved = map_disagreement(self._solve() if solved is None else solved, edges)
            moves = [m if s.active and not s.expert else None for m, s in zip(moved, self.states)]
        self.map_moves = moves
        suspects = {
            k for k, (s, m) in enumerate(zip(self.states, moves)) if pair_flags(Evidence(s.prediction, map_m=m))
        }
        limits = VehicleLimits.from_dict(self.scene.meta.get("vehicle"))
        self.kinematics = kinematic_evidence(self.scene, limits, edges=edges, exclude=suspects)
        active = [s.active for s in self.states]
        self.cycles = [c if ok else None for c, ok in zip(cycle_evidence(self.scene, edges=edges), active)]

    def queue(
        self,
        *,
        classes: set[int] | None = None,
        min_confidence: float = 0.0,
        kinds: set[str] | None = None,
        reviewed: bool | None = None,
        suspects: bool = False,
    ) -> list[int]:
        """Edge indices, worst first, through the filters (confidence = probability of the predicted class;
        reviewed = settled: an applied edge that is still flagged counts as not reviewed; suspects: only edges that
        FACT or the graph's evidence flags)."""
        out = []
        for k, s in enumerate(self.states):
            p = s.prediction
            if classes is not None and (p is None or p.predicted_class not in classes):
                continue
            if min_confidence > 0 and (p is None or max(p.probabilities) < min_confidence):
                continue
            if kinds is not None and s.edge.kind not in kinds:
                continue
            if reviewed is not None and s.settled != reviewed:
                continue
            if suspects and not self.flags(k):
                continue
            out.append(k)
        return sorted(out, key=self.priority, reverse=True)

    def constraint(self, k: int) -> Constraint:
        """How well edge k's target scan pins down translation (fact.mapping.degeneracy), computed once per scan."""
        return scan_constraint(self.scene, self.states[k].edge.target)

    def true_epsilon(self, k: int, T: np.ndarray | None = None) -> float | None:
        """Ground-truth epsilon of edge k's measurement (or of T), when the scene has ground truth."""
        if self.scene.gt_poses is None:
            return None
        return self.scene.true_epsilon(self.states[k].edge, T)

    def implied(self, k: int) -> np.ndarray:
        """T_i_j as the current map places the pair."""
        e = self.states[k].edge
        return relative(self.poses[e.target], self.poses[e.source])

    @property
    def can_undo(self) -> bool:
        return bool(self._done)

    @property
    def can_redo(self) -> bool:
        return bool(self._undone)

    # ---- proposals -------------------------------------------------------------------------------
    def _score(self, k: int, T: np.ndarray) -> tuple[Scored, object | None, str]:
        """Verdict (Unscorable for insufficient overlap), features and, when it cannot be scored, why."""
        if self.predictor is None:
            return None, None, "no model loaded"
        e = self.states[k].edge
        try:
            probs, feats = self.predictor.score_pair(self.scene.scans[e.target].points, self.scene.scans[e.source].points,
                                                     T, self.scene.sensor)  # fmt: skip
        except InsufficientOverlap as exc:
            return Unscorable.of(e, str(exc)), None, f"{INSUFFICIENT}: {exc}"
        except FactError as exc:  # e.g. nothing co-visible: the proposal stays unscored
            return None, None, str(exc)
        return summarise(probs, e.target, e.source, e.kind), feats, ""

    def fact_blind(self, k: int) -> bool:
        """Whether only the graph's evidence flags edge k (FACT does not see its error: fact.repair)."""
        f = self.flags(k)
        return bool(f) and "fact" not in f

    def _improves(self, k: int, pred: EdgePrediction | None, T: np.ndarray | None = None) -> bool:
        """FACT scores ``pred`` better than the measurement or, for an edge only the evidence flags, a ``T`` that
        moves it keeps FACT's verdict (fact.repair.improves, holds)."""
        from fact.repair import holds, improves

        before = self.states[k].prediction
        if improves(pred, before):
            return True
        moves = T is not None and not _same_pose(T, self.states[k].edge.T)
        return moves and self.fact_blind(k) and holds(pred, before)

    def propose_snap(self, k: int, T: np.ndarray) -> Proposal:
        """The expert's hand-placed T for edge k, re-scored by FACT."""
        rev = self.states[k].revision
        verdict, feats, err = self._score(k, np.asarray(T, dtype=np.float64))
        pred, thin = _verdict(verdict)
        return Proposal(k, "snap", np.array(T, dtype=np.float64), pred, rev, feats, error=err, unscorable=thin,
                        improves=self._improves(k, pred, np.asarray(T, dtype=np.float64)))  # fmt: skip

    def repair_inputs(
        self, k: int, T_now: list[np.ndarray] | None = None, exclude: set[int] | None = None
    ) -> tuple[Edge, EdgePrediction | None, np.ndarray | None, np.ndarray | None]:
        """What the candidate search of edge k starts from: the edge (with ``T_now[k]`` when given), FACT's score of
        its measurement, the motion model's guess from the trusted edges around it (not in ``exclude``; default
        the suspects not yet settled) and, with loops, the pose the map implies."""
        s = self.states[k]
        edge = s.edge if T_now is None else replace(s.edge, T=T_now[k])
        if exclude is None:
            exclude = {j for j, o in enumerate(self.states) if self.flags(j) and not o.settled}
        motion = self._motion_guess(k, exclude - {k}, T_now) if edge.kind == "odometry" else None
        implied = self.implied(k) if self.has_loops else None
        return edge, s.prediction, motion, implied

    def propose_repair(self, k: int) -> Proposal:
        """The candidate search for edge k (fact.repair): its measurement, the motion model's guess, the pose the
        map implies and a global registration, each refined by GICP and scored by FACT; the best is proposed."""
        from fact.repair import repair_edge

        if self.predictor is None:
            raise FactError("no model loaded: the candidate search needs FACT to judge its candidates")
        with self.lock:
            rev = self.states[k].revision
            edge, before, motion, implied = self.repair_inputs(k)
        near = self._near(k, motion)
        r = repair_edge(self.predictor, self.scene, edge, before=before, motion=motion, implied=implied, near=near)
        axis = "" if r.weak_axis is None else ", ".join(f"{a:.2f}" for a in r.weak_axis)
        note = f"translation along the weak axis ({axis}) from the motion model" if axis else ""
        if r.measured_axis:
            note = "translation along the weak axis from the measured speeds"
        best = r.best
        if best is None:
            return Proposal(k, "repair", edge.T, None, rev, error="no candidate could be scored",
                            candidates=r.verdicts, note=note)  # fmt: skip
        c = best.candidate
        return Proposal(k, "repair", c.T, best.prediction, rev, fitness_after=c.fitness, method=c.source,
                        improves=self._improves(k, best.prediction, c.T), candidates=r.verdicts, note=note,
                        weak_axis=r.weak_axis)  # fmt: skip

    def propose_reregister(self, k: int, method: RegisterMethod = "gicp", init: np.ndarray | None = None) -> Proposal:
        """Re-register edge k from its current T (or from ``init``, e.g. a snapped pose), re-scored."""
        from fact.mapping.odometry import ODOMETRY_DEFAULTS
        from fact.mapping.registration import FINE, crop_range, register, reregister

        s = self.states[k]
        rev = s.revision
        init = s.edge.T if init is None else np.asarray(init, dtype=np.float64)
        src = crop_range(self.scene.scans[s.edge.source].points, self.scene.sensor)
        tgt = crop_range(self.scene.scans[s.edge.target].points, self.scene.sensor)
        kw = FINE if method == "gicp" else ODOMETRY_DEFAULTS.get(method, {})
        before = register(src, tgt, init, method, max_iter=0, **kw)  # fitness at the starting pose, as after
        res = reregister(src, tgt, init) if method == "gicp" else register(src, tgt, init, method, **kw)
        verdict, feats, err = self._score(k, res.T)
        pred, thin = _verdict(verdict)
        return Proposal(k, "reregister", res.T, pred, rev, feats, before.fitness, res.fitness, method, err,
                        unscorable=thin, improves=self._improves(k, pred, res.T))  # fmt: skip

    # ---- actions ---------------------------------------------------------------------------------
    def apply(self, proposal: Proposal, client: str = "", *, confirm: bool = False) -> Entry:
        """Make a proposal the edge's measurement (an expert edge from now on): "fixed" when it is better than
        before (``_improves``); one that is not needs ``confirm`` and leaves the edge "changed" (queued while flagged)."""
        with self.lock:
            k = proposal.index
            self._check_revision(k, proposal.revision)
            better = self._improves(k, proposal.prediction, proposal.T)
            if not better and not confirm:
                what = (
                    "The proposal does not move the edge, or FACT scores it worse"
                    if self.fact_blind(k)
                    else "FACT scores the proposal no better than the measurement"
                )
                raise NoImprovement(f"{what} ({_describe(self.states[k].prediction)} now, "
                                    f"{_describe(proposal.prediction)} proposed): confirm to apply it anyway")  # fmt: skip
            status = "fixed" if better else "changed"
            verdict = (
                Unscorable.of(self.states[k].edge, proposal.unscorable) if proposal.unscorable else proposal.prediction
            )
            change = (proposal.T, verdict, status, proposal.weak_axis)
            return self._commit(proposal.action, {k: change}, client, note=proposal.method)

    def accept(self, k: int, client: str = "", revision: int | None = None) -> Entry:
        """Mark edge k correct as it is (reviewed; a hard constraint from now on)."""
        with self.lock:
            self._check_revision(k, revision)
            s = self.states[k]
            return self._commit("accept", {k: (s.edge.T, s.verdict, "accepted")}, client)

    def reject(self, k: int, client: str = "", revision: int | None = None) -> Entry:
        """Remove loop closure k from the graph."""
        with self.lock:
            s = self.states[k]
            if s.edge.kind != "loop":
                raise FactError(f"edge {s.edge.key} is odometry: only loop closures can be rejected")
            self._check_revision(k, revision)
            return self._commit("reject", {k: (s.edge.T, s.verdict, "rejected")}, client)

    def fix_flagged(
        self,
        variant: Literal["gt", "repair"] = "repair",
        *,
        min_class: int = BAD_CLASS,
        client: str = "",
        progress: Callable[[int, int], None] | None = None,
        max_rounds: int = 3,
    ) -> Entry | None:
        """Every suspect edge not yet settled repaired in one undoable step: FACT's class >= min_class, or flagged
        by the graph's evidence (fact.triage).

        'gt' puts the ground-truth relative pose in (simulated scenes: the paper's comparison). 'repair' runs the
        candidate search (fact.repair) on each and applies only what is better (``_improves``); it repeats over the
        edges left, and those placed along a weak axis by the motion model alone, while a round improves any (a
        repaired neighbour gives the motion model a better guess). The entry's note says how many were improved,
        left unchanged (no other candidate) and refused (no candidate better); ``last_fix_note`` keeps it also
        when nothing was applied (None is returned then).
        """
        from fact.repair import repair_edge

        if variant == "gt" and self.scene.gt_poses is None:
            raise FactError("the scene has no ground truth to fix edges with")
        if variant == "repair" and self.predictor is None:
            raise FactError("no model loaded: the candidate search needs FACT to judge its candidates")
        with self.lock:  # choose under the lock, compute outside it, commit under it if nothing changed
            todo = [k for k in self.queue(reviewed=False) if self.states[k].active and (self.fact_blind(k) or (
                    (p := self.states[k].prediction) is not None and p.predicted_class >= min_class))]  # fmt: skip
            revisions = {k: self.states[k].revision for k in todo}
            T_now = [s.edge.T for s in self.states]
        changes: dict[int, tuple] = {}
        if variant == "gt":
            for n, k in enumerate(todo):
                T = self.scene.gt_relative(self.states[k].edge)
                changes[k] = (T, self._score(k, T)[0], "fixed")
                if progress is not None:
                    progress(n + 1, len(todo))
            note = "gt"
        else:
            unchanged: set[int] = set()
            for _ in range(max_rounds):
                # a change along a weak axis rests on the motion model alone: retried with its neighbours' repairs
                # (without the global registration, which does not depend on them)
                left = [k for k in todo if k not in changes or changes[k][3] is not None]
                improved = False
                for n, k in enumerate(left):
                    e, before, motion, implied = self.repair_inputs(k, T_now, set(left))
                    r = repair_edge(self.predictor, self.scene, e, before=before, motion=motion, implied=implied,
                                    near=self._near(k, motion), global_search=k not in changes)  # fmt: skip
                    if r.best is not None and self._improves(k, r.best.prediction, r.best.candidate.T):
                        improved |= k not in changes or not _same_pose(r.best.candidate.T, T_now[k])
                        T_now[k] = r.best.candidate.T
                        changes[k] = (T_now[k], r.best.prediction, "fixed", r.weak_axis)
                        unchanged.discard(k)
                    elif k not in changes and all(_same_pose(v.candidate.T, e.T) for v in r.verdicts):
                        unchanged.add(k)
                    if progress is not None:
                        progress(n + 1, len(left))
                if not improved:
                    break
            refused = len(todo) - len(changes) - len(unchanged)
            note = f"repair: {len(changes)} improved, {len(unchanged)} unchanged, {refused} refused"
        self.last_fix_note = note if todo else "nothing flagged"
        if not changes:
            return None
        with self.lock:
            for k, rev in revisions.items():
                self._check_revision(k, rev)
            return self._commit("fix_flagged", changes, client, note=note)

    def _near(self, k: int, motion: np.ndarray | None) -> np.ndarray | None:
        """Where the evidence puts edge k, for the repair's choice among the registration's optima (fact.repair):
        the motion model's guess when FACT cannot see the error (only the evidence flags the edge) or cannot
        tell the optima apart (the target scan is weakly constrained); else None (FACT's verdict chooses)."""
        return motion if motion is not None and (self.fact_blind(k) or self.constraint(k).weak) else None

    def _motion_guess(self, k: int, exclude: set[int], T_now: list[np.ndarray] | None = None) -> np.ndarray | None:
        """Edge k's T by the motion model (fact.mapping.evidence.motion_model_guess) from the trusted edges
        around it (not in ``exclude``), with their current measurements (or ``T_now``)."""
        from fact.mapping.evidence import motion_model_guess

        Ts = [s.edge.T for s in self.states] if T_now is None else T_now
        return motion_model_guess(self.scene, k, exclude, edges=[replace(s.edge, T=T) for s, T in zip(self.states, Ts)])

    @property
    def undo_target(self) -> Entry | None:
        """The entry Undo would take back (None: nothing to undo)."""
        return self._done[-1].entry if self._done else None

    @property
    def redo_target(self) -> Entry | None:
        """The entry Redo would re-apply (None: nothing to redo)."""
        return self._undone[-1].entry if self._undone else None

    def undo(self, client: str = "", reverts: int = 0) -> Entry | None:
        """Take back the last change; its journal entry names it (``reverts``: the seq a replayed entry names)."""
        with self.lock:
            if not self._done:
                return None
            change = self._pop(self._done, reverts, "undo")
            self._restore(change.before)
            self._undone.append(change)
            return self._log(self._reverting("undo", change.entry, client))

    def redo(self, client: str = "", reverts: int = 0) -> Entry | None:
        with self.lock:
            if not self._undone:
                return None
            change = self._pop(self._undone, reverts, "redo")
            self._done.append(change)
            self._restore(change.after)
            return self._log(self._reverting("redo", change.entry, client))

    def _pop(self, stack: list[_Change], reverts: int, action: str) -> _Change:
        if reverts and stack[-1].entry.seq != reverts:  # a replayed journal that does not agree with itself
            raise FactError(f"journal: {action} of entry {reverts}, but the last change is entry {stack[-1].entry.seq}",
                            self.journal.path if self.journal else None)  # fmt: skip
        return stack.pop()

    def _reverting(self, action: str, of: Entry, client: str) -> Entry:
        return Entry(self._next_seq(), action, list(of.edges), client=client, reverts=of.seq,
                     note=f"{action} of {of.action} #{of.seq}" + (f" ({of.edges_text})" if of.edges else ""))  # fmt: skip

    # ---- background re-scoring -------------------------------------------------------------------
    def rescore_order(self, on_screen: Iterable[int] = ()) -> list[int]:
        """The affected edges, most urgent first: those on an expert's screen, then those flagged (predicted
        I3-I4 or suspect by the graph's evidence), then by how far their implied transform moved."""
        with self.lock:
            shown = set(on_screen)
            return sorted(self.affected, key=lambda k: (k not in shown, not self.flags(k), -self.moved.get(k, 0.0), k))

    def rescore_affected(
        self,
        progress: Callable[[int, int], None] | None = None,
        stop: Callable[[], bool] | None = None,
        on_screen: Callable[[], Iterable[int]] = lambda: (),
    ) -> list[int]:
        """Score each affected edge as the current map places it, most urgent first (rescore_order, asked
        again after each edge, so that an edge brought on screen goes next); returns the edges done.

        ``stop`` is asked before each edge (e.g. to yield to an interactive snap); listeners hear of each edge.
        """
        with self.lock:
            total = len(self.affected)
            poses = self.poses.copy()
        done = []
        for n in range(total):
            if stop is not None and stop():
                break
            todo = self.rescore_order(on_screen())
            if not todo:
                break
            k = todo[0]
            e = self.states[k].edge
            pred = _verdict(self._score(k, relative(poses[e.target], poses[e.source]))[0])[0]
            with self.lock:
                if not np.array_equal(poses, self.poses):  # the map changed meanwhile: start again
                    break
                self.states[k].map_prediction = pred
                self.affected.discard(k)
                self.moved.pop(k, None)
                done.append(k)
                self._notify()
            if progress is not None:
                progress(n + 1, total)
        return done

    def set_predictions(self, preds: list[Scored], indices: list[int] | None = None) -> None:
        """Scores of the scene's measurements of edges ``indices`` (default all); an edge the expert changed keeps
        its own score. Writes predictions.json (edges not scored yet are "unscored" there: the next open scores
        them)."""
        from fact.verdicts import predictions_json, write_predictions

        with self.lock:
            for k, p in zip(range(len(self.states)) if indices is None else indices, preds, strict=True):
                s = self.states[k]
                if s.status == "unreviewed" or (s.verdict is None and np.array_equal(s.edge.T, self.scene.edges[k].T)):
                    s.prediction, s.unscorable = _verdict(p)
                if self.original[k].verdict is None:
                    self.original[k].prediction, self.original[k].unscorable = _verdict(p)
            verdicts = [s.verdict for s in self.original]
        if self.root is not None and self.predictor is not None:
            write_predictions(
                self.root / "predictions.json",
                predictions_json(self.predictor.name, verdicts, self.scene, model_id=self.predictor.model_id),
            )
        self._notify()

    # ---- internals -------------------------------------------------------------------------------
    def _check_revision(self, k: int, revision: int | None) -> None:
        if revision is not None and self.states[k].revision != revision:
            raise Conflict(f"edge {self.states[k].edge.key} was changed meanwhile (in another tab?); look again")

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def _commit(self, action: str, changes: dict, client: str, note: str = "") -> Entry:
        """Apply changes {k: (T, verdict, status[, weak axis])} as one journalled, undoable step."""
        from fact.mapping.candidates import information_without_axis

        before = {k: replace(self.states[k]) for k in changes}
        after, axes = {}, {}
        for k, (T, pred, status, *weak) in changes.items():
            s, T = before[k], np.array(T, dtype=np.float64)
            axes[k] = weak[0] if weak and weak[0] is not None else None
            info = s.edge.information if axes[k] is None else information_without_axis(
                s.edge.information, T, np.asarray(axes[k]), keep=WEAK_AXIS_KEEP)  # fmt: skip
            pred, thin = _verdict(pred)
            after[k] = replace(s, edge=replace(s.edge, T=T, information=info), prediction=pred, unscorable=thin,
                               status=status, revision=s.revision + 1, action=action)  # fmt: skip
        keys = list(changes)
        entry = Entry(
            self._next_seq(), action, [self.states[k].edge.key for k in keys],
            [matrix(before[k].edge.T) for k in keys], [matrix(after[k].edge.T) for k in keys],
            [_probs(before[k].prediction) for k in keys], [_probs(after[k].prediction) for k in keys],
            client=client, note=note,
            weak_axes=[None if axes[k] is None else list(map(float, axes[k])) for k in keys] if any(axes.values()) else [],
            unscorable=[after[k].unscorable for k in keys] if any(after[k].unscorable for k in keys) else [],
        )  # fmt: skip
        self._log(entry)  # on disk before the state changes: a crash loses nothing applied
        self._done.append(_Change(entry, before, after))
        self._undone.clear()
        self._restore(after)
        return entry

    def _log(self, entry: Entry) -> Entry:
        if self.journal is not None and not self._replaying:
            self.journal.append(entry)
        return entry

    def _restore(self, states: dict[int, EdgeState]) -> None:
        for k, s in states.items():
            self.states[k] = replace(s, revision=max(s.revision, self.states[k].revision + 1))
        if self._replaying:
            self._stale = True
        else:
            self._recompute()
        self._notify()

    def _recompute(self) -> None:
        """Solve the map from the active edges; mark the edges whose implied transform moved; redo the evidence."""
        self._stale = False
        old = self.poses
        solved = self._solve() if self._done or self.has_loops else None
        self._evidence(solved)
        new = np.array(self.scene.poses, dtype=np.float64) if not self._done else solved
        self.poses = new
        ends = np.array([s.edge.key for s in self.states], dtype=np.int64).reshape(-1, 2)
        moves = pose_distance(relative(old[ends[:, 0]], old[ends[:, 1]]), relative(new[ends[:, 0]], new[ends[:, 1]]))
        for k, (s, move) in enumerate(zip(self.states, moves)):
            if move > MOVED_M:
                self.affected.add(k)
                self.moved[k] = self.moved.get(k, 0.0) + float(move)
                s.map_prediction = None

    def _notify(self) -> None:
        if self._replaying:
            return
        for fn in list(self.listeners):
            fn(self)

    def _replay(self, entries: list[Entry]) -> None:
        """Re-apply a journal: every action's results come from the journal itself."""
        self._replaying = True
        try:
            for n, en in enumerate(entries, 1):
                self._seq = max(self._seq, en.seq)
                if en.action == "undo":
                    self.undo(reverts=en.reverts)
                    continue
                if en.action == "redo":
                    self.redo(reverts=en.reverts)
                    continue
                changes = {}
                axes = en.weak_axes or [None] * len(en.edges)
                thin = en.unscorable or [""] * len(en.edges)
                for key, T, probs, axis, why in zip(en.edges, en.T_after, en.scores_after, axes, thin):
                    k = self.index.get(tuple(key))
                    if k is None:
                        raise FactError(f"journal entry {n} names edge {tuple(key)}, not in this scene",
                                        self.journal.path if self.journal else None, n)  # fmt: skip
                    e = self.states[k].edge
                    pred = None if probs is None else summarise(probs, e.target, e.source, e.kind)
                    if probs is None and en.action in ("accept", "reject"):  # made before its score: T is as it was
                        pred = self.states[k].verdict
                    if why:
                        pred = Unscorable.of(e, why)
                    status = {"accept": "accepted", "reject": "rejected"}.get(en.action)
                    if status is None:  # an applied measurement: fixed only if FACT scored it better
                        better = self._improves(k, _verdict(pred)[0], np.asarray(T, dtype=np.float64))
                        status = "fixed" if better or en.note == "gt" else "changed"
                    changes[k] = (np.asarray(T, dtype=np.float64), pred, status, axis)
                self._commit(en.action, changes, en.client, en.note)
                self._done[-1].entry = en
        finally:
            self._replaying = False
        self._seq = max([self._seq, *(en.seq for en in entries)])


def _probs(p: EdgePrediction | None) -> list[float] | None:
    return None if p is None else list(p.probabilities)


def flagged(pred: EdgePrediction | None) -> bool:
    """Whether a prediction puts the edge in a bad class (epsilon >= 0.25 m)."""
    return pred is not None and pred.predicted_class >= BAD_CLASS


def _keep_only(path: Path, poses: np.ndarray) -> None:
    """Write a solved map (atomically), the folder's other solved maps removed."""
    path.parent.mkdir(exist_ok=True)
    for old in path.parent.glob("solved_*.npy"):
        old.unlink(missing_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npy")
    np.save(tmp, poses)
    os.replace(tmp, path)


def solve_map(poses: np.ndarray, edges: list[Edge], hard: set[tuple[int, int]]) -> np.ndarray:
    """The map of a graph: its poses re-chained along the edges, then optimised when there are loop closures,
    with the ``hard`` edges (the expert's) as hard constraints."""
    from fact.mapping.posegraph import optimise_pose_graph, rechain

    new = rechain(poses, edges)
    if any(e.kind == "loop" for e in edges):
        new = optimise_pose_graph(new, edges, fixed=(0,), hard_edges=hard)
    return new


def _same_pose(A: np.ndarray, B: np.ndarray) -> bool:
    return pose_distance(A, B) <= MOVED_M


def _describe(p: EdgePrediction | None) -> str:
    """Class and expected error of a prediction, for messages ("unscored" without one)."""
    return "unscored" if p is None else f"I{p.predicted_class}, ε̂ {p.error_text}"
