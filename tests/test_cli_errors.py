"""Bad input to the `fact` command: one line naming the file, exit code 2, no traceback, no output folder."""

import numpy as np
import pytest

from fact.cli import app
from fact.cliutil import run_app
from fact.geometry import from_xyz_rpy
from fact.io.kitti import write_kitti_sequence
from fact.io.kitti_poses import write_kitti_poses
from fact.io.pointbin import write_bin
from fact.io.scene import Scan, Scene, odometry_edges
from fact.sensors import HDL64E


def _fail(argv, capsys, out, *needles):
    code = run_app(app, "fact", [str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in err, err
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]  # no temp folder left
    return err


@pytest.fixture
def scans_dir(tmp_path):
    d = tmp_path / "scans"
    d.mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        write_bin(d / f"{i:06d}.bin", rng.normal(size=(50, 3)).astype(np.float32) * 10)
    write_kitti_poses(tmp_path / "poses.txt", np.stack([from_xyz_rpy(i, 0, 0, 0, 0, 0) for i in range(3)]))
    return d


def _folder_argv(tmp_path, scans_dir, poses=None):
    return ["import", "folder", scans_dir, "--poses", poses or tmp_path / "poses.txt", "--out", tmp_path / "out"]


def test_good_folder_import(tmp_path, scans_dir, capsys):
    assert run_app(app, "fact", [str(a) for a in _folder_argv(tmp_path, scans_dir)]) == 0
    assert (tmp_path / "out" / "scene.yaml").is_file()


def test_bin_size_not_multiple_of_16(tmp_path, scans_dir, capsys):
    (scans_dir / "000001.bin").write_bytes(b"\0" * 20)
    _fail(_folder_argv(tmp_path, scans_dir), capsys, tmp_path / "out", "000001.bin", "multiple of 16")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_or_inf_points(tmp_path, scans_dir, capsys, bad):
    pts = np.ones((10, 3), np.float32)
    pts[4, 2] = bad
    write_bin(scans_dir / "000002.bin", pts)
    _fail(_folder_argv(tmp_path, scans_dir), capsys, tmp_path / "out", "000002.bin", "NaN or inf")


def test_empty_scan(tmp_path, scans_dir, capsys):
    (scans_dir / "000000.bin").write_bytes(b"")
    _fail(_folder_argv(tmp_path, scans_dir), capsys, tmp_path / "out", "000000.bin", "no points")


def test_poses_wrong_value_count(tmp_path, scans_dir, capsys):
    p = tmp_path / "bad.txt"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n1 0 0 0 0 1 0 0 0 0 1 0\n")
    _fail(_folder_argv(tmp_path, scans_dir, p), capsys, tmp_path / "out", "bad.txt:2:", "12 values")


def test_poses_wrong_line_count(tmp_path, scans_dir, capsys):
    p = tmp_path / "short.txt"
    write_kitti_poses(p, np.stack([np.eye(4)] * 2))
    _fail(_folder_argv(tmp_path, scans_dir, p), capsys, tmp_path / "out", "short.txt", "2 poses", "3 scans")


def test_unknown_pose_format(tmp_path, scans_dir, capsys):
    argv = _folder_argv(tmp_path, scans_dir) + ["--pose-format", "euroc"]
    _fail(argv, capsys, tmp_path / "out", "euroc")


def test_unknown_scan_format(tmp_path, scans_dir, capsys):
    for f in scans_dir.iterdir():
        f.rename(f.with_suffix(".xyz"))
    _fail(_folder_argv(tmp_path, scans_dir), capsys, tmp_path / "out", "scans", "no scans (.ply")


@pytest.fixture
def kitti_root(tmp_path):
    rng = np.random.default_rng(1)
    gt = np.stack([from_xyz_rpy(i, 0, 0, 0, 0, 0.05 * i) for i in range(3)])
    scans = [Scan(rng.normal(size=(40, 3)).astype(np.float32) * 10) for _ in range(3)]
    write_kitti_sequence(Scene(scans, gt, odometry_edges(gt), HDL64E, gt), tmp_path / "kitti", "00", np.eye(4))
    return tmp_path / "kitti"


def _kitti_argv(root):
    return [
        "import",
        "kitti",
        root,
        "--sequence",
        "00",
        "--poses",
        root / "poses" / "00.txt",
        "--out",
        root.parent / "out",
    ]


def test_good_kitti_import(kitti_root, capsys):
    assert run_app(app, "fact", [str(a) for a in _kitti_argv(kitti_root)]) == 0


def test_missing_calib(kitti_root, capsys):
    (kitti_root / "sequences" / "00" / "calib.txt").unlink()
    _fail(_kitti_argv(kitti_root), capsys, kitti_root.parent / "out", "calib.txt")


def test_malformed_tr_line(kitti_root, capsys):
    calib = kitti_root / "sequences" / "00" / "calib.txt"
    lines = calib.read_text().splitlines()
    lines = [("Tr: 1 0 0 0 0 1 0 0 0 0 1" if ln.startswith("Tr") else ln) for ln in lines]
    calib.write_text("\n".join(lines) + "\n")
    err = _fail(_kitti_argv(kitti_root), capsys, kitti_root.parent / "out", "calib.txt:")
    assert "Tr" in err


def test_unreadable_scene_folder(tmp_path, capsys):
    (tmp_path / "notascene").mkdir()
    _fail(["export", tmp_path / "notascene", "--out", tmp_path / "out"], capsys, tmp_path / "out", "scene.yaml")


@pytest.mark.parametrize(
    "option, value, needle",
    [("--gaps", "1,x", "--gaps wants positive integers"), ("--gaps", "0,2", "--gaps wants positive integers"),
     ("--spacing", "1.5", "--spacing wants LO,HI"), ("--spacing", "a,b", "--spacing wants LO,HI"),
     ("--spacing", "3,1", "0 < LO <= HI")],
)  # fmt: skip
def test_dataset_build_number_lists(tmp_path, capsys, option, value, needle):
    out = tmp_path / "shards"
    _fail(["dataset", "build", "--out", out, option, value], capsys, out, needle)
