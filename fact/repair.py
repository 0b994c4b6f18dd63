"""Repairing one edge: candidates from several starting hypotheses (fact.mapping.candidates), each judged by
FACT, the same classifier that flagged the edge; the best by FACT's verdict is proposed, with all considered.

A candidate improves on the edge's measurement only when FACT's expected error drops by at least
IMPROVE_RELATIVE of it and IMPROVE_ABS_M (``improves``); a proposal that does not is shown as "no improvement".
An edge that only the graph's evidence flags (fact.triage: a registration that moves on, loops that disagree,
an impossible motion) has an error FACT does not see, typically a slide along a weak axis: it is better when
it moves the edge and FACT's verdict holds (``holds``). There, and wherever the target scan is weakly
constrained (FACT cannot tell the registration's optima along the axis apart), the proposal is the candidate
FACT's verdict holds for nearest to the motion model's guess.
Where the target scan is weakly constrained (fact.mapping.degeneracy), one candidate takes the translation along
its weak axis from the motion model, when there is one, and refines the other five degrees of freedom with it
held (fact.mapping.candidates.refine_holding_axis): a registration may not see a slide along that axis.
Applied, it leaves that axis to the pose graph, unless the scene has measured speeds (Scene.speeds): then the
motion model's distance along the axis is a measurement, and the edge keeps it. A weak scan is rarely flat:
its registration has local optima along the axis (a corridor's doors and lights), and the refined starts are
kept beside it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from fact.errors import FactError
from fact.geometry import BAD_CLASS, pose_distance
from fact.io.scene import Edge, Scene
from fact.mapping.candidates import Candidate, refine_holding_axis, refine_hypotheses
from fact.mapping.degeneracy import scan_constraint
from fact.mapping.registration import crop_range
from fact.predict import Predictor
from fact.verdicts import EdgePrediction, summarise

IMPROVE_RELATIVE = 0.1
IMPROVE_ABS_M = 0.01
WEAK_SOURCE = "motion, weak axis"  # the candidate whose translation along the weak axis the motion model gave


@dataclass
class Verdict:
    """FACT's verdict on one candidate (None with the reason when the pair could not be scored)."""

    candidate: Candidate
    prediction: EdgePrediction | None
    error: str = ""


@dataclass
class Repair:
    """The candidates of one edge, best first by FACT, and whether the best improves on the measurement."""

    edge: Edge
    before: EdgePrediction | None  # FACT on the edge's measurement now
    verdicts: list[Verdict] = field(default_factory=list)
    weak_axis: tuple[float, float, float] | None = None  # the axis whose translation the motion model guessed
    measured_axis: bool = False  # the weak-axis candidate won, its distance from the scene's measured speeds
    seconds: float = 0.0

    @property
    def best(self) -> Verdict | None:
        return self.verdicts[0] if self.verdicts and self.verdicts[0].prediction is not None else None

    @property
    def improves(self) -> bool:
        return self.best is not None and improves(self.best.prediction, self.before)


def improves(after: EdgePrediction | None, before: EdgePrediction | None) -> bool:
    """Whether FACT judges ``after`` better than ``before``: a lower expected error by the margins above."""
    if after is None:
        return False
    if before is None:
        return True
    gain = before.expected_error_m - after.expected_error_m
    return gain >= max(IMPROVE_ABS_M, IMPROVE_RELATIVE * before.expected_error_m)


def holds(after: EdgePrediction | None, before: EdgePrediction | None) -> bool:
    """Whether FACT's verdict holds at ``after``: it does not flag it (class < I3) and calls it at most one class
    worse than ``before`` (FACT's calls are within one class of the truth on ~95 % of pairs)."""
    if after is None:
        return False
    limit = BAD_CLASS - 1 if before is None else min(BAD_CLASS - 1, before.predicted_class + 1)
    return after.predicted_class <= limit


def rank_key(v: Verdict) -> tuple[float, float, float]:
    """Best first: scored before unscored, lower expected error, then lower P(>= I3), then higher fitness."""
    p = v.prediction
    return (np.inf, np.inf, -v.candidate.fitness) if p is None else (p.expected_error_m, p.p_bad, -v.candidate.fitness)


def repair_edge(
    predictor: Predictor,
    scene: Scene,
    edge: Edge,
    *,
    before: EdgePrediction | None = None,
    motion: np.ndarray | None = None,
    implied: np.ndarray | None = None,
    global_search: bool = True,
    near: np.ndarray | None = None,
) -> Repair:
    """Candidates for ``edge`` from its measurement, the motion model's guess (``motion``), the pose the map
    implies (``implied``, e.g. through loops) and a global registration, each refined and scored by FACT.

    Where the target scan is weakly constrained and there is a motion guess, one more candidate is the motion
    guess refined with its translation along the weak axis held (WEAK_SOURCE). The best is
    FACT's (rank_key) or, given ``near`` (where FACT cannot see the error or tell the optima along a weak axis
    apart), the candidate FACT's verdict holds for nearest to ``near``: of the registration's local optima, the
    one the evidence points at. ``before`` is FACT's verdict on the measurement (scored here when not given).
    """
    t0 = time.perf_counter()
    if before is None:
        before = _score(predictor, scene, edge, edge.T)[0]
    inits = {"current": edge.T}
    if motion is not None:
        inits["motion"] = motion
    if implied is not None:
        inits["map"] = implied
    source = crop_range(scene.scans[edge.source].points, scene.sensor)
    target = crop_range(scene.scans[edge.target].points, scene.sensor)
    candidates = refine_hypotheses(source, target, inits, global_search=global_search)
    constraint = scan_constraint(scene, edge.target)
    if constraint.weak and motion is not None:
        t = time.perf_counter()
        T, fitness = refine_holding_axis(source, target, motion, np.asarray(constraint.axis))
        candidates.append(Candidate(WEAK_SOURCE, motion, T, fitness, float("nan"), time.perf_counter() - t))
    verdicts = [Verdict(c, *_score(predictor, scene, edge, c.T)) for c in candidates]
    verdicts.sort(key=rank_key)
    if near is not None:
        verdicts.sort(key=lambda v: (not holds(v.prediction, before), pose_distance(v.candidate.T, near)))
    chose_weak = bool(verdicts) and verdicts[0].candidate.source == WEAK_SOURCE
    measured = chose_weak and scene.speeds is not None
    weak = constraint.axis if chose_weak and not measured else None
    return Repair(edge, before, verdicts, weak, measured, time.perf_counter() - t0)


def _score(predictor: Predictor, scene: Scene, edge: Edge, T: np.ndarray) -> tuple[EdgePrediction | None, str]:
    try:
        probs, _ = predictor.score_pair(scene.scans[edge.target].points, scene.scans[edge.source].points, T,
                                        scene.sensor)  # fmt: skip
    except FactError as exc:  # e.g. nothing co-visible at this pose
        return None, str(exc)
    return summarise(probs, edge.target, edge.source, edge.kind), ""
