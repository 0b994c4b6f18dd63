"""The real HDL-32E pair (scenes/real/hdl32_pair): its file quirks, `fact classify` and `fact probe` on it.

Known answers on real scans: at the trusted transform the pair is called well aligned (I0 or I1: the
transform itself is a registration, good to about a centimetre), and a metre of injected error is I4.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fact.errors import FactError
from fact.geometry import from_xyz_rpy
from fact.io.pointcloud import read_cloud, read_scan
from fact.io.transform import read_transform

PAIR = Path(__file__).resolve().parents[1] / "scenes" / "real" / "hdl32_pair"
TARGET, SOURCE, T_FILE = PAIR / "target.ply", PAIR / "source.ply", PAIR / "T_target_source.txt"


def fact(*args) -> subprocess.CompletedProcess:
    """The CLI in its own process: a crash in native code fails the test instead of the whole run."""
    return subprocess.run(
        [sys.executable, "-c", "from fact.cli import main; main()", *map(str, args)], capture_output=True, text=True
    )


def test_the_real_ply_reads_with_its_quirks():
    cloud = read_cloud(SOURCE)  # CloudCompare binary PLY: float xyz and a 'scalar_intensity' property
    assert cloud.points.shape == (69792, 3) and cloud.intensity is not None
    r = np.linalg.norm(cloud.points, axis=1)
    assert 4000 < int((r == 0).sum()) < 6000  # no-return markers at the sensor origin ...
    assert len(read_scan(SOURCE).points) == int((r > 0).sum())  # ... which a scan leaves out
    T = read_transform(T_FILE)
    assert np.abs(T[:3, 3] - [0.4889, 0.1212, -0.0253]).max() < 1e-3


def test_classify_the_real_pair(tmp_path):
    good = fact("classify", TARGET, SOURCE, "--transform", T_FILE, "--sensor", "hdl32")
    assert good.returncode == 0, good.stderr[-2000:]
    assert int(good.stdout.split()[1]) <= 1, good.stdout
    bad_T = read_transform(T_FILE) @ from_xyz_rpy(0.8, -0.6, 0.1, 0, 0, 0.02)
    np.savetxt(tmp_path / "bad.txt", bad_T)
    bad = fact("classify", TARGET, SOURCE, "--transform", tmp_path / "bad.txt", "--sensor", "hdl32")
    assert bad.returncode == 0, bad.stderr[-2000:]
    assert int(bad.stdout.split()[1]) == 4, bad.stdout


def test_probe_injects_one_error_of_each_class(tmp_path):
    done = fact("probe", TARGET, SOURCE, "--transform", T_FILE, "--per-class", 1, "--out", tmp_path / "p")
    assert done.returncode == 0, done.stderr[-2000:]
    doc = json.loads((tmp_path / "p" / "probe.json").read_text())
    assert [r["true_class"] for r in doc["pairs"]] == [0, 1, 2, 3, 4]
    T = read_transform(T_FILE)
    src = read_cloud(SOURCE).points.astype(np.float64)
    src = src[np.linalg.norm(src, axis=1) > 0]
    for r in doc["pairs"]:  # the recorded estimate has the recorded error
        T_est = np.array(r["T_target_source"])
        eps = np.linalg.norm(src @ (T - T_est)[:3, :3].T + (T - T_est)[:3, 3], axis=1).mean()
        assert eps == pytest.approx(r["epsilon_m"], rel=1e-9)
    assert doc["pairs"][-1]["predicted_class"] == 4 and doc["metrics"]["n"] == 5
    assert (tmp_path / "p" / "confusion.png").stat().st_size > 1000


@pytest.mark.parametrize(
    "text, match",
    [
        ("1 0 0 0\n0 1 0 0\n0 0 1 0\n", None),
        ("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1", None),
        ("1 0 0 0 0 1 0 0 0 0 1", "12 or 16"),
        ("1 0 0 0\n0 1 0 0\n0 0 1 nan\n", "finite"),
        ("2 0 0 0\n0 1 0 0\n0 0 1 0\n", "not a rotation"),
        ("-1 0 0 0\n0 1 0 0\n0 0 1 0\n", "not a rotation"),
        ("1 0 0 0\n0 1 0 0\n0 0 1 0\n1 0 0 1\n", "last row"),
        ("one two", "cannot read"),
    ],
)
def test_read_transform(tmp_path, text, match):
    path = tmp_path / "T.txt"
    path.write_text(text)
    if match is None:
        np.testing.assert_array_equal(read_transform(path), np.eye(4))
    else:
        with pytest.raises(FactError, match=match):
            read_transform(path)


def test_reregister_reaches_the_reference_on_the_real_pair():
    """From a 0.36 m / 1.7 degree offset; the 0.25 m voxel stage alone stopped 4.8 cm from the reference."""
    from fact.mapping.registration import crop_range, reregister
    from fact.sensors import get_sensor

    sensor = get_sensor("hdl32")
    tgt, src = (crop_range(read_scan(p).points, sensor) for p in (TARGET, SOURCE))
    T = read_transform(T_FILE)
    res = reregister(src, tgt, T @ from_xyz_rpy(0.3, -0.2, 0.0, 0.0, 0.0, 0.03), coarse=True)
    D = T - res.T
    eps = np.linalg.norm(src.astype(np.float64) @ D[:3, :3].T + D[:3, 3], axis=1).mean()
    assert eps < 0.025 and res.fitness > 0.8


def test_registration_drift_on_the_real_pair_is_nil_at_the_reference_and_the_offset_off_it():
    """The registration-drift evidence (fact.mapping.evidence) raises no false alarm on a good real pair."""
    from fact.mapping.evidence import registration_drift
    from fact.mapping.registration import crop_range
    from fact.sensors import get_sensor

    sensor = get_sensor("hdl32")
    tgt, src = (crop_range(read_scan(p).points, sensor) for p in (TARGET, SOURCE))
    T = read_transform(T_FILE)
    assert registration_drift(src, tgt, T) < 0.02
    assert registration_drift(src, tgt, T @ from_xyz_rpy(0.4, 0.0, 0.0, 0.0, 0.0, 0.0)) == pytest.approx(0.4, abs=0.03)


def test_probe_refuses_nothing_to_inject():
    from fact.eval.probe import probe_pair
    from fact.sensors import get_sensor

    pts = np.zeros((10, 3))
    with pytest.raises(FactError, match="per_class"):
        probe_pair(pts, pts, np.eye(4), get_sensor("hdl32"), predictor=None, per_class=0)
    with pytest.raises(FactError, match="no returns"):
        probe_pair(pts, pts, np.eye(4), get_sensor("hdl32"), predictor=None)
