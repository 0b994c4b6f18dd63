"""Export: voxel map merged in float64, files read back exactly, atomic replacement."""

import numpy as np
import pytest

import fact.io.export as export
from fact.errors import FactError
from fact.geometry import from_xyz_rpy
from fact.io.export import export_scene, merged_map
from fact.io.g2o import read_g2o
from fact.io.kitti_poses import read_kitti_poses
from fact.io.pointcloud import read_pcd, read_ply
from fact.io.scene import Scan, Scene, odometry_edges
from fact.io.tum import read_tum
from fact.sensors import HDL32E

FAR = np.array([12345.0, -6789.0, 10.0])  # far from the origin: float32 world coordinates would lose mm


def _scene(seed=0, n=4) -> Scene:
    rng = np.random.default_rng(seed)
    scans = [
        Scan(rng.uniform(-5, 5, (400, 3)).astype(np.float32), rng.random(400).astype(np.float32)) for _ in range(n)
    ]
    poses = np.stack([from_xyz_rpy(*(FAR + [i, 0.5 * i, 0]), 0.0, 0.0, 0.3 * i) for i in range(n)])
    return Scene(scans, poses, odometry_edges(poses), HDL32E, None, "exp", np.arange(n) * 0.05 + 7.0)


def test_voxel_centroids_by_hand():
    pts = np.float32([[0.0625, 0.0625, 0.0625], [0.1875, 0.125, 0.0625], [0.3125, 0.0, 0.0]])  # exact in binary
    T1 = from_xyz_rpy(*FAR, 0, 0, 0)
    scene = Scene([Scan(pts, np.float32([1, 3, 5])), Scan(pts[:1], None)], np.stack([np.eye(4), T1]), [], HDL32E)
    p, i = merged_map(scene, 0.25)
    assert p.dtype == np.float64 and i.dtype == np.float32
    got = {(*p[k], i[k]) for k in range(len(p))}
    assert got == {(0.125, 0.09375, 0.0625, 2.0), (0.3125, 0.0, 0.0, 5.0), (*(FAR + 0.0625), 0.0)}


def test_no_voxel_keeps_all_points_and_poses_override():
    scene = _scene()
    p, i = merged_map(scene, 0.0)
    assert len(p) == 4 * 400 and np.array_equal(i, np.concatenate([s.intensity for s in scene.scans]))
    p2, _ = merged_map(scene, 0.0, poses=np.stack([np.eye(4)] * 4))
    assert np.array_equal(p2, np.concatenate([s.points for s in scene.scans]).astype(np.float64))
    with pytest.raises(FactError, match="3 poses for 4 scans"):
        merged_map(scene, 0.1, poses=scene.poses[:3])


def test_folding_gives_the_same_map(monkeypatch):
    scene = _scene()
    p, i = merged_map(scene, 0.5)
    monkeypatch.setattr(export, "FOLD_ROWS", 10)
    p2, i2 = merged_map(scene, 0.5)
    np.testing.assert_allclose(p2, p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(i2, i, rtol=0, atol=1e-6)


def test_export_reads_back_exactly(tmp_path):
    scene = _scene()
    files = export_scene(scene, tmp_path / "out", voxel_m=0.25)
    assert sorted(f.name for f in (tmp_path / "out").iterdir()) == sorted(export.EXPORT_FILES.values())
    p, i = merged_map(scene, 0.25)
    ply = read_ply(files["ply"])
    assert np.array_equal(ply.points, p) and np.array_equal(ply.intensity, i)
    pcd = read_pcd(files["pcd"])
    assert np.array_equal(pcd.points, p.astype(np.float32)) and np.array_equal(pcd.intensity, i)
    assert np.array_equal(read_kitti_poses(files["kitti"]), scene.poses)
    t, poses = read_tum(files["tum"])
    assert np.array_equal(t, scene.timestamps)
    np.testing.assert_allclose(poses, scene.poses, rtol=0, atol=1e-11)
    g = read_g2o(files["g2o"])
    assert [(a, b) for a, b, _, _ in g.edges] == [(e.target, e.source) for e in scene.edges]
    np.testing.assert_allclose(np.stack([g.vertices[k] for k in range(4)]), scene.poses, atol=1e-11)


def test_colors_ascii_and_subset(tmp_path):
    scene = _scene()
    n = len(merged_map(scene, 1.0)[0])
    colors = np.random.default_rng(1).integers(0, 256, (n, 3)).astype(np.uint8)
    files = export_scene(scene, tmp_path, 1.0, ["ply"], colors=colors, binary=False)
    assert list(files) == ["ply"] and np.array_equal(read_ply(files["ply"]).colors, colors)
    with pytest.raises(FactError, match="unknown export format 'las'"):
        export_scene(scene, tmp_path, 1.0, ["ply", "las"])


def test_failed_export_leaves_old_files(tmp_path, monkeypatch):
    scene = _scene()
    export_scene(scene, tmp_path, 1.0, ["kitti", "tum"])
    before = {f.name: f.read_bytes() for f in tmp_path.iterdir()}

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(export, "write_tum", boom)
    with pytest.raises(OSError, match="disk full"):
        export_scene(scene, tmp_path, 1.0, ["kitti", "tum"], poses=np.stack([np.eye(4)] * 4))
    assert {f.name: f.read_bytes() for f in tmp_path.iterdir()} == before


def test_empty_scene_is_refused():
    scene = Scene([Scan(np.zeros((0, 3), np.float32))] * 2, np.stack([np.eye(4)] * 2), [], HDL32E)
    with pytest.raises(FactError, match="no points"):
        merged_map(scene, 0.1)
