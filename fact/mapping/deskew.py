"""Ego-motion within a sweep: the pose of each firing, and deskewing a scan into its reference frame.

A spinning lidar fires over a whole revolution (100 ms at 10 Hz) while the vehicle moves: a raw point lies in
the sensor frame of its own firing time. With the sensor's body twist xi over the sweep (constant velocity:
rotation rate, velocity, in the sensor frame) and a point's time tau relative to the scan's reference time, the
firing frame is T_ref_fire(tau) = exp(xi tau), and deskewing maps a raw point p to exp(xi tau) p, in the frame
of the reference time. Scan times here are that reference: the moment the sensor faces forward, mid-sweep
(KITTI triggers its cameras there), so tau runs over [-T/2, T/2).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from fact.errors import FactError
from fact.geometry import invert, se3_log


def _skew(w: np.ndarray) -> np.ndarray:
    """(N,3,3) cross-product matrices of (N,3) vectors."""
    out = np.zeros((len(w), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    return out - out.transpose(0, 2, 1)


def firing_poses(twist: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (N,3,3) and translations (N,3) of exp(twist * tau) for each time tau: the firing frames in
    the reference frame (exact screw motion, the batched form of fact.geometry.se3_exp)."""
    xi = np.asarray(twist, np.float64)
    if xi.shape != (6,) or not np.isfinite(xi).all():
        raise FactError(f"a twist is 6 finite numbers (rotation rate, velocity), got shape {xi.shape}")
    tau = np.asarray(times, np.float64).reshape(-1)
    phi = tau[:, None] * xi[:3]
    theta = np.linalg.norm(phi, axis=1)
    small = theta < 1e-6
    th = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta**2 / 24, (1 - np.cos(th)) / th**2)  # V = I + a [phi]x + b [phi]x^2
    b = np.where(small, 1 / 6 - theta**2 / 120, (th - np.sin(th)) / th**3)
    K = _skew(phi)
    V = np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)
    return Rotation.from_rotvec(phi).as_matrix().reshape(-1, 3, 3), V @ xi[3:] * tau[:, None]


def deskew(points: np.ndarray, times: np.ndarray, twist: np.ndarray) -> np.ndarray:
    """Raw points (N,3), each in the sensor frame at its time tau (s, relative to the reference), mapped into
    the reference frame: exp(twist tau) p. float32 in, float32 out."""
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] != 3 or len(times) != len(p):
        raise FactError(f"deskew needs (N,3) points and N times, got {p.shape} and {len(times)}")
    R, t = firing_poses(twist, times)
    return (np.einsum("nij,nj->ni", R, p.astype(np.float64)) + t).astype(p.dtype)


def sweep_twist(poses: np.ndarray, times: np.ndarray, i: int) -> np.ndarray:
    """The body twist of scan i from a trajectory (N,4,4) and its times: the motion between its neighbours
    (central, one-sided at the ends) over their time; zeros for a single pose. Exact at constant velocity,
    where the body twist is the same all along the path."""
    n = len(poses)
    if n < 2:
        return np.zeros(6)
    a, b = max(i - 1, 0), min(i + 1, n - 1)
    dt = float(times[b] - times[a])
    if not np.isfinite(dt) or dt <= 0:
        raise FactError(f"scan times must increase (scans {a} and {b}: dt {dt})")
    return se3_log(invert(poses[a]) @ poses[b]) / dt
