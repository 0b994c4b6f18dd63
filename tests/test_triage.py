"""The review order: FACT and the graph's evidence together, on constructed verdicts."""

from dataclasses import replace

import numpy as np

from fact.mapping.evidence import CycleEvidence, KinematicEvidence
from fact.triage import DRIFT_M, MAP_MOVE_M, MAX_TIED, Evidence, flags, priority
from fact.verdicts import summarise


def _pred(cls: int, p: float = 0.9, drift: float | None = None):
    probs = np.full(5, (1 - p) / 4)
    probs[cls] = p
    return replace(summarise(probs, 0, 1, "odometry"), drift_m=drift)


def _kin(ratio: float):
    return KinematicEvidence(0.1, "timestamps", 10.0, 1.0, 0.1, 1.0, ratio, "acceleration", ratio > 1)


def _cyc(suspect: bool, tied: int = 1):
    return CycleEvidence(2, 2 if suspect else 0, 0.5, suspect, tied if suspect else 0)


def _ev(pred=None, kin=None, cyc=None, map_m=None):
    return Evidence(pred, kin, cyc, map_m)


def test_flags_name_their_sources():
    assert flags(_ev(_pred(4), _kin(3.0), _cyc(True))) == ("fact", "kinematics", "cycles")
    assert flags(_ev(_pred(0), _kin(0.5), _cyc(False))) == ()
    assert flags(_ev(_pred(2), _kin(1.5), None)) == ("kinematics",)
    assert flags(_ev(None, None, _cyc(True, MAX_TIED))) == ("cycles",)
    assert flags(_ev(None, None, _cyc(True, MAX_TIED + 1))) == ()  # "one of many" accuses none


def test_registration_and_map_flag_at_their_bars():
    assert flags(_ev(_pred(0, drift=DRIFT_M))) == ("registration",)
    assert flags(_ev(_pred(0, drift=0.9 * DRIFT_M))) == ()
    assert flags(_ev(_pred(0), map_m=MAP_MOVE_M)) == ("map",)
    assert flags(_ev(_pred(0), map_m=0.9 * MAP_MOVE_M)) == ()
    assert flags(_ev(_pred(0, drift=None), map_m=None)) == ()  # not measured: no flag


def test_order_more_sources_first_then_strength_then_error():
    fact_only = priority(_ev(_pred(4), _kin(0.2)))
    slide = priority(_ev(_pred(0), _kin(4.0)))  # a slide FACT cannot see, far beyond the vehicle's limits
    both = priority(_ev(_pred(3, 0.6), _kin(1.2)))
    quiet_i1, quiet_i0 = priority(_ev(_pred(1), _kin(0.9))), priority(_ev(_pred(0), _kin(0.1)))
    order = sorted([quiet_i0, fact_only, quiet_i1, slide, both], reverse=True)
    assert order == [both, slide, fact_only, quiet_i1, quiet_i0]
    assert priority(_ev(_pred(0), _kin(1.1))) < priority(_ev(_pred(4, 0.9), _kin(0.5)))  # weak kinematics < sure FACT
    assert priority(_ev()) < quiet_i0
    # the map moving an edge 1 m (twice its bar) is as sure as a certain FACT flag, more than a small drift
    assert priority(_ev(_pred(0), map_m=2 * MAP_MOVE_M)) > priority(_ev(_pred(0, drift=1.1 * DRIFT_M)))
    assert priority(_ev(_pred(0), map_m=0.4)) == priority(_ev(_pred(0)))  # below its bar it does not count


def test_measured_speeds_that_confirm_an_edge_overrule_the_map():
    def kin(measured_ratio):
        worst = "measured_speed" if measured_ratio is not None else "acceleration"
        r = 0.5 if measured_ratio is None else measured_ratio
        return KinematicEvidence(0.1, "timestamps", 10.0, 1.0, 0.1, 1.0, r, worst, r > 1, 10.0, measured_ratio)

    assert flags(_ev(kin=kin(None), map_m=0.8)) == ("map",)  # no speeds: the loops' word stands
    assert flags(_ev(kin=kin(0.6), map_m=0.8)) == ()  # the speeds confirm the distance the map would change
    assert flags(_ev(kin=kin(1.5), map_m=0.8)) == ("map", "kinematics")
    assert flags(_ev(map_m=0.8)) == ("map",)  # a loop edge has no kinematics
