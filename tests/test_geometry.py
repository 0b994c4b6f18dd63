import numpy as np
import pytest

from fact.geometry import (
    CLASS_BOUNDS_M,
    epsilon,
    from_quat,
    from_xyz_rpy,
    invert,
    make_T,
    nearest_rigid,
    pcr_class,
    pose_distance,
    random_perturbation,
    rotation_angle,
    rotation_deviation,
    synthetic_perturbation,
    to_xyz_rpy,
)


def rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_epsilon_translation_by_hand():
    pts = np.array([[1, 0, 0], [0, 1, 0], [5, 5, 5]], dtype=np.float32)
    assert epsilon(pts, np.eye(4), make_T(t=[0.1, 0, 0])) == pytest.approx(0.1)


def test_epsilon_rotation_by_hand():
    # Rotating by pi about z moves (1,0,0)->(-1,0,0) (distance 2) and (3,0,0)->(-3,0,0) (distance 6).
    pts = np.array([[1, 0, 0], [3, 0, 0]], dtype=np.float32)
    assert epsilon(pts, np.eye(4), make_T(rz(np.pi))) == pytest.approx(4.0)
    # A quarter turn moves (1,0,0) to (0,1,0): sqrt(2).
    assert epsilon(pts[:1], np.eye(4), make_T(rz(np.pi / 2))) == pytest.approx(np.sqrt(2))


def test_epsilon_depends_only_on_relative_error():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(100, 3)).astype(np.float32) * 10
    A = from_xyz_rpy(3, -2, 1, 0.1, -0.2, 0.7)
    D = from_xyz_rpy(0.05, 0, 0, 0, 0, 0.01)
    eps = epsilon(pts, A, A @ D)
    assert eps == pytest.approx(epsilon(pts, np.eye(4), D), rel=1e-9)
    assert epsilon(pts, A, A) == 0.0


def test_class_bounds_half_open():
    assert CLASS_BOUNDS_M == (0.03, 0.10, 0.25, 0.50)
    assert pcr_class(0.0) == 0
    assert pcr_class(0.0299) == 0
    assert pcr_class(0.03) == 1
    assert pcr_class(0.0999) == 1
    assert pcr_class(0.10) == 2
    assert pcr_class(0.25) == 3
    assert pcr_class(0.4999) == 3
    assert pcr_class(0.5) == 4
    assert pcr_class(12.0) == 4
    assert list(pcr_class(np.array([0.01, 0.2, 0.7]))) == [0, 2, 4]


def test_rpy_and_inverse_round_trip():
    T = from_xyz_rpy(1, 2, 3, 0.3, -0.2, 2.5)
    assert np.allclose(to_xyz_rpy(T), (1, 2, 3, 0.3, -0.2, 2.5))
    assert np.allclose(T @ invert(T), np.eye(4), atol=1e-15)


def test_synthetic_perturbation_magnitude_and_unbiased_direction():
    rng = np.random.default_rng(1)
    deltas = [synthetic_perturbation(0.03, 0.3, rng) for _ in range(4000)]
    angles = np.array([np.arctan2(D[1, 0], D[0, 0]) for D in deltas])
    t = np.array([D[:3, 3] for D in deltas])
    assert np.allclose(np.abs(angles), 0.03)
    assert np.allclose(np.linalg.norm(t, axis=1), 0.3)
    assert np.allclose(t[:, 2], 0.0)
    # Both signs of the angle and all four quadrants of the offset direction occur about equally.
    assert 0.45 < (angles > 0).mean() < 0.55
    quadrant = (t[:, 0] > 0).astype(int) * 2 + (t[:, 1] > 0).astype(int)
    counts = np.bincount(quadrant, minlength=4) / len(t)
    assert np.all(np.abs(counts - 0.25) < 0.03)


def test_random_perturbation_bounds():
    rng = np.random.default_rng(2)
    for _ in range(200):
        D = random_perturbation(0.05, 0.4, rng)
        assert rotation_angle(D) <= 0.05 + 1e-12
        assert np.linalg.norm(D[:3, 3]) <= 0.4 + 1e-12
        assert np.allclose(D[:3, :3] @ D[:3, :3].T, np.eye(3))


def test_class_representatives_are_the_interval_midpoints():
    from fact.geometry import CLASS_EPS_M

    assert CLASS_EPS_M == pytest.approx((0.015, 0.065, 0.175, 0.375, 0.75))


def test_rotation_angle_by_hand_near_zero_and_near_pi():
    for a in (0.0, 1e-9, 1e-4, 0.3, 2.0, np.pi - 1e-7, np.pi):
        T = make_T(rz(a))
        assert rotation_angle(T) == pytest.approx(a, abs=1e-12)
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    from scipy.spatial.transform import Rotation

    assert rotation_angle(make_T(Rotation.from_rotvec(0.7 * axis).as_matrix())) == pytest.approx(0.7, abs=1e-12)


def test_batched_geometry_equals_one_at_a_time():
    rng = np.random.default_rng(3)
    T = np.stack([from_xyz_rpy(*rng.normal(size=3) * 5, *rng.uniform(-3, 3, 3)) for _ in range(20)])
    assert np.allclose(invert(T), [invert(x) for x in T], atol=1e-15)
    assert np.allclose(rotation_angle(T), [rotation_angle(x) for x in T], atol=1e-12)
    B = T[::-1]
    assert np.allclose(pose_distance(T, B), [pose_distance(a, b) for a, b in zip(T, B)])
    assert pose_distance(T[0], T[0]) == pytest.approx(0.0, abs=1e-12)
    D = make_T(rz(0.1), [3.0, 4.0, 0.0])  # 5 m and 0.1 rad: 5 + 10 x 0.1
    assert pose_distance(T[0], T[0] @ D) == pytest.approx(6.0)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    t = rng.normal(size=(20, 3))
    assert np.allclose(from_quat(t, q), [from_quat(a, b) for a, b in zip(t, q)])


def test_nearest_rigid_of_a_stack_mends_the_printed_ones_and_refuses_a_reflection():
    T = np.stack([from_xyz_rpy(1, 2, 3, 0.1, 0.2, 0.3), from_xyz_rpy(0, 0, 0, 1.0, -0.5, 2.0)])
    printed = np.round(T, 6)  # a file's decimals: not quite a rotation
    fixed = nearest_rigid(printed)
    assert np.array_equal(nearest_rigid(T), T)  # exact ones are kept as they are
    assert (rotation_deviation(fixed[:, :3, :3]) < 1e-12).all() and np.abs(fixed - T).max() < 2e-6
    assert np.array_equal(fixed[1], nearest_rigid(printed[1]))
    bad = T.copy()
    bad[1, :3, 0] *= -1  # a reflection
    assert rotation_deviation(bad[:, :3, :3])[1] == np.inf
    with pytest.raises(ValueError, match="not a rotation"):
        nearest_rigid(bad)
