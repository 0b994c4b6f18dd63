"""Anchor pairs for self-supervised adaptation: the scene vouches for them, an injected error is refused."""

import copy

import numpy as np
import pytest

from fact.geometry import make_T
from fact.mapping.anchors import check_anchors, spread
from tests.simdrive import urban_drive


@pytest.fixture(scope="module")
def drive():
    return urban_drive("anchors", seed=4, n_scans=7)


def test_exact_edges_are_anchors_and_an_injected_error_is_refused(drive):
    scene = copy.deepcopy(drive)
    good = check_anchors(scene, progress=False)
    assert all(c.ok for c in good), [c.to_json() for c in good]
    assert all(c.drift_m < 0.015 for c in good)
    assert [c.cycle_m is not None for c in good] == [True] * len(good)  # every odometry edge is in a triple
    bad = 3
    scene.edges[bad].T = scene.edges[bad].T @ make_T(np.eye(3), np.array([0.25, -0.15, 0.05]))
    checks = check_anchors(scene, progress=False)
    assert not checks[bad].ok and checks[bad].failed == "converges" and checks[bad].drift_m > 0.2
    # its cycles of three no longer close, so its neighbours are refused too; the rest stay anchors
    assert [c.failed for c in checks] == [None, None, "cycle", "converges", "cycle", None]
    assert [(c.edge.target, c.edge.source) for c in spread(checks, 2)] == [(0, 1), (5, 6)]


def test_a_weakly_constrained_pair_is_no_anchor(drive, monkeypatch):
    from fact.mapping import anchors
    from fact.mapping.degeneracy import Constraint

    monkeypatch.setattr(anchors, "scan_constraint", lambda scene, i: Constraint(0.0 if i == 2 else 0.5, (1, 0, 0)))
    checks = check_anchors(drive, progress=False)
    assert [c.failed == "constrained" for c in checks] == [False, True, True, False, False, False]
