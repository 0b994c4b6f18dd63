"""Folder import: natural scan order across formats, KITTI and TUM poses, count checks."""

import numpy as np
import pytest

from fact.errors import FactError
from fact.geometry import from_xyz_rpy
from fact.io.assemble import frame_indices, natural_key
from fact.io.folder import import_folder
from fact.io.kitti_poses import write_kitti_poses
from fact.io.pointcloud import write_points
from fact.io.tum import write_tum

NAMES = ["scan1.ply", "scan2.pcd", "scan10.bin", "scan3.PLY"]  # natural order: 1, 2, 3, 10


@pytest.fixture
def folder(tmp_path):
    rng = np.random.default_rng(0)
    scans = tmp_path / "scans"
    scans.mkdir()
    clouds = {}
    for name in NAMES:
        pts = rng.uniform(-20, 20, (100, 3)).astype(np.float32)
        inten = rng.random(100).astype(np.float32)
        write_points(scans / name, pts, inten)
        clouds[name] = (pts, inten)
    (scans / "notes.txt").write_text("not a scan")
    poses = np.stack([from_xyz_rpy(i, 0, 0, 0, 0, 0.1 * i) for i in range(4)])
    return tmp_path, clouds, poses


def test_natural_order_and_kitti_poses(folder):
    root, clouds, poses = folder
    write_kitti_poses(root / "poses.txt", poses)
    scene = import_folder(root / "scans", root / "poses.txt", "kitti")
    order = ["scan1.ply", "scan2.pcd", "scan3.PLY", "scan10.bin"]
    assert scene.meta["files"] == order and scene.sensor.name == "hdl32" and scene.timestamps is None
    for scan, name in zip(scene.scans, order, strict=True):
        assert np.array_equal(scan.points, clouds[name][0]) and np.array_equal(scan.intensity, clouds[name][1])
    assert np.array_equal(scene.poses, poses) and len(scene.edges) == 3 and scene.gt_poses is None


def test_tum_poses_keep_timestamps(folder):
    root, _, poses = folder
    stamps = np.array([10.0, 10.1, 10.2, 10.3000001])
    write_tum(root / "poses.tum", stamps, poses)
    scene = import_folder(root / "scans", root / "poses.tum", "tum", sensor="hdl64")
    assert np.array_equal(scene.timestamps, stamps) and scene.sensor.name == "hdl64"
    np.testing.assert_allclose(scene.poses, poses, atol=1e-14)


def test_errors(folder, tmp_path):
    root, _, poses = folder
    write_kitti_poses(root / "three.txt", poses[:3])
    with pytest.raises(FactError, match="3 poses for 4 scans") as err:
        import_folder(root / "scans", root / "three.txt")
    assert str(root / "three.txt") in str(err.value)
    with pytest.raises(FactError, match="unknown pose format"):
        import_folder(root / "scans", root / "three.txt", "euroc")
    with pytest.raises(FactError, match="scan folder not found"):
        import_folder(root / "nope", root / "three.txt")
    (root / "empty").mkdir()
    with pytest.raises(FactError, match="no scans"):
        import_folder(root / "empty", root / "three.txt")
    write_kitti_poses(root / "poses.txt", poses)
    (root / "scans" / "scan10.bin").write_bytes(b"\0" * 10)
    with pytest.raises(FactError, match="multiple of 16") as err:
        import_folder(root / "scans", root / "poses.txt")
    assert "scan10.bin" in str(err.value)


def test_helpers():
    assert sorted(["a10", "a2", "B1"], key=natural_key) == ["a2", "a10", "B1"]
    assert list(frame_indices(10, 2, 8, 3)) == [2, 5, 8] and list(frame_indices(3)) == [0, 1, 2]
    assert list(frame_indices(10, 7, 20)) == [7, 8, 9] and list(frame_indices(10, 0, 1)) == [0, 1]
    for args in [(10, 0, None, 0), (10, 5, 4, 1), (10, 5, 5, 1), (10, 9, None, 1), (10, -1, None, 1)]:
        with pytest.raises(FactError, match="frame selection"):
            frame_indices(*args)


def _graph(path, ids, pairs, rng):
    from fact.io.g2o import G2OGraph, write_g2o

    edges = []
    for a, b in pairs:
        A = rng.normal(size=(6, 6))
        edges.append((a, b, from_xyz_rpy(*rng.normal(size=6) * 0.3), A @ A.T + np.eye(6)))
    write_g2o(path, G2OGraph({k: np.eye(4) for k in ids}, edges))
    return edges


def test_pose_graph_gives_the_edges_and_their_kinds(folder, tmp_path):
    from fact.io.scene import load_scene, save_scene

    root, _, poses = folder
    write_kitti_poses(root / "poses.txt", poses)
    rng = np.random.default_rng(1)
    written = _graph(root / "graph.g2o", [1, 2, 3, 4], [(1, 2), (2, 3), (3, 4), (1, 4)], rng)  # ids from 1
    scene = import_folder(root / "scans", root / "poses.txt", graph_path=root / "graph.g2o")
    assert [(e.target, e.source, e.kind) for e in scene.edges] == [
        (0, 1, "odometry"), (1, 2, "odometry"), (2, 3, "odometry"), (0, 3, "loop")]  # fmt: skip
    for e, (_, _, T, info) in zip(scene.edges, written, strict=True):
        np.testing.assert_allclose(e.T, T, atol=1e-9)  # the measured edge, not the poses' relative
        np.testing.assert_allclose(e.information, info, atol=1e-9)
    assert np.array_equal(scene.poses, poses)  # poses still from the trajectory
    back = load_scene(save_scene(scene, tmp_path / "scene"))
    assert [(e.target, e.source, e.kind) for e in back.edges] == [(e.target, e.source, e.kind) for e in scene.edges]


def test_pose_graph_over_a_selection():
    import tempfile
    from pathlib import Path

    from fact.io.assemble import graph_edges

    rng = np.random.default_rng(2)
    with tempfile.TemporaryDirectory() as d:
        g = Path(d) / "g.g2o"
        _graph(g, range(6), [(0, 2), (2, 4), (1, 2), (0, 4)], rng)
        sel = range(0, 6, 2)  # scans 0, 2, 4 of 6: edges among them, re-indexed; 1-2 dropped
        assert [(e.target, e.source, e.kind) for e in graph_edges(g, 6, sel)] == [
            (0, 1, "odometry"), (1, 2, "odometry"), (0, 2, "loop")]  # fmt: skip
        _graph(g, range(3), [(0, 1), (1, 2)], rng)  # a graph of the selected scans only
        assert len(graph_edges(g, 6, sel)) == 2
        with pytest.raises(FactError, match=r"3 graph vertices for 5 scans \(4 selected\)"):
            graph_edges(g, 5, range(4))


def test_pose_graph_errors(folder):
    root, _, poses = folder
    write_kitti_poses(root / "poses.txt", poses)
    rng = np.random.default_rng(3)
    cases = [
        ([0, 1, 2], [(0, 1)], "3 graph vertices for 4 scans"),
        ([0, 1, 2, 4], [(0, 1)], "not consecutive"),
        ([0, 1, 2, 3], [(0, 7)], "edge 0-7 names a vertex"),
        ([0, 1, 2, 3], [], "no graph edges"),
        ([0, 1, 2, 3], [(1, 1)], "joins a vertex to itself"),
        ([0, 1, 2, 3], [(0, 1), (1, 2), (1, 0)], "more than one edge between scans 0 and 1"),
    ]
    for ids, pairs, words in cases:
        _graph(root / "graph.g2o", ids, pairs, rng)
        with pytest.raises(FactError, match=words) as err:
            import_folder(root / "scans", root / "poses.txt", graph_path=root / "graph.g2o")
        assert "graph.g2o" in str(err.value)
    with pytest.raises(FactError, match="not found"):
        import_folder(root / "scans", root / "poses.txt", graph_path=root / "missing.g2o")
