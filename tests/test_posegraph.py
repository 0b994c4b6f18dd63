"""Pose graph: gtsam's tangent convention, loop candidates and edges, optimisation and re-chaining."""

import numpy as np
import pytest
from test_registration import make_scan, make_world

from fact.errors import FactError
from fact.geometry import from_xyz_rpy, invert, relative
from fact.io.scene import Edge, Scan, odometry_edges
from fact.mapping.posegraph import loop_candidates, optimise_pose_graph, rechain, register_loops
from fact.mapping.registration import pair_information


def test_gtsam_between_error_is_rotation_first_in_source_frame():
    """For T_i^-1 T_j = T_i_j Exp(xi) the factor's error is xi itself: rotation-first, right perturbation."""
    import gtsam

    T_ij = from_xyz_rpy(3.0, -1.0, 0.5, 0.2, -0.3, 1.0)
    xi = np.array([0.01, 0.02, -0.03, 0.1, -0.2, 0.05])
    Ti = from_xyz_rpy(1.0, 2.0, 0.0, 0.0, 0.1, -0.5)
    Tj = Ti @ T_ij @ gtsam.Pose3.Expmap(xi).matrix()
    values = gtsam.Values()
    values.insert(0, gtsam.Pose3(Ti))
    values.insert(1, gtsam.Pose3(Tj))
    factor = gtsam.BetweenFactorPose3(0, 1, gtsam.Pose3(T_ij), gtsam.noiseModel.Unit.Create(6))
    assert np.allclose(factor.unwhitenedError(values), xi, atol=1e-9)


def _out_and_back(n=60, offset_y=2.0):
    """n poses east along y=0 at 1 m spacing, then n poses back west along y=offset_y."""
    xs = np.r_[np.arange(n), np.arange(n)[::-1]].astype(float)
    ys = np.r_[np.zeros(n), np.full(n, offset_y)]
    return np.stack([from_xyz_rpy(x, y, 0, 0, 0, 0) for x, y in zip(xs, ys, strict=True)])


def test_loop_candidates_on_a_revisit():
    poses = _out_and_back()
    pairs = loop_candidates(poses, radius_m=2.1, min_index_gap=20, max_per_scan=1)
    # Scan j on the way back sits 2 m from scan 119 - j (its only partner within 2.1 m); the gap 2j - 119 must reach 20.
    assert pairs == [(119 - j, j) for j in range(70, 120)]
    two = loop_candidates(poses, radius_m=3.0, min_index_gap=20, max_per_scan=2)
    assert all(sum(1 for _, b in two if b == j) == 2 for j in range(71, 119))
    assert all(i < j and j - i >= 20 for i, j in two)
    assert loop_candidates(poses, radius_m=1.5, min_index_gap=20) == []


@pytest.fixture(scope="module")
def revisit():
    rng = np.random.default_rng(4)
    world = make_world(rng)
    gt = np.stack([from_xyz_rpy(0, 0, 1.8, 0, 0, 0.1), from_xyz_rpy(2.5, 1.5, 1.8, 0, 0, 0.4)])
    scans = [Scan(make_scan(world, T, rng)) for T in gt]
    sky = rng.uniform([-30, -30, 10], [30, 30, 30], (5000, 3)).astype(np.float32)  # nothing to match
    scans.append(Scan(sky))
    drifted = np.stack([gt[0], gt[1] @ from_xyz_rpy(0.2, -0.15, 0.0, 0, 0, np.deg2rad(1.5)), gt[1]])
    return scans, gt, drifted


def test_register_loops_corrects_drift_and_rejects_failures(revisit):
    scans, gt, drifted = revisit
    edges = register_loops(scans, drifted, [(0, 1), (0, 2)], "gicp", progress=False)
    assert [e.key for e in edges] == [(0, 1)] and edges[0].kind == "loop"
    E = invert(relative(gt[0], gt[1])) @ edges[0].T
    assert np.linalg.norm(E[:3, 3]) < 0.02
    assert np.allclose(edges[0].information, pair_information(scans[1].points, scans[0].points, edges[0].T))
    assert register_loops(scans, drifted, [(0, 1)], "gicp", max_correction_m=0.05, progress=False) == []


def _ring(n=12, radius=10.0):
    """Ground-truth poses on a circle, heading along the tangent."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([from_xyz_rpy(radius * np.cos(t), radius * np.sin(t), 0, 0, 0, t + np.pi / 2) for t in a])


INFO = np.diag([1e6] * 3 + [1e4] * 3)  # 1 mrad and 1 cm: identity information would under-weight rotation


def _ring_graph(corrupt_info=1.0):
    """Ring odometry with edge (5, 6) off by 0.36 m / 2 deg, a correct loop edge (0, 11), and the rechained start."""
    gt = _ring()
    edges = [Edge(e.target, e.source, e.T, "odometry", INFO) for e in odometry_edges(gt)]
    bad = from_xyz_rpy(0.3, -0.2, 0.05, 0, 0, np.deg2rad(2.0))
    edges[5] = Edge(5, 6, edges[5].T @ bad, "odometry", INFO * corrupt_info)
    edges.append(Edge(0, len(gt) - 1, relative(gt[0], gt[-1]), "loop", INFO))
    return gt, edges, rechain(gt, edges)


def _position_errors(poses, gt):
    return np.linalg.norm(poses[:, :3, 3] - gt[:, :3, 3], axis=1)


def test_optimise_with_consistent_edges_keeps_poses():
    gt = _ring()
    edges = odometry_edges(gt) + [Edge(0, len(gt) - 1, relative(gt[0], gt[-1]), "loop")]
    assert np.allclose(optimise_pose_graph(gt, edges), gt, atol=1e-6)


def test_optimise_spreads_a_corrupted_edge_and_pulls_toward_truth():
    gt, edges, start = _ring_graph()
    loop = edges[-1].key
    out = optimise_pose_graph(start, edges, hard_edges={loop})
    assert np.allclose(out[0], start[0], atol=1e-6)
    before, after = _position_errors(start, gt), _position_errors(out, gt)
    assert before[-1] > 0.3 and after[-1] < 0.005  # the loop pins the last scan back to the first
    assert after.mean() < 0.7 * before.mean()
    assert np.allclose(relative(out[loop[0]], out[loop[1]]), edges[-1].T, atol=1e-4)


def test_optimise_recovers_truth_when_the_corrupted_edge_is_weak():
    gt, edges, start = _ring_graph(corrupt_info=1e-6)
    assert _position_errors(optimise_pose_graph(start, edges), gt).max() < 0.001
    gt, edges, start = _ring_graph()
    out = optimise_pose_graph(start, edges, edge_weights={(5, 6): 0.0})  # weight 0: edge left out
    assert _position_errors(out, gt).max() < 1e-6


@pytest.mark.parametrize("robust", ["cauchy", "none"])
def test_optimise_ignores_a_common_information_scale(robust):
    """Only the informations' ratios matter: one factor on all of them changes nothing, kernel included."""
    gt, edges, start = _ring_graph()
    scaled = [Edge(e.target, e.source, e.T, e.kind, e.information * 1e4) for e in edges]
    out = optimise_pose_graph(start, edges, robust=robust)
    assert np.allclose(optimise_pose_graph(start, scaled, robust=robust), out, atol=1e-8)
    assert _position_errors(out, gt).max() > 0.01  # the corrupted edge does move the map


def test_optimise_hard_edge_wins():
    gt, edges, start = _ring_graph()
    out = optimise_pose_graph(start, edges, hard_edges={edges[5].key})
    assert np.allclose(relative(out[5], out[6]), edges[5].T, atol=1e-4)


def test_optimise_leaves_unlinked_poses_and_checks_edges():
    gt = _ring()
    edges = [e for e in odometry_edges(gt) if e.source != 6 and e.target != 6]
    out = optimise_pose_graph(gt, edges)
    assert np.allclose(out, gt, atol=1e-6)
    with pytest.raises(FactError):
        optimise_pose_graph(gt, [Edge(0, 99, np.eye(4))])
    with pytest.raises(FactError):
        optimise_pose_graph(gt, edges, fixed=(40,))


def test_rechain_is_exact_and_follows_reversed_edges():
    rng = np.random.default_rng(5)
    truth = np.stack([from_xyz_rpy(*rng.normal(size=3) * 5, *rng.normal(size=3)) for _ in range(10)])
    poses = truth @ from_xyz_rpy(0.1, 0.2, 0.0, 0.0, 0.0, 0.05)  # all wrong but pose 0 is the anchor
    edges = odometry_edges(truth)
    edges[3] = Edge(4, 3, relative(truth[4], truth[3]))  # stored in the other direction
    out = rechain(poses, edges)
    anchor = poses[0] @ invert(truth[0])
    assert np.allclose(out, anchor @ truth, atol=1e-9)
    broken = rechain(poses, [e for e in edges if e.key != (5, 6)])
    assert np.allclose(broken[:6], (anchor @ truth)[:6], atol=1e-9)
    assert np.allclose(broken[6:], poses[6] @ invert(truth[6]) @ truth[6:], atol=1e-9)
    loops_only = rechain(poses, [Edge(0, 9, np.eye(4), "loop")])
    assert np.allclose(loops_only, poses)
