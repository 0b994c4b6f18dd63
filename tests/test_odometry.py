"""Odometry on a short synthetic drive: chained registration and kiss-icp recover the trajectory."""

import numpy as np
import pytest
from test_registration import make_scan, make_world

from fact.errors import FactError
from fact.geometry import from_xyz_rpy, invert, relative, rotation_angle
from fact.io.scene import Scan
from fact.mapping.odometry import estimate_odometry, make_odometry, odometry_edges_from
from fact.sensors import SensorModel

SENSOR = SensorModel("test", beams=32, elevation_min_rad=-0.5, elevation_max_rad=0.2, max_range_m=30.0)


@pytest.fixture(scope="module")
def drive():
    """Eight scans 1 m apart on a gentle left curve, with ground-truth poses."""
    rng = np.random.default_rng(3)
    world = make_world(rng)
    gt = [from_xyz_rpy(-4.0, -3.0, 1.8, 0, 0, 0.2)]
    step = from_xyz_rpy(1.0, 0.0, 0.0, 0, 0, np.deg2rad(2.0))
    for _ in range(7):
        gt.append(gt[-1] @ step)
    gt = np.stack(gt)
    return [Scan(make_scan(world, T, rng, n=12000)) for T in gt], gt


def _check_trajectory(poses, gt, rel_tol_m, end_tol_m):
    assert poses.shape == gt.shape
    for k in range(len(gt) - 1):
        E = invert(relative(gt[k], gt[k + 1])) @ relative(poses[k], poses[k + 1])
        assert np.linalg.norm(E[:3, 3]) < rel_tol_m and rotation_angle(E) < np.deg2rad(0.2)
    assert np.linalg.norm(poses[-1, :3, 3] - gt[-1, :3, 3]) < end_tol_m


@pytest.mark.parametrize("method", ["gicp", "icp_p2l"])
def test_chained_odometry_recovers_trajectory(drive, method):
    scans, gt = drive
    poses, results = estimate_odometry(scans, SENSOR, method, start_pose=gt[0], progress=False)
    assert np.allclose(poses[0], gt[0])
    assert len(results) == len(scans) - 1 and all(r.method == method for r in results)
    _check_trajectory(poses, gt, 0.01, 0.04)


def test_kiss_odometry_recovers_trajectory(drive):
    scans, gt = drive
    poses, results = estimate_odometry(scans, SENSOR, "kiss", progress=False)
    assert np.allclose(poses[0], np.eye(4)) and len(results) == len(scans) - 1
    _check_trajectory(gt[0] @ poses, gt, 0.03, 0.10)


def test_make_odometry_is_a_plain_callable(drive):
    scans, gt = drive
    odometry = make_odometry("gicp", progress=False)
    poses, edges = odometry(scans[:3], SENSOR)
    assert poses.shape == (3, 4, 4) and np.allclose(poses[0], np.eye(4))
    assert [e.key for e in edges] == [(0, 1), (1, 2)]
    assert not np.allclose(edges[0].information, np.eye(6))  # the registration's own information


def test_identity_init_and_edges_from_results(drive):
    scans, gt = drive
    poses, results = estimate_odometry(scans[:3], SENSOR, "gicp", "identity", progress=False)
    edges = odometry_edges_from(results)
    assert [e.key for e in edges] == [(0, 1), (1, 2)] and all(e.kind == "odometry" for e in edges)
    assert np.allclose(edges[1].T, relative(poses[1], poses[2])) and edges[1].information is results[1].information


def test_odometry_rejects_bad_arguments(drive):
    scans, _ = drive
    with pytest.raises(FactError):
        estimate_odometry([], SENSOR)
    with pytest.raises(FactError):
        estimate_odometry(scans[:2], SENSOR, init="magic", progress=False)
    with pytest.raises(FactError):
        estimate_odometry(scans[:2], SENSOR, method="ndt", progress=False)
