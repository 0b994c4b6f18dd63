"""KITTI odometry layout: exact round trip through a non-identity Tr, frame selection, errors."""

import numpy as np
import pytest

from fact.errors import FactError
from fact.geometry import from_xyz_rpy, random_perturbation
from fact.io.kitti import import_kitti, read_calib_tr, write_kitti_sequence
from fact.io.kitti_poses import write_kitti_poses
from fact.io.scene import Scan, Scene, odometry_edges
from fact.sensors import HDL64E

# the velodyne->cam0 transform of KITTI sequences 00-02 (rounded): a 90-degree axis swap plus an offset
TR = np.array(
    [[4.27e-04, -0.9999672, -0.00808449, -0.01198459],
     [-0.00721062, 0.008081198, -0.9999413, -0.05403985],
     [0.9999739, 0.0004859485, -0.007206933, -0.2921968],
     [0, 0, 0, 1]]
)  # fmt: skip
TR[:3, :3] = np.linalg.svd(TR[:3, :3])[0] @ np.linalg.svd(TR[:3, :3])[2]  # exactly orthonormal


def _scene(n=6, seed=0) -> Scene:
    rng = np.random.default_rng(seed)
    sizes = rng.integers(50, 200, n)
    scans = [Scan(rng.uniform(-50, 50, (m, 3)).astype(np.float32), rng.random(m).astype(np.float32)) for m in sizes]
    gt = np.stack([from_xyz_rpy(3.0 * i, 0.2 * i, 0.01 * i, 0.01, -0.02, 0.1 * i) for i in range(n)])
    gt = gt @ np.stack([random_perturbation(0.05, 0.3, rng) for _ in range(n)])
    return Scene(scans, gt.copy(), odometry_edges(gt), HDL64E, gt, "s", np.arange(n) * 0.1037 + 0.5)


@pytest.fixture
def kitti(tmp_path):
    scene = _scene()
    write_kitti_sequence(scene, tmp_path, 7, TR)
    return tmp_path, scene


def test_round_trip_through_tr(kitti):
    root, scene = kitti
    assert not np.allclose(TR, np.eye(4))
    back = import_kitti(root, "07", poses_path=root / "poses" / "07.txt")
    assert len(back) == len(scene) and back.name == "kitti-07" and back.sensor == HDL64E
    np.testing.assert_allclose(back.gt_poses, scene.gt_poses, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.poses, scene.poses, rtol=0, atol=1e-12)
    assert np.array_equal(back.timestamps, scene.timestamps)
    for a, b in zip(scene.scans, back.scans, strict=True):
        assert np.array_equal(a.points, b.points) and np.array_equal(a.intensity, b.intensity)
    assert [(e.target, e.source) for e in back.edges] == [(i, i + 1) for i in range(len(scene) - 1)]
    assert np.array_equal(read_calib_tr(root / "sequences" / "07" / "calib.txt"), TR)


def test_conversion_is_inv_tr_p_tr(kitti):
    root, scene = kitti
    P = from_xyz_rpy(1.0, 2.0, 3.0, 0.1, 0.2, 0.3)
    write_kitti_poses(root / "est.txt", np.stack([P] * len(scene)))
    back = import_kitti(root, 7, poses_path=root / "est.txt")
    np.testing.assert_allclose(back.poses[0], np.linalg.inv(TR) @ P @ TR, rtol=0, atol=1e-14)


def test_frame_selection_and_odometry(kitti):
    root, scene = kitti
    seen = []

    def odometry(scans, sensor):
        seen.append((len(scans), sensor.name))
        poses = np.stack([np.eye(4)] * len(scans))
        return poses, odometry_edges(poses)

    back = import_kitti(root, "07", first=1, last=5, step=2, odometry=odometry, sensor="hdl32")
    assert seen == [(3, "hdl32")] and len(back) == 3
    np.testing.assert_allclose(back.gt_poses, scene.gt_poses[[1, 3, 5]], atol=1e-12)
    assert np.array_equal(back.timestamps, scene.timestamps[[1, 3, 5]])
    assert np.array_equal(back.scans[2].points, scene.scans[5].points)
    # an estimated-poses file may also cover just the selection
    write_kitti_poses(root / "sel.txt", np.stack([np.eye(4)] * 3))
    assert len(import_kitti(root, "07", root / "sel.txt", first=1, last=5, step=2)) == 3


def _fails(words, path, line=None, **kw):
    with pytest.raises(FactError, match=words) as err:
        import_kitti(**kw)
    assert (f"{path}:{line}:" if line else f"{path}") in str(err.value)


def test_errors(kitti):
    root, scene = kitti
    seq = root / "sequences" / "07"
    gt = root / "poses" / "07.txt"
    _fails("needs estimated poses", seq, root=root, sequence="07")
    _fails("no sequence '03'", root / "sequences", root=root, sequence=3, odometry=lambda s, m: None)
    bad = gt.read_text().splitlines()
    (root / "short.txt").write_text("\n".join(bad[:-1]) + "\n")
    _fails("5 poses for 6 scans", root / "short.txt", root=root, sequence="07", poses_path=root / "short.txt")
    (root / "cols.txt").write_text("\n".join(bad[:2] + [bad[2] + " 1.0"] + bad[3:]) + "\n")
    _fails("expected 12 values", root / "cols.txt", 3, root=root, sequence="07", poses_path=root / "cols.txt")
    times = (seq / "times.txt").read_text()
    (seq / "times.txt").write_text(times + "9.9\n")
    _fails("7 timestamps for 6 scans", seq / "times.txt", root=root, sequence="07", poses_path=gt)
    (seq / "times.txt").write_text(times)
    calib = (seq / "calib.txt").read_text()
    (seq / "calib.txt").write_text(calib.replace("Tr: ", "Tr: 1.0 "))
    _fails("Tr needs 12 values", seq / "calib.txt", 5, root=root, sequence="07", poses_path=gt)
    (seq / "calib.txt").write_text(calib.replace("Tr: ", "Tr: x"))
    _fails("numbers", seq / "calib.txt", 5, root=root, sequence="07", poses_path=gt)
    (seq / "calib.txt").write_text(calib.replace("Tr:", "Tz:"))
    _fails("no 'Tr:' line", seq / "calib.txt", root=root, sequence="07", poses_path=gt)
    (seq / "calib.txt").unlink()
    _fails("calibration file not found", seq / "calib.txt", root=root, sequence="07", poses_path=gt)
    (seq / "calib.txt").write_text(calib)
    scan = seq / "velodyne" / "000002.bin"
    scan.write_bytes(scan.read_bytes() + b"\0" * 4)
    _fails("multiple of 16", scan, root=root, sequence="07", poses_path=gt)
    _fails("not a KITTI odometry root", root / "poses", root=root / "poses", sequence="07")


def test_pose_graph_over_a_frame_selection(kitti):
    from fact.io.g2o import G2OGraph, write_g2o

    root, scene = kitti
    pairs = [(0, 2), (2, 4), (3, 4), (0, 4)]
    write_g2o(root / "g.g2o", G2OGraph({k: np.eye(4) for k in range(6)},
                                       [(a, b, from_xyz_rpy(a, b, 0, 0, 0, 0), np.eye(6)) for a, b in pairs]))  # fmt: skip
    back = import_kitti(root, "07", poses_path=root / "poses" / "07.txt", step=2, graph_path=root / "g.g2o")
    assert [(e.target, e.source, e.kind) for e in back.edges] == [
        (0, 1, "odometry"),
        (1, 2, "odometry"),
        (0, 2, "loop"),
    ]
    np.testing.assert_allclose(back.edges[2].T, from_xyz_rpy(0, 4, 0, 0, 0, 0), atol=1e-9)


def test_poses_file_rotations_are_checked_and_made_exact(tmp_path):
    from fact.geometry import rotation_deviation
    from fact.io.kitti_poses import read_kitti_poses

    T = from_xyz_rpy(1.0, 2.0, 0.5, 0.02, -0.01, 0.7)
    printed = " ".join(f"{v:.6f}" for v in T[:3].reshape(-1))  # 6 decimals: off a rotation by ~1e-6
    path = tmp_path / "poses.txt"
    path.write_text(printed + "\n")
    P = read_kitti_poses(path)[0]
    assert rotation_deviation(P[:3, :3]) < 1e-12 and np.abs(P - T).max() < 2e-6
    exact = " ".join(repr(float(v)) for v in T[:3].reshape(-1))  # full precision reads back unchanged
    path.write_text(exact + "\n")
    assert np.array_equal(read_kitti_poses(path)[0], T)
    skewed = T.copy()
    skewed[0, 1] += 0.01
    path.write_text(printed + "\n" + " ".join(repr(float(v)) for v in skewed[:3].reshape(-1)) + "\n")
    with pytest.raises(FactError, match=r"poses.txt:2: .*not a rotation"):
        read_kitti_poses(path)
    path.write_text(printed + "\n\n" + "nan " + printed.split(" ", 1)[1] + "\n")  # line 3 (2 is blank)
    with pytest.raises(FactError, match=r"poses.txt:3: values must be finite"):
        read_kitti_poses(path)
    mirrored = np.diag([1.0, 1.0, -1.0, 1.0])
    path.write_text(" ".join(repr(float(v)) for v in mirrored[:3].reshape(-1)) + "\n")
    with pytest.raises(FactError, match="not a rotation"):
        read_kitti_poses(path)
