"""Which edges to look at first: FACT's verdict on the pair and the graph's evidence beyond it, together.

The rule (not in the paper): an edge is suspect when any of five sources flags it:
- fact: the predicted class is >= I3;
- registration: GICP re-registration from the edge's estimate moves it by DRIFT_M or more (the registration
  had not converged; fact.mapping.evidence.registration_drift);
- map: with loop closures, the solved map places the edge's source MAP_MOVE_M or more from its measurement.
  The solve spreads a cycle's residual over its weakly constrained edges, good ones beside the bad, so the
  bar is the open class's bound, not I3's; and an odometry edge whose distance measured speeds confirm is
  not flagged by it (along its weak axis the speeds know, across it FACT does);
- kinematics: the motion the edge implies is beyond the vehicle's limits against trusted neighbours (those
  no other source flags), or off the scene's measured speeds, fact.mapping.evidence;
- cycles: it is picked to explain inconsistent cycles, and the loops narrow the culprit down to at most
  MAX_TIED edges (one long cycle that only says "one of these twenty" accuses none of them).
Suspects come first, the more sources the earlier; among equals, the stronger evidence (P(>= I3), or a
measure's ratio to its bar, halved: twice the bar counts as certain), then the larger expected error.
FACT cannot see a slide along a direction the scan does not constrain; loops, timestamps, measured speeds and
a registration that moves on can.
"""

from __future__ import annotations

from dataclasses import dataclass

from fact.geometry import BAD_CLASS, CLASS_BOUNDS_M
from fact.mapping.evidence import CycleEvidence, KinematicEvidence
from fact.verdicts import EdgePrediction

MAX_TIED = 3
DRIFT_M = CLASS_BOUNDS_M[BAD_CLASS - 1]  # 0.25 m
MAP_MOVE_M = CLASS_BOUNDS_M[-1]  # 0.5 m


@dataclass(frozen=True)
class Evidence:
    """Everything the queue knows of one edge."""

    prediction: EdgePrediction | None = None
    kinematics: KinematicEvidence | None = None
    cycles: CycleEvidence | None = None
    map_m: float | None = None  # fact.mapping.evidence.map_disagreement; None without loops

    @property
    def drift_m(self) -> float | None:
        return None if self.prediction is None else self.prediction.drift_m


def pair_flags(ev: Evidence) -> tuple[str, ...]:
    """The sources that need no neighbour: "fact", "registration", "map"."""
    out = []
    if ev.prediction is not None and ev.prediction.predicted_class >= BAD_CLASS:
        out.append("fact")
    if ev.drift_m is not None and ev.drift_m >= DRIFT_M:
        out.append("registration")
    confirmed = ev.kinematics is not None and ev.kinematics.speed_agrees
    if ev.map_m is not None and ev.map_m >= MAP_MOVE_M and not confirmed:
        out.append("map")
    return tuple(out)


def flags(ev: Evidence) -> tuple[str, ...]:
    """The sources that flag an edge: "fact", "registration", "map", "kinematics", "cycles"."""
    out = list(pair_flags(ev))
    if ev.kinematics is not None and ev.kinematics.implausible:
        out.append("kinematics")
    if ev.cycles is not None and ev.cycles.suspect and ev.cycles.tied <= MAX_TIED:
        out.append("cycles")
    return tuple(out)


def priority(ev: Evidence) -> tuple[float, float, float]:
    """Sort key, larger is worse: the number of flagging sources; the strength of the strongest evidence;
    the expected error."""
    pred, kin = ev.prediction, ev.kinematics
    if pred is None and kin is None and ev.map_m is None:
        return (0.0, -1.0, -1.0)
    strength = -1.0 if pred is None else pred.p_bad
    measures = ((ev.drift_m, DRIFT_M), (ev.map_m, MAP_MOVE_M), (kin and kin.implausible and kin.ratio, 1.0))
    for value, bar in measures:
        if value and value >= bar:
            strength = max(strength, min(value / bar, 2.0) / 2.0)
    return (float(len(flags(ev))), strength, -1.0 if pred is None else pred.expected_error_m)
