"""SE(3) helpers (its exponential and logarithm too), the point transformation error epsilon, the five PCR classes
and the synthetic perturbation.

Conventions: ``T_a_b`` maps coordinates in frame b to frame a; poses are ``T_world_sensor``;
an edge's transform ``T_i_j`` maps the source scan j into the target scan i's frame.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

# Upper bounds of classes I0..I3 in metres; I4 is [0.50, inf).
CLASS_BOUNDS_M: tuple[float, ...] = (0.03, 0.10, 0.25, 0.50)
N_CLASSES = len(CLASS_BOUNDS_M) + 1
CLASS4_MAX_EPS_M = 10.0  # drawn class-4 errors are log-uniform in [0.5, 10] m
BAD_CLASS = 3  # classes >= this are "bad" edges: epsilon >= 0.25 m
# Representative epsilon of each class (the expected error's weights): interval midpoints, 1.5x the last bound for I4.
_EDGES = (0.0, *CLASS_BOUNDS_M)
CLASS_EPS_M: tuple[float, ...] = (*((a + b) / 2 for a, b in zip(_EDGES[:-1], _EDGES[1:])), 1.5 * CLASS_BOUNDS_M[-1])

# The CorAl-style synthetic task: class k is (theta, e_d) = (0.01 k rad, 0.1 k m), k = 0..9.
SYNTHETIC_LEVELS: tuple[tuple[float, float], ...] = tuple((0.01 * k, 0.1 * k) for k in range(10))


def make_T(R: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
    """A 4x4 float64 transform from a rotation matrix and a translation."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform, or of each of (..., 4, 4), exact in structure (R^T, -R^T t)."""
    T = np.asarray(T, dtype=np.float64)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros(T.shape)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3:])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to (N,3) points; keeps the input dtype."""
    out = points.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    return out.astype(points.dtype, copy=False)


def relative(T_w_i: np.ndarray, T_w_j: np.ndarray) -> np.ndarray:
    """T_i_j from two poses in the same world frame (or from two (..., 4, 4) stacks of them)."""
    return invert(T_w_i) @ T_w_j


def from_xyz_rpy(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Transform from translation and roll/pitch/yaw (radians, applied as Rz(yaw) Ry(pitch) Rx(roll))."""
    R = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    return make_T(R, [x, y, z])


def to_xyz_rpy(T: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """Inverse of ``from_xyz_rpy``."""
    yaw, pitch, roll = Rotation.from_matrix(T[:3, :3]).as_euler("ZYX")
    x, y, z = T[:3, 3]
    return float(x), float(y), float(z), float(roll), float(pitch), float(yaw)


def from_quat(t: np.ndarray, q_xyzw: np.ndarray) -> np.ndarray:
    """Transform from a translation and a unit quaternion (x, y, z, w); (n, 4, 4) from (n, 3) and (n, 4)."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.ndim == 1:
        return make_T(Rotation.from_quat(q).as_matrix(), t)
    out = np.zeros((len(q), 4, 4))
    out[:, :3, :3] = Rotation.from_quat(q).as_matrix().reshape(-1, 3, 3)
    out[:, :3, 3] = t
    out[:, 3, 3] = 1.0
    return out


def to_quat(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation and quaternion (x, y, z, w, with w >= 0) of a transform."""
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    if q[3] < 0:
        q = -q
    return T[:3, 3].copy(), q


def from_rotvec_translation(xi: np.ndarray) -> np.ndarray:
    """Transform from a 6-vector (rotation vector, translation), rotation and translation taken as they are
    (not the SE(3) exponential: see se3_exp)."""
    return make_T(Rotation.from_rotvec(xi[:3]).as_matrix(), xi[3:])


def _left_jacobians(w: np.ndarray) -> np.ndarray:
    """(n,3,3) left Jacobians of SO(3) at (n,3) rotation vectors."""
    th = np.linalg.norm(w, axis=1)
    W = np.zeros((len(w), 3, 3))
    W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    small = th <= 1e-6
    t = np.where(small, 1.0, th)
    a = np.where(small, 0.5, (1 - np.cos(t)) / t**2)[:, None, None]
    b = np.where(small, 1 / 6, (t - np.sin(t)) / t**3)[:, None, None]
    return np.eye(3) + a * W + b * W @ W


def se3_log(T: np.ndarray) -> np.ndarray:
    """Twist (rotation vector, velocity) of a transform, or (..., 6) of (..., 4, 4): se3_exp(se3_log(T)) == T."""
    T = np.asarray(T, np.float64)
    M = T.reshape(-1, 4, 4)
    w = Rotation.from_matrix(M[:, :3, :3]).as_rotvec().reshape(-1, 3)
    v = np.linalg.solve(_left_jacobians(w), M[:, :3, 3:])[..., 0]
    return np.concatenate([w, v], axis=1).reshape(T.shape[:-2] + (6,))


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Transform of a twist (rotation first): constant body velocity for unit time, a screw motion."""
    return make_T(Rotation.from_rotvec(xi[:3]).as_matrix(), _left_jacobians(np.reshape(xi[:3], (1, 3)))[0] @ xi[3:])


ROTATION_TOL = 1e-3  # largest |R^T R - I| entry of a pose or transform read from a file (a few printed decimals)


def rotation_deviation(R: np.ndarray) -> float | np.ndarray:
    """How far a 3x3 matrix is from a rotation: the largest entry of |R^T R - I|, inf for a reflection; one per
    matrix of (..., 3, 3)."""
    R = np.asarray(R, dtype=np.float64)
    dev = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-2, -1))
    dev = np.where(np.linalg.det(R) <= 0, np.inf, dev)
    return float(dev) if dev.ndim == 0 else dev


class NotARotation(ValueError):
    """A 3x3 block too far from a rotation; ``index``: its position in a batch (None for one transform)."""

    def __init__(self, message: str, index: int | None = None):
        super().__init__(message)
        self.index = index


def nearest_rigid(T: np.ndarray) -> np.ndarray:
    """T with its 3x3 block replaced by the nearest rotation (SVD) so that inverting by transpose is exact;
    T itself when it is a rotation to 1e-9 already (files written at full precision read back exactly). Also
    each of (..., 4, 4).

    NotARotation (a ValueError) when a block is further than ROTATION_TOL from a rotation, or a reflection.
    """
    out = np.array(T, dtype=np.float64)
    dev = np.asarray(rotation_deviation(out[..., :3, :3]))
    if (far := dev > ROTATION_TOL).any():
        k = np.unravel_index(np.argmax(far), far.shape) if far.ndim else ()
        raise NotARotation(f"the 3x3 block is not a rotation (|R^T R - I| up to {dev[k]:.2g}, or a reflection)",
                           int(np.ravel_multi_index(k, far.shape)) if far.ndim else None)  # fmt: skip
    fix = dev > 1e-9
    if fix.any():
        U, _, Vt = np.linalg.svd(out[..., :3, :3][fix])
        out[..., :3, :3][fix] = U @ Vt
    return out


def rotation_angle(T: np.ndarray) -> float | np.ndarray:
    """Rotation angle of a transform in radians, in [0, pi]; one per transform of (..., 4, 4). From the rotation's
    cosine (its trace) and sine (its skew part) together: accurate near 0 and near pi alike."""
    R = np.asarray(T, dtype=np.float64)[..., :3, :3]
    c = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    skew = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    angle = np.arctan2(0.5 * np.linalg.norm(skew, axis=-1), c)
    return float(angle) if angle.ndim == 0 else angle


def pose_distance(A: np.ndarray, B: np.ndarray) -> float | np.ndarray:
    """Translation difference plus 10 m times the rotation angle between two transforms (metres); one per pair
    of two (..., 4, 4) stacks."""
    D = invert(A) @ B
    return np.linalg.norm(D[..., :3, 3], axis=-1) + 10.0 * rotation_angle(D)


def epsilon(points: np.ndarray, T_true: np.ndarray, T_est: np.ndarray) -> float:
    """Point transformation error (paper eq. 3): mean distance between the points mapped by truth and estimate."""
    if len(points) == 0:
        raise ValueError("epsilon needs at least one point")
    D = T_true - T_est
    p = points.astype(np.float64)
    diff = p @ D[:3, :3].T + D[:3, 3]
    return float(np.linalg.norm(diff, axis=1).mean())


def pcr_class(eps: float | np.ndarray) -> int | np.ndarray:
    """Class index k such that epsilon lies in I_k (I0=[0,.03), ..., I4=[.5,inf))."""
    k = np.searchsorted(np.asarray(CLASS_BOUNDS_M), eps, side="right")
    return int(k) if np.ndim(k) == 0 else k


def class_label(k: int) -> str:
    """Human label of class k with its bounds, e.g. 'I2 [0.10, 0.25) m'."""
    lo = 0.0 if k == 0 else CLASS_BOUNDS_M[k - 1]
    hi = f"{CLASS_BOUNDS_M[k]:.2f})" if k < len(CLASS_BOUNDS_M) else "inf)"
    return f"I{k} [{lo:.2f}, {hi} m"


def synthetic_perturbation(theta: float, e_d: float, rng: np.random.Generator) -> np.ndarray:
    """CorAl-style perturbation in the source sensor frame: yaw of +-theta, xy offset of length e_d.

    The sign of the angle and the direction of the offset are drawn uniformly (the reference code
    only drew positive angles and first-quadrant directions). Apply as ``T_est = T_true @ delta``.
    """
    sign = rng.choice([-1.0, 1.0])
    phi = rng.uniform(0.0, 2.0 * np.pi)
    R = Rotation.from_rotvec([0.0, 0.0, sign * theta]).as_matrix()
    return make_T(R, [e_d * np.cos(phi), e_d * np.sin(phi), 0.0])


def random_perturbation(max_angle: float, max_translation: float, rng: np.random.Generator) -> np.ndarray:
    """Perturbation with a uniformly random rotation axis and translation direction and continuous magnitudes."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    angle = rng.uniform(0.0, max_angle)
    dist = rng.uniform(0.0, max_translation)
    return make_T(Rotation.from_rotvec(axis * angle).as_matrix(), direction * dist)


def perturbation_for_epsilon(
    points: np.ndarray, target_eps: float, rng: np.random.Generator, slide: np.ndarray | None = None
) -> np.ndarray:
    """A perturbation D whose epsilon (T D vs T) is target_eps.

    Random rotation axis and translation direction, or, given a unit ``slide`` direction (source frame), a
    translation along it with a little rotation: the failure of odometry on a degenerate stretch.
    """
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    if slide is None:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        mix = rng.uniform(0.0, 1.0)  # share of the error from rotation
    else:
        direction = np.sign(rng.uniform(-1, 1)) * slide / np.linalg.norm(slide)
        mix = rng.uniform(0.0, 0.1)
    xi = np.r_[mix * axis * 0.05, (1 - mix) * direction]
    lo, hi = 0.0, 1.0
    while epsilon(points, np.eye(4), from_rotvec_translation(hi * xi)) < target_eps:
        hi *= 2.0
    for _ in range(40):  # bisection on the scale
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if epsilon(points, np.eye(4), from_rotvec_translation(mid * xi)) < target_eps else (lo, mid)
    return from_rotvec_translation(0.5 * (lo + hi) * xi)


SLIDE_SHARE = 0.5  # share of training perturbations that slide along the direction of travel


def training_perturbation(T_true: np.ndarray, points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """An estimate off T_true by an epsilon drawn inside a class drawn uniformly, as the training data draws its
    errors: half of them slide along the direction of travel (the translation of T_true, in the source frame),
    the rest about a random axis and direction. ``points`` are the source scan's."""
    slide = T_true[:3, :3].T @ T_true[:3, 3] if rng.uniform() < SLIDE_SHARE else None
    if slide is not None and np.linalg.norm(slide) < 0.1:
        slide = None  # no travel to slide along
    k = int(rng.integers(len(CLASS_BOUNDS_M) + 1))
    return T_true @ perturbation_for_epsilon(points, eps_in_class(k, rng), rng, slide)


def eps_in_class(k: int, rng: np.random.Generator) -> float:
    """An epsilon drawn inside class k: uniform in the bounded classes, log-uniform in [0.5, 10] m in the open one."""
    bounds = (0.0, *CLASS_BOUNDS_M, CLASS4_MAX_EPS_M)
    if k == len(CLASS_BOUNDS_M):  # the open class: log-uniform, metre-scale failures as often as 0.5 m ones
        return float(np.exp(rng.uniform(np.log(bounds[k]), np.log(bounds[k + 1]))))
    return float(rng.uniform(bounds[k], bounds[k + 1]))
