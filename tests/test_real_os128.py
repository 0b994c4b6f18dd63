"""The real Ouster OS1-128 street scans (scenes/real/os128_street): files, sensor preset, transforms, calls.

Known answers: the shipped transforms (our re-registration) agree with the Ouster SDK's own trajectory to
within class I0 (< 3 cm), and a metre of injected error is called I4. At the transform itself the shipped
model calls the pair well aligned (P(I0) + P(I1) 0.77 with its network alone, 32adf48d1c5d; the 8d2cb257f3a0
weights put only 0.46 there and the rest on I2-I4, docs/EXPERIMENTS.md, "real scans").
"""

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from fact.geometry import epsilon, from_xyz_rpy
from fact.io.kitti_poses import read_kitti_poses
from fact.io.pointcloud import read_scan
from fact.io.transform import read_transform
from fact.sensors import get_sensor

STREET = Path(__file__).resolve().parents[1] / "scenes" / "real" / "os128_street"
PAIRS = ((0, 1), (1, 2), (0, 2))


@cache
def scan(i: int) -> np.ndarray:
    """Scan i's points, read once (the tests only read them)."""
    return read_scan(STREET / f"scan_{i}.ply").points


def test_the_scans_read_with_intensity():
    s = read_scan(STREET / "scan_0.ply")
    assert s.points.shape == (107647, 3) and s.intensity is not None
    r = np.linalg.norm(s.points, axis=1)
    assert r.min() > 0 and 10.0 < np.median(r) < 13.0


def test_the_preset_has_the_units_beam_span():
    sensor = get_sensor("os128")
    assert sensor.beams == 128 and sensor.rate_hz == 10.0
    assert np.isclose(np.rad2deg(sensor.vertical_resolution_rad), (21.82 + 20.95) / 127)
    p = scan(0)
    elevation = np.rad2deg(np.arcsin(p[:, 2] / np.linalg.norm(p, axis=1)))
    assert -23.0 < np.quantile(elevation, 0.001) and np.quantile(elevation, 0.999) < 22.0


@pytest.mark.parametrize("a,b", PAIRS)
def test_the_transforms_agree_with_the_sdk_trajectory(a, b):
    poses = read_kitti_poses(STREET / "poses_ouster_kitti.txt")
    T_sdk = np.linalg.inv(poses[a]) @ poses[b]
    T = read_transform(STREET / f"T_{a}_{b}.txt")
    assert epsilon(scan(b), T_sdk, T) < 0.03


@pytest.fixture(scope="module")
def predictor():
    from fact.predict import Predictor

    return Predictor("pcr")


def test_a_metre_of_error_is_i4(predictor):
    T = read_transform(STREET / "T_0_1.txt") @ from_xyz_rpy(0.7, -0.5, 0.1, 0.0, 0.0, 0.03)
    probs, _ = predictor.score_pair(scan(0), scan(1), T, get_sensor("os128"))
    assert int(np.argmax(probs)) == 4


def test_the_registered_pair_is_called_well_aligned(predictor):
    probs, _ = predictor.score_pair(scan(0), scan(1), read_transform(STREET / "T_0_1.txt"), get_sensor("os128"))
    assert probs[:2].sum() > 0.5
