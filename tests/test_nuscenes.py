"""nuScenes import from the JSON tables: LIDAR_TOP chain, pose = ego @ calib with w-first quaternions."""

import numpy as np
import pytest
from nuscenes_fixture import write_nuscenes_tables

from fact.errors import FactError
from fact.io.nuscenes import import_nuscenes, pose_from_record
from fact.io.scene import odometry_edges


@pytest.fixture
def nusc(tmp_path):
    return tmp_path, write_nuscenes_tables(tmp_path)


def test_lidar_chain_poses_points_and_times(nusc):
    root, exp = nusc
    scene = import_nuscenes(root, exp["scene"], use_gt_as_estimate=True)
    lidar = exp["lidar"]
    assert len(scene) == 3 and scene.meta["sample_data_tokens"] == [e["token"] for e in lidar]
    np.testing.assert_allclose(scene.gt_poses, [e["pose"] for e in lidar], rtol=0, atol=1e-12)
    assert np.array_equal(scene.poses, scene.gt_poses) and scene.poses is not scene.gt_poses
    assert np.allclose(scene.timestamps, [e["timestamp"] * 1e-6 for e in lidar], rtol=0, atol=1e-6)
    assert np.all(np.diff(scene.timestamps) > 0)
    for scan, e in zip(scene.scans, lidar, strict=True):
        assert np.array_equal(scan.points, e["points"]) and np.array_equal(scan.intensity, e["intensity"])
    assert [(e.target, e.source, e.kind) for e in scene.edges] == [(0, 1, "odometry"), (1, 2, "odometry")]
    assert scene.sensor.name == "hdl32"


def test_quaternion_is_w_first():
    # 90 degrees about z, written (w, x, y, z); read as (x, y, z, w) it would be 180 degrees about another axis
    T = pose_from_record({"rotation": [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], "translation": [1, 2, 3]})
    np.testing.assert_allclose(T, [[0, -1, 0, 1], [1, 0, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]], atol=1e-15)


def test_keyframes_only_and_odometry(nusc):
    root, exp = nusc
    calls = []

    def odometry(scans, sensor):
        calls.append((len(scans), sensor.name))
        poses = np.stack([np.eye(4)] * len(scans))
        return poses, odometry_edges(poses)

    scene = import_nuscenes(root, exp["scene"], sweeps=False, odometry=odometry)
    assert calls == [(2, "hdl32")] and np.array_equal(scene.poses, np.stack([np.eye(4)] * 2))
    np.testing.assert_allclose(scene.gt_poses, [e["pose"] for e in exp["lidar"] if e["key"]], atol=1e-12)


def test_errors(nusc):
    root, exp = nusc
    with pytest.raises(FactError, match="needs odometry"):
        import_nuscenes(root, exp["scene"])
    with pytest.raises(FactError, match="no scene 'scene-9'.*scene-0001, scene-0002"):
        import_nuscenes(root, "scene-9", use_gt_as_estimate=True)
    f = root / exp["lidar"][1]["filename"]  # the sweep
    f.write_bytes(f.read_bytes()[:-4])
    with pytest.raises(FactError, match="multiple of 20") as err:
        import_nuscenes(root, exp["scene"], use_gt_as_estimate=True)
    assert str(f) in str(err.value)
    (root / "v1.0-mini" / "ego_pose.json").write_text('[\n{"token": \n')
    with pytest.raises(FactError, match="bad JSON") as err:
        import_nuscenes(root, exp["scene"], use_gt_as_estimate=True)
    assert "ego_pose.json:3:" in str(err.value)
    (root / "v1.0-mini" / "ego_pose.json").unlink()
    with pytest.raises(FactError, match="ego_pose.json not found"):
        import_nuscenes(root, exp["scene"], use_gt_as_estimate=True)
