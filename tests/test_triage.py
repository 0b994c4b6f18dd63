"""The review order: FACT and the graph's evidence together, on constructed verdicts."""

import numpy as np

from fact.mapping.evidence import CycleEvidence, KinematicEvidence
from fact.predict import summarise
from fact.triage import MAX_TIED, flags, priority


def _pred(cls: int, p: float = 0.9):
    probs = np.full(5, (1 - p) / 4)
    probs[cls] = p
    return summarise(probs, 0, 1, "odometry")


def _kin(ratio: float):
    return KinematicEvidence(0.1, "timestamps", 10.0, 1.0, 0.1, 1.0, ratio, "acceleration", ratio > 1)


def _cyc(suspect: bool, tied: int = 1):
    return CycleEvidence(2, 2 if suspect else 0, 0.5, suspect, tied if suspect else 0)


def test_flags_name_their_sources():
    assert flags(_pred(4), _kin(3.0), _cyc(True)) == ("fact", "kinematics", "cycles")
    assert flags(_pred(0), _kin(0.5), _cyc(False)) == ()
    assert flags(_pred(2), _kin(1.5), None) == ("kinematics",)
    assert flags(None, None, _cyc(True, MAX_TIED)) == ("cycles",)
    assert flags(None, None, _cyc(True, MAX_TIED + 1)) == ()  # "one of many" accuses none


def test_order_more_sources_first_then_strength_then_error():
    fact_only = priority(_pred(4), _kin(0.2))
    slide = priority(_pred(0), _kin(4.0))  # a slide FACT cannot see, far beyond the vehicle's limits
    both = priority(_pred(3, 0.6), _kin(1.2))
    quiet_i1, quiet_i0 = priority(_pred(1), _kin(0.9)), priority(_pred(0), _kin(0.1))
    order = sorted([quiet_i0, fact_only, quiet_i1, slide, both], reverse=True)
    assert order == [both, slide, fact_only, quiet_i1, quiet_i0]
    assert priority(_pred(0), _kin(1.1)) < priority(_pred(4, 0.9), _kin(0.5))  # weak kinematics < a sure FACT flag
    assert priority(None) < quiet_i0
