"""Which edges to look at first: FACT's verdict on the pair and the graph's evidence beyond it, together.

The rule (not in the paper): an edge is suspect when any of three sources flags it: FACT (predicted class
>= I3), kinematics (the motion the edge implies is beyond the vehicle's limits, fact.mapping.evidence) or the
loops (it is picked to explain inconsistent cycles, and the loops narrow the culprit down to at most
MAX_TIED edges: one long cycle that only says "one of these twenty" accuses none of them). Suspects come first, the more sources the earlier; among
equals, the stronger evidence (P(>= I3), or how far beyond the limits the motion is), then the larger expected
error.
FACT cannot see a slide along a direction the scan does not constrain; timestamps and loops can.
"""

from __future__ import annotations

from fact.geometry import BAD_CLASS
from fact.mapping.evidence import CycleEvidence, KinematicEvidence
from fact.predict import EdgePrediction

MAX_TIED = 3


def flags(pred: EdgePrediction | None, kin: KinematicEvidence | None, cyc: CycleEvidence | None) -> tuple[str, ...]:
    """The sources that flag an edge: "fact", "kinematics", "cycles"."""
    out = []
    if pred is not None and pred.predicted_class >= BAD_CLASS:
        out.append("fact")
    if kin is not None and kin.implausible:
        out.append("kinematics")
    if cyc is not None and cyc.suspect and cyc.tied <= MAX_TIED:
        out.append("cycles")
    return tuple(out)


def priority(
    pred: EdgePrediction | None, kin: KinematicEvidence | None = None, cyc: CycleEvidence | None = None
) -> tuple[float, float, float]:
    """Sort key, larger is worse: the number of flagging sources; the strength of the evidence, P(>= I3) or, for
    an implausible motion, half its ratio to the limits (twice the limit counts as certain); the expected error."""
    if pred is None and kin is None:
        return (0.0, -1.0, -1.0)
    strength = -1.0 if pred is None else pred.p_bad
    if kin is not None and kin.implausible:
        strength = max(strength, min(kin.ratio, 2.0) / 2.0)
    return (float(len(flags(pred, kin, cyc))), strength, -1.0 if pred is None else pred.expected_error_m)
