"""Robust loop closures: one wrong loop no longer bends the map; consistent graphs stay where they are."""

import numpy as np
import pytest
from test_registration import make_scan, make_world

from fact.errors import FactError
from fact.geometry import from_xyz_rpy, relative
from fact.io.scene import Edge
from fact.mapping.posegraph import optimise_pose_graph, rechain
from fact.mapping.registration import pair_information

# A plausible registration information: 2 mrad and 2 cm (the common rescale keeps only its shape).
INFO = np.diag([2.5e5] * 3 + [2.5e3] * 3)
WRONG = (7, 27)  # the loop that is 5 m off
LOOPS = [(k, k + 20) for k in (0, 3, 5, 10, 13, 15, 18)]  # correct ones


def _square(laps=2, side=5, step=2.0):
    """laps x 4 x side poses around a square (side x step metres), heading along it; 0.1 m higher each lap."""
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]]) * side * step
    out = []
    for lap in range(laps):
        for c in range(4):
            yaw = c * np.pi / 2
            for k in range(side):
                x, y = corners[c] + k * step * np.array([np.cos(yaw), np.sin(yaw)])
                out.append(from_xyz_rpy(x, y, 0.1 * lap, 0, 0, yaw))
    return np.stack(out)


@pytest.fixture(scope="module")
def model_info():
    """The shared information model of a real scan pair (test_registration's), with its couplings."""
    rng = np.random.default_rng(0)
    world = make_world(rng)
    P0, delta = from_xyz_rpy(1.0, -2.0, 1.8, 0, 0, 0.3), from_xyz_rpy(0.05, -0.03, 0.01, 0.002, -0.003, 0.017)
    return pair_information(make_scan(world, P0 @ delta, rng), make_scan(world, P0, rng), delta)


def _graph(gt, loops, wrong=None, offset=(5.0, 0.0, 0.0), odometry_noise=None, rng=None, info=INFO):
    edges = []
    for k in range(len(gt) - 1):
        T = relative(gt[k], gt[k + 1])
        if odometry_noise is not None:
            T = T @ from_xyz_rpy(*rng.normal(size=3) * odometry_noise[0], *rng.normal(size=3) * odometry_noise[1])
        edges.append(Edge(k, k + 1, T, "odometry", info))
    edges += [Edge(i, j, relative(gt[i], gt[j]), "loop", info) for i, j in loops]
    if wrong is not None:
        i, j = wrong
        edges.append(Edge(i, j, relative(gt[i], gt[j]) @ from_xyz_rpy(*offset, 0, 0, 0), "loop", info))
    return edges


def _max_error(poses, ref):
    return float(np.linalg.norm(poses[:, :3, 3] - ref[:, :3, 3], axis=1).max())


@pytest.mark.parametrize("offset", [(5.0, 0.0, 0.0), (0.0, 3.0, 4.0)])
@pytest.mark.parametrize("information", ["constant", "model"])
def test_one_wrong_loop_does_not_bend_the_map(offset, information, model_info):
    """40 poses, exact odometry, 7 correct loops and one 5 m wrong: within 10 cm with the kernel (4-19 mm)."""
    gt = _square()
    edges = _graph(gt, LOOPS, WRONG, offset, info=INFO if information == "constant" else model_info)
    start = rechain(gt, edges)
    assert _max_error(start, gt) < 1e-9  # exact odometry: the start is the truth
    assert _max_error(optimise_pose_graph(start, edges), gt) < 0.05
    assert _max_error(optimise_pose_graph(start, edges, robust="none"), gt) > 1.0  # Gaussian: ~1.9 m
    assert 0.1 < _max_error(optimise_pose_graph(start, edges, robust="huber"), gt) < 0.5  # bounded, not gone


def test_consistent_odometry_and_loops_leave_poses_unchanged():
    gt = _square()
    edges = _graph(gt, LOOPS)
    for robust in ("cauchy", "huber", "none"):
        assert np.allclose(optimise_pose_graph(gt, edges, robust=robust), gt, atol=1e-6)


def test_wrong_loop_is_ignored_from_a_drifted_start():
    """Noisy odometry (drift ~1 m): with the kernel the map is the one solved without the wrong loop."""
    gt = _square()
    edges = _graph(gt, LOOPS, WRONG, odometry_noise=(0.02, 0.01), rng=np.random.default_rng(1))
    start = rechain(gt, edges)
    without = optimise_pose_graph(start, edges[:-1], robust="none")
    assert _max_error(start, gt) > 0.5
    assert _max_error(optimise_pose_graph(start, edges), without) < 0.03
    assert _max_error(optimise_pose_graph(start, edges, robust="none"), without) > 1.0


def test_correct_loops_close_a_large_drift():
    """Heading bias of 0.5 deg per edge over 200 poses (49 m off at the start): the loops still close.

    Cauchy alone from that start keeps the loops open (~42 m off); it runs from Huber's solution instead.
    """
    gt = _square(side=25)
    bias = from_xyz_rpy(0.01, 0, 0, 0, 0, np.deg2rad(0.5))
    edges = [Edge(k, k + 1, relative(gt[k], gt[k + 1]) @ bias, "odometry", INFO) for k in range(len(gt) - 1)]
    edges += [Edge(k, k + 100, relative(gt[k], gt[k + 100]), "loop", INFO) for k in range(0, 100, 12)]
    start = rechain(gt, edges)
    gaussian = optimise_pose_graph(start, edges, robust="none")
    assert _max_error(start, gt) > 40 and _max_error(gaussian, gt) < 2.0
    assert _max_error(optimise_pose_graph(start, edges), gaussian) < 0.3


def test_expert_loop_stays_hard():
    """A loop the expert accepted is a hard constraint, not robust: even a wrong one is met."""
    gt = _square()
    edges = _graph(gt, LOOPS, WRONG)
    out = optimise_pose_graph(rechain(gt, edges), edges, hard_edges={WRONG})
    assert np.allclose(relative(out[WRONG[0]], out[WRONG[1]]), edges[-1].T, atol=1e-3)


def test_only_loops_are_robust():
    """The kernel goes by edge kind: the same wrong graph with every edge 'odometry' solves as Gaussian."""
    gt = _square()
    edges = [Edge(e.target, e.source, e.T, "odometry", e.information) for e in _graph(gt, LOOPS, WRONG)]
    start = rechain(gt, edges[: len(gt) - 1])
    robust, gaussian = optimise_pose_graph(start, edges), optimise_pose_graph(start, edges, robust="none")
    assert _max_error(robust, gaussian) < 1e-6 and _max_error(robust, gt) > 1.0


def test_unknown_kernel_raises():
    gt = _square()
    with pytest.raises(FactError):
        optimise_pose_graph(gt, _graph(gt, LOOPS), robust="tukey")
