"""Pairwise registration: recovery of known offsets and the order/frame of the information matrices.

The synthetic world helpers here are also used by test_odometry.py and test_posegraph.py.
"""

import numpy as np
import pytest

from fact.errors import FactError
from fact.geometry import from_xyz_rpy, invert, rotation_angle, transform_points
from fact.mapping.registration import (
    adjoint,
    gicp,
    icp_point_to_plane,
    left_to_right_information,
    pair_information,
    plane_jacobian,
    register,
)


def _box_walls(rng, centre, size, yaw, density):
    """Points on the four vertical faces of a yawed box standing on z=0."""
    L, W, H = size
    faces = []
    for axis, sign, length in [(0, 1, W), (0, -1, W), (1, 1, L), (1, -1, L)]:
        m = int(density * length * H)
        p = np.zeros((m, 3))
        p[:, axis] = sign * (L if axis == 0 else W) / 2
        p[:, 1 - axis] = rng.uniform(-0.5, 0.5, m) * length
        p[:, 2] = rng.uniform(0, H, m)
        faces.append(p)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.vstack(faces) @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) + [centre[0], centre[1], 0]


def make_world(rng, half=40.0, density=30.0, n_boxes=25, n_poles=30):
    """A structured world: ground plane, box buildings and poles, sampled with `density` points per m^2."""
    g = int(density * (2 * half) ** 2)
    parts = [np.c_[rng.uniform(-half, half, (g, 2)), np.zeros(g)]]
    for _ in range(n_boxes):
        size = rng.uniform([2, 2, 3], [8, 8, 8])
        parts.append(_box_walls(rng, rng.uniform(-half, half, 2), size, rng.uniform(0, np.pi), density))
    for _ in range(n_poles):
        c, a = rng.uniform(-half, half, 2), rng.uniform(0, 2 * np.pi, 800)
        parts.append(np.c_[c[0] + 0.2 * np.cos(a), c[1] + 0.2 * np.sin(a), rng.uniform(0, 4, 800)])
    return np.vstack(parts)


def corridor_world(rng, length=120.0, half_width=3.0, density=30.0):
    """Floor and two parallel walls along x: translation along x is unobservable."""
    m = int(density * length * 2 * half_width)
    floor = np.c_[rng.uniform(-length / 2, length / 2, m), rng.uniform(-half_width, half_width, m), np.zeros(m)]
    w = int(density * length * 4.0)
    walls = [
        np.c_[rng.uniform(-length / 2, length / 2, w), np.full(w, s * half_width), rng.uniform(0, 4, w)]
        for s in (-1, 1)
    ]
    return np.vstack([floor, *walls])


def make_scan(world, T_world_sensor, rng, n=15000, max_range=30.0, noise=0.01):
    """A scan in the sensor frame: n random world points within range, with Gaussian noise (float32)."""
    local = transform_points(invert(T_world_sensor), world)
    r = np.linalg.norm(local, axis=1)
    local = local[(r > 1.5) & (r < max_range)]
    idx = rng.choice(len(local), min(n, len(local)), replace=False)
    return (local[idx] + rng.normal(0, noise, (len(idx), 3))).astype(np.float32)


@pytest.fixture(scope="module")
def pair():
    rng = np.random.default_rng(0)
    world = make_world(rng)
    P0 = from_xyz_rpy(1.0, -2.0, 1.8, 0, 0, 0.3)
    delta = from_xyz_rpy(0.05, -0.03, 0.01, 0.002, -0.003, np.deg2rad(1.0))
    return make_scan(world, P0 @ delta, rng), make_scan(world, P0, rng), delta


def _errors(T_true, T_est):
    E = invert(T_true) @ T_est
    return float(np.linalg.norm(E[:3, 3])), float(np.rad2deg(rotation_angle(E)))


@pytest.mark.parametrize("information", ["model", "open3d", "plane"])
def test_icp_point_to_plane_recovers_known_offset(pair, information):
    source, target, delta = pair
    res = icp_point_to_plane(source, target, information=information)
    dt, dr = _errors(delta, res.T)
    assert dt < 0.01 and dr < 0.1
    assert res.method == "icp_p2l" and 0.2 < res.fitness <= 1.0 and res.inlier_rmse < 0.1
    assert res.information.shape == (6, 6) and np.allclose(res.information, res.information.T)
    assert np.all(np.linalg.eigvalsh(res.information) > 0)


@pytest.mark.parametrize("method", ["gicp", "vgicp"])
def test_gicp_recovers_known_offset(pair, method):
    source, target, delta = pair
    res = gicp(source, target, method=method)
    dt, dr = _errors(delta, res.T)
    assert dt < 0.01 and dr < 0.1
    assert res.method == method and res.converged and res.iterations >= 1 and 0.5 < res.fitness <= 1.0


def test_prepared_clouds_are_reused_and_give_the_same_registration(pair):
    from fact.mapping import registration as reg

    source, target, delta = pair
    start = delta @ from_xyz_rpy(0.4, -0.3, 0.0, 0, 0, 0.03)
    reg._prepared.clear()
    misses = reg._prepared.misses
    first = reg.reregister(source, target, start, coarse=True)
    assert reg._prepared.misses - misses == 6  # three stages, two clouds
    reg._prepared.clear()
    plain = reg.reregister(source.copy(), target.copy(), start, coarse=True)
    misses = reg._prepared.misses
    again = reg.reregister(source.copy(), target.copy(), delta @ from_xyz_rpy(-0.2, 0.2, 0.0, 0, 0, -0.02), coarse=True)
    assert reg._prepared.misses == misses  # keyed by content: copies are the same clouds
    # a fresh preparation: the same result, to the threads' summation order
    assert np.allclose(first.T, plain.T, atol=1e-6) and abs(first.fitness - plain.fitness) < 1e-3
    assert _errors(delta, again.T)[0] < 0.01 and np.allclose(first.information, plain.information)


def test_initial_guess_is_used(pair):
    source, target, delta = pair
    far = from_xyz_rpy(1.5, 0.0, 0.0, 0, 0, 0)  # 1.5 m away: out of reach of 0.1 m correspondences
    shifted = transform_points(far, source)
    near_truth = delta @ invert(far) @ from_xyz_rpy(0.03, 0.02, 0, 0, 0, 0.002)
    res = register(shifted, target, near_truth, "icp_p2l")
    assert _errors(delta @ invert(far), res.T)[0] < 0.01


def test_open3d_information_is_rotation_first_about_target_points():
    """Open3D's matrix equals sum G^T G with G = [-[q]x | I] at the TARGET points q: rotation-first, left perturbation."""
    import open3d as o3d

    rng = np.random.default_rng(1)
    target = rng.uniform(-5, 5, (50, 3))
    T = from_xyz_rpy(0.5, -1.0, 0.2, 0.1, -0.2, 0.7)
    source = transform_points(invert(T), target)
    clouds = []
    for pts in (source, target):
        c = o3d.geometry.PointCloud()
        c.points = o3d.utility.Vector3dVector(pts)
        clouds.append(c)
    got = np.array(o3d.pipelines.registration.get_information_matrix_from_point_clouds(*clouds, 0.01, T))
    expected = np.zeros((6, 6))
    for q in target:
        G = np.hstack([-_skew(q), np.eye(3)])
        expected += G.T @ G
    assert np.allclose(got, expected, atol=1e-6)


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def test_left_to_right_information_matches_right_jacobian():
    """With q = T s, G_left(q) Ad_T is d(T exp(xi) s)/d xi, so A^T I_left A is the right-perturbation information."""
    import gtsam

    T = from_xyz_rpy(2.0, -1.0, 0.5, 0.3, -0.1, 1.2)
    assert np.allclose(adjoint(T), gtsam.Pose3(T).AdjointMap())
    s = np.array([3.0, -2.0, 1.0])
    G_left = np.hstack([-_skew(T[:3, :3] @ s + T[:3, 3]), np.eye(3)])
    J_right = T[:3, :3] @ np.hstack([-_skew(s), np.eye(3)])
    assert np.allclose(G_left @ adjoint(T), J_right)
    assert np.allclose(left_to_right_information(G_left.T @ G_left, T), J_right.T @ J_right)


@pytest.fixture(scope="module")
def corridor_pair():
    """Corridor along world x, source sensor yawed 90 deg: world x is the source's -y (rotation-first index 4)."""
    rng = np.random.default_rng(2)
    world = corridor_world(rng)
    P0 = from_xyz_rpy(0, 0, 1.5, 0, 0, 0)
    P1 = from_xyz_rpy(0.3, 0.2, 1.5, 0, 0, np.pi / 2)
    return make_scan(world, P1, rng), make_scan(world, P0, rng), invert(P0) @ P1


@pytest.mark.parametrize("method", ["icp_plane", "icp_model", "gicp", "kiss_helper"])
def test_information_shows_corridor_degeneracy_in_source_frame(corridor_pair, method):
    """The weak direction is index 4 (ty, the corridor axis in the source frame), whichever way it is computed."""
    source, target, T_true = corridor_pair
    if method == "gicp":
        info = gicp(source, target, T_true).information
    elif method == "icp_model":
        info = icp_point_to_plane(source, target, T_true).information
    elif method == "kiss_helper":  # what odometry gives kiss-icp's T
        info = pair_information(source, target, T_true)
    else:
        info = icp_point_to_plane(source, target, T_true, information="plane").information
    d = np.diag(info)
    assert d[4] < 0.02 * min(d[3], d[5])
    assert d[4] < 0.02 * d[:3].min()
    if method != "icp_plane":
        w, V = np.linalg.eigh(info)
        assert abs(V[4, 0]) > 0.99 and w[0] < 0.01 * w[1]  # the weakest direction is the corridor axis


def test_information_model_agrees_between_methods(pair):
    """Same pair: the shared model agrees across methods (the native matrices differed by 60-1000x)."""
    source, target, _ = pair
    model = [register(source, target, None, m).information for m in ("icp_p2l", "gicp", "vgicp")]
    for info in model:
        assert np.allclose(info, info.T) and np.linalg.eigvalsh(info).min() > 0
        ratio = np.linalg.eigvalsh(info) / np.linalg.eigvalsh(model[0])
        assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio
        assert np.all(np.abs(np.diag(info) / np.diag(model[0]) - 1) < 0.5)
    native_icp = icp_point_to_plane(source, target, information="open3d").information
    native_gicp = gicp(source, target, information="small_gicp").information
    assert np.median(np.diag(native_gicp) / np.diag(native_icp)) > 20  # the disagreement being fixed
    # Scale: the translation standard deviation the model implies on this 15k-point pair (see INFO_SIGMA_M).
    std_t = np.sqrt(np.diag(np.linalg.inv(model[0]))[3:])
    assert np.all((std_t > 2e-4) & (std_t < 5e-3))


def test_plane_jacobian_is_rotation_first_right_perturbation():
    """Rows of plane_jacobian are d(n . (T Exp(xi) s - q))/d xi for gtsam's rotation-first Expmap."""
    import gtsam

    rng = np.random.default_rng(3)
    T = from_xyz_rpy(1.0, -2.0, 0.5, 0.2, -0.1, 0.8)
    s = rng.normal(size=(5, 3)) * 5
    n = rng.normal(size=(5, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    J = plane_jacobian(s, n, T[:3, :3])
    h = 1e-6
    for k in range(6):
        xi = np.zeros(6)
        xi[k] = h
        Tp, Tm = T @ gtsam.Pose3.Expmap(xi).matrix(), T @ gtsam.Pose3.Expmap(-xi).matrix()
        num = np.einsum("ij,ij->i", n, transform_points(Tp, s) - transform_points(Tm, s)) / (2 * h)
        assert np.allclose(J[:, k], num, atol=1e-5)


def test_pair_information_without_overlap_is_zero(pair):
    source, target, _ = pair
    assert np.array_equal(pair_information(source, target, from_xyz_rpy(500, 0, 0, 0, 0, 0)), np.zeros((6, 6)))
    with pytest.raises(FactError):
        pair_information(source[:5], target, np.eye(4))


def test_open3d_information_is_blind_to_degeneracy():
    """Documents why the model is point-to-plane: Open3D's translation block is (correspondences) x I in a corridor."""
    rng = np.random.default_rng(2)
    world = corridor_world(rng)
    P0 = from_xyz_rpy(0, 0, 1.5, 0, 0, 0)
    source, target = make_scan(world, P0, rng), make_scan(world, P0, rng)
    res = icp_point_to_plane(source, target, information="open3d")  # no longer the default
    d = np.diag(res.information)
    assert d[3] == pytest.approx(d[4], rel=1e-6) and d[3] == pytest.approx(d[5], rel=1e-6)


def test_bad_input_raises():
    pts = np.zeros((100, 3))
    with pytest.raises(FactError):
        icp_point_to_plane(pts[:5], pts)
    with pytest.raises(FactError):
        gicp(np.zeros((100, 2)), pts)
    with pytest.raises(FactError):
        register(pts, pts, method="ndt")
    with pytest.raises(FactError):
        icp_point_to_plane(pts, pts, information="hessian")
    with pytest.raises(FactError):
        gicp(pts, pts, information="open3d")
