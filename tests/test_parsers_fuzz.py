"""Every parser, fed junk or a valid file mutated (cut, bytes flipped, junk inserted, numbers made NaN, inf, huge or
negative, JSON/YAML values replaced): a valid result or FactError in one line naming the file. Never another
exception, never a hang, never a large allocation for a count the file cannot hold."""

from __future__ import annotations

import io
import json
import shutil
import tempfile
from functools import cache
from pathlib import Path

import numpy as np
import torch
import yaml
from fuzzing import (
    FUZZ,
    PEAK_BYTES,
    SCALE,
    as_json,
    as_yaml,
    edited,
    finite,
    fuzz_file,
    mutated,
    outcome,
    poses_ok,
    variants,
    write_file,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from nuscenes_fixture import write_nuscenes_tables

from fact.geometry import CLASS_BOUNDS_M, from_rotvec_translation
from fact.io.g2o import G2OGraph, read_g2o, write_g2o
from fact.io.kitti import read_calib_tr, read_times
from fact.io.kitti_poses import read_kitti_poses, write_kitti_poses
from fact.io.lzf import lzf_decompress
from fact.io.nuscenes import import_nuscenes
from fact.io.pointbin import read_bin, read_nuscenes_bin, write_bin, write_nuscenes_bin
from fact.io.pointcloud import read_scan, write_pcd, write_ply
from fact.io.scene import Edge, Scan, Scene, load_scene, odometry_edges, save_scene
from fact.io.speeds import read_speeds
from fact.io.tum import read_tum, write_tum
from fact.learn.model import ModelConfig, build_model
from fact.learn.weights import load_model, save_model
from fact.sensors import HDL32E, SensorModel, read_sensor_file
from fact.sim.recipe import Recipe, load_recipe
from factviz.journal import ACTIONS, Entry, Journal
from factviz.review import read_predictions

ROOT = Path(__file__).resolve().parent.parent

# ---------------------------------------------------------------- valid files to start from

TMP = tempfile.TemporaryDirectory(prefix="fuzz-")  # the valid folders copied by the tests; removed at exit
RNG = np.random.default_rng(7)
POINTS = RNG.uniform(-20, 20, (12, 3)).astype(np.float32)
INTENSITY = RNG.uniform(0, 1, 12).astype(np.float32)
POSES = np.stack([from_rotvec_translation(RNG.normal(scale=0.3, size=6)) for _ in range(3)])


def _written(name: str, write) -> bytes:
    with tempfile.TemporaryDirectory() as d:
        write(Path(d) / name)
        return (Path(d) / name).read_bytes()


@cache
def cloud_files() -> dict[str, bytes]:
    """PLY and PCD files in every mode, with intensity, colours and a time field."""
    times = np.linspace(0, 0.1, len(POINTS))
    colors = RNG.integers(0, 255, (len(POINTS), 3))
    files = {}
    for binary in (True, False):
        for ext, write in (("ply", write_ply), ("pcd", write_pcd)):
            files[f"{binary}.{ext}"] = _written(
                f"c.{ext}",
                lambda p, w=write, b=binary: w(p, POINTS, INTENSITY, colors, binary=b, fields={"time": times}),
            )
    files["big.ply"] = files["True.ply"].replace(b"binary_little_endian", b"binary_big_endian")
    raw = b"".join(np.ascontiguousarray(c, "<f4").tobytes() for c in (*POINTS.T, INTENSITY))
    packed = b"".join(bytes([len(c) - 1]) + c for c in (raw[k : k + 32] for k in range(0, len(raw), 32)))
    n = len(POINTS)
    head = (f"VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH {n}\n"
            f"HEIGHT 1\nPOINTS {n}\nDATA binary_compressed\n").encode()  # fmt: skip
    files["lzf.pcd"] = head + np.array([len(packed), len(raw)], "<u4").tobytes() + packed
    return files


def small_scene() -> Scene:
    scans = [Scan(POINTS + k, INTENSITY) for k in range(3)]
    edges = [*odometry_edges(POSES), Edge(0, 2, np.linalg.inv(POSES[0]) @ POSES[2], "loop")]
    return Scene(scans, POSES, edges, HDL32E, POSES.copy(), "s", np.array([0.0, 0.1, 0.2]), {"k": 1},
                 np.array([1.0, 2.0, 3.0]))  # fmt: skip


@cache
def scene_folder() -> Path:
    root = Path(TMP.name) / "scene"
    save_scene(small_scene(), root)
    return root


# ---------------------------------------------------------------- point files


def _scan_ok(scan: Scan) -> None:
    assert scan.points.ndim == 2 and scan.points.shape[1] == 3 and scan.points.dtype == np.float32
    finite(scan.points)
    for extra in (scan.intensity, scan.times):
        assert extra is None or len(extra) == len(scan.points)
    if scan.times is not None:
        finite(scan.times)


@FUZZ
@given(data=variants(_written("s.bin", lambda p: write_bin(p, POINTS, INTENSITY))))
def test_kitti_bin(data):
    fuzz_file("s.bin", data, read_bin, lambda r: _scan_ok(Scan(r[0], r[1])))


@FUZZ
@given(data=variants(_written("s.pcd.bin", lambda p: write_nuscenes_bin(p, POINTS, INTENSITY, np.arange(12)))))
def test_nuscenes_bin(data):
    fuzz_file("s.pcd.bin", data, read_nuscenes_bin, lambda r: _scan_ok(Scan(r[0], r[1])))


@settings(FUZZ, max_examples=200 * SCALE)
@given(name=st.sampled_from(sorted(cloud_files())), data=st.data())
def test_ply_and_pcd(name, data):
    raw = data.draw(variants(cloud_files()[name]))
    fuzz_file("c." + name.split(".")[-1], raw, lambda p: read_scan(p, 0.05), _scan_ok)


@FUZZ
@given(data=st.binary(max_size=64) | mutated(cloud_files()["lzf.pcd"][-200:]), size=st.integers(0, 2**32 - 1))
def test_lzf(data, size):
    out = outcome(lambda: lzf_decompress(data, size), None, expected=ValueError)
    assert out is None or len(out) == size


# ---------------------------------------------------------------- KITTI, TUM, g2o text

CALIB = ("".join(f"P{k}: " + " ".join(["0.0"] * 12) + "\n" for k in range(4)) + "Tr: "
         + " ".join(repr(float(v)) for v in POSES[1][:3].ravel()) + "\n").encode()  # fmt: skip


@FUZZ
@given(data=variants(CALIB))
def test_kitti_calib(data):
    fuzz_file("calib.txt", data, read_calib_tr, lambda Tr: poses_ok(Tr[None]))


@FUZZ
@given(data=variants(b"0.0\n0.1035\n0.2071\n3.3e2\n"))
def test_kitti_times(data):
    fuzz_file("times.txt", data, read_times, finite)


@FUZZ
@given(data=variants(_written("p.txt", lambda p: write_kitti_poses(p, POSES))))
def test_kitti_poses(data):
    fuzz_file("poses.txt", data, read_kitti_poses, poses_ok)


def _tum_ok(result) -> None:
    stamps, poses = result
    finite(stamps)
    poses_ok(poses)
    assert len(stamps) == len(poses)


@FUZZ
@given(data=variants(_written("t.txt", lambda p: write_tum(p, np.array([0.0, 0.1, 0.2]), POSES))))
def test_tum(data):
    fuzz_file("t.txt", data, read_tum, _tum_ok)


def _graph_ok(g: G2OGraph) -> None:
    for vid, T in g.vertices.items():
        assert isinstance(vid, int)
        poses_ok(T[None])
    for a, b, T, info in g.edges:
        assert isinstance(a, int) and isinstance(b, int) and info.shape == (6, 6)
        poses_ok(T[None])
        finite(info)


@FUZZ
@given(data=variants(_written("g.g2o", lambda p: write_g2o(p, G2OGraph(dict(enumerate(POSES)),
                                                                        [(0, 1, POSES[1], np.eye(6) * 3)])))))  # fmt: skip
def test_g2o(data):
    fuzz_file("g.g2o", data, read_g2o, _graph_ok)


# ---------------------------------------------------------------- speeds

SPEEDS = b"# speed m/s\n1.5\n2.25\n3\n"
TIMED = b"-0.1, 1.0\n0.05 1.5\n0.15 2\n0.3 2.5\n"
OXTS = " ".join(["0.5"] * 30).encode() + b"\n"


def _speeds_ok(v: np.ndarray) -> None:
    finite(v)
    assert v.shape == (3,) and (v >= 0).all()


@FUZZ
@given(data=variants(SPEEDS) | variants(TIMED))
def test_speeds_file(data):
    def read(path):
        return read_speeds(path, 3, np.array([0.0, 0.1, 0.2]))

    fuzz_file("speeds.txt", data, read, _speeds_ok)


@FUZZ
@given(k=st.integers(0, 2), data=variants(OXTS))
def test_oxts_folder(k, data):
    with tempfile.TemporaryDirectory() as d:
        for i in range(3):
            write_file(d, f"oxts/data/{i:010d}.txt", data if i == k else OXTS)
        outcome(lambda: read_speeds(Path(d) / "oxts", 3), Path(d) / "oxts", finite)


# ---------------------------------------------------------------- scene folders and nuScenes tables

SCENE_FILES = ["scene.yaml", "scene.yaml", "poses.txt", "poses_gt.txt", "graph.g2o", "scans/000001.bin"]


def _scene_ok(scene: Scene) -> None:
    scene.validate()
    poses_ok(scene.poses)
    for scan in scene.scans:
        _scan_ok(scan)


@FUZZ
@given(name=st.sampled_from(SCENE_FILES), data=st.data())
def test_scene_folder(name, data):
    src = scene_folder()
    base = (src / name).read_bytes()
    doc = yaml.safe_load(base) if name == "scene.yaml" else None
    raw = data.draw(variants(base, doc, as_yaml))
    with tempfile.TemporaryDirectory() as d:
        root = Path(shutil.copytree(src, Path(d) / "scene"))
        (root / name).write_bytes(raw)
        outcome(lambda: load_scene(root), root, _scene_ok)


@cache
def nuscenes_root() -> Path:
    root = Path(TMP.name) / "nuscenes"
    root.mkdir()
    write_nuscenes_tables(root, can_bus=True)
    return root


@settings(FUZZ, max_examples=100 * SCALE)
@given(name=st.sampled_from(["scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor", "can_bus"]),
       data=st.data())  # fmt: skip
def test_nuscenes_tables(name, data):
    src = nuscenes_root()
    rel = "can_bus/scene-0001_pose.json" if name == "can_bus" else f"v1.0-mini/{name}.json"
    base = (src / rel).read_bytes()
    raw = data.draw(variants(base, json.loads(base)))
    with tempfile.TemporaryDirectory() as d:
        root = Path(shutil.copytree(src, Path(d) / "nuscenes"))
        (root / rel).write_bytes(raw)
        outcome(lambda: import_nuscenes(root, "scene-0001", use_gt_as_estimate=True), root, _scene_ok)


# ---------------------------------------------------------------- the viewer's predictions and journal

PREDICTIONS = {"model": "m", "model_id": "abc", "format": 2, "task": "pcr", "class_bounds_m": list(CLASS_BOUNDS_M),
               "edges": [{"target": e.target, "source": e.source, "kind": e.kind, "drift_m": 0.01,
                          "probabilities": [0.6, 0.2, 0.1, 0.05, 0.05]} for e in small_scene().edges]}  # fmt: skip


def _predictions_ok(result) -> None:
    preds, _, _ = result
    assert preds is None or len(preds) == len(small_scene().edges)
    for p in preds or []:
        probs = getattr(p, "probabilities", None)  # None: unscored, or no verdict possible
        assert probs is None or (len(probs) == 5 and np.isfinite(probs).all())


@FUZZ
@given(data=variants(as_json(PREDICTIONS), PREDICTIONS))
def test_predictions(data):
    fuzz_file("predictions.json", data, lambda p: read_predictions(p, small_scene()), _predictions_ok)


T = [[float(v) for v in row] for row in POSES[1]]
JOURNAL = [
    Entry(1, "snap", [(0, 1)], [T], [T], [[0.6, 0.2, 0.1, 0.05, 0.05]], [None], "t", "tab-1", "", [[1.0, 0, 0]]),
    Entry(2, "accept", [(1, 2), (0, 2)], [T, T], [T, T], [None, None], [None, None]),
    Entry(3, "undo", reverts=2),
]


def _journal_ok(entries: list[Entry]) -> None:
    for en in entries:
        assert isinstance(en.seq, int) and en.action in ACTIONS and isinstance(en.reverts, int)
        assert all(isinstance(x, str) for x in (en.time, en.client, en.note))
        assert all(len(e) == 2 and all(isinstance(i, int) for i in e) for e in en.edges)
        for per_edge in (en.T_before, en.T_after, en.scores_before, en.scores_after):
            assert len(per_edge) in (0, len(en.edges))
            finite(*(x for x in per_edge if x is not None))
        assert all(np.shape(T) == (4, 4) for T in (*en.T_before, *en.T_after) if T is not None)
        assert not en.weak_axes or len(en.weak_axes) == len(en.edges)


@FUZZ
@given(
    data=variants(
        b"".join(e.to_json().encode() + b"\n" for e in JOURNAL),
        [json.loads(e.to_json()) for e in JOURNAL],
        lambda doc: b"".join(as_json(x) + b"\n" for x in doc) if isinstance(doc, list) else as_json(doc),
    )
)
def test_journal(data):  # fmt: skip
    fuzz_file("corrections.jsonl", data, lambda p: Journal(p).read(), _journal_ok)


# ---------------------------------------------------------------- weights, sensor files and recipes

TINY = ModelConfig.small(npoints=64, nblocks=2, base_channels=8, transformer_dim=16, head_hidden=(16, 8))
NAMES = [f"f{k}" for k in range(TINY.in_features)]


@cache
def weights() -> tuple[bytes, dict]:
    torch.manual_seed(0)
    meta = {"task": "pcr", "feature_names": NAMES, "class_bounds_m": list(CLASS_BOUNDS_M), "trained_on": "fuzz"}
    raw = _written("w.pt", lambda p: save_model(p, build_model(TINY), TINY, meta))
    return raw, torch.load(io.BytesIO(raw), weights_only=True)


def _load(path: Path):
    return load_model(path, feature_names=NAMES)


@settings(FUZZ, max_examples=40 * SCALE)
@given(data=st.data())
def test_weights_bytes(data):
    fuzz_file("w.pt", data.draw(variants(weights()[0])), _load, peak=None)  # torch's memory is not traced


@settings(FUZZ, max_examples=40 * SCALE)
@given(data=st.data())
def test_weights_metadata(data):
    d = weights()[1]
    meta = data.draw(edited({k: v for k, v in d.items() if k != "state_dict"}))
    doc = {**meta, "state_dict": d["state_dict"]} if isinstance(meta, dict) else meta
    fuzz_file("w.pt", _written("w.pt", lambda p: torch.save(doc, p)), _load, peak=None)


SENSOR = {"name": "roof", "beams": 16, "fov_deg": [-15, 15], "max_range_m": 100, "rate_hz": 10, "min_range_m": 1.5}
LISTED = {"elevations_deg": [-10.0, -2.5, 0.0, 4.0], "max_range_m": 80.0, "rate_hz": 20, "azimuth_steps": 900}


def _sensor_ok(s: SensorModel) -> None:
    finite(s.elevations(), s.max_range_m, s.min_range_m, s.rate_hz, s.range_noise_m)
    assert len(s.elevations()) == s.beams


@FUZZ
@given(data=variants(as_yaml(SENSOR), SENSOR, as_yaml) | variants(as_yaml(LISTED), LISTED, as_yaml))
def test_sensor_file(data):
    fuzz_file("sensor.yaml", data, read_sensor_file, _sensor_ok)


RECIPE = (ROOT / "scenes" / "tiny.yaml").read_bytes()


def _recipe_ok(r: Recipe) -> None:
    assert isinstance(r, Recipe)
    r.effects()


@FUZZ
@given(data=variants(RECIPE, yaml.safe_load(RECIPE), as_yaml))
def test_recipe(data):
    fuzz_file("recipe.yaml", data, load_recipe, _recipe_ok)


# ---------------------------------------------------------------- cases the fuzzing found, kept as examples

XYZ = b"property float x\nproperty float y\nproperty float z\n"
PLY_BIN = b"ply\nformat binary_little_endian 1.0\n"
DEEP = b"[" * 100_000
TRAJECTORY_5 = as_yaml({**yaml.safe_load(RECIPE), "drive": {**yaml.safe_load(RECIPE)["drive"], "trajectory": 5}})
KNOWN = [  # file name, contents, reader, check of a result
    ("calib.txt", b"Tr: \xff 1\n", read_calib_tr, lambda Tr: poses_ok(Tr[None])),  # not UTF-8
    ("times.txt", b"0.1\n\xe2\n", read_times, finite),
    ("poses.txt", b"\x80", read_kitti_poses, poses_ok),
    ("t.txt", b"0 0 0 0 1e300 1e300 1e300 1e300\n", read_tum, lambda r: poses_ok(r[1])),  # its length overflows
    ("g.g2o", b"VERTEX_SE3:QUAT a 0 0 0 0 0 0 1\n", read_g2o, _graph_ok),  # an id that is not an integer
    ("g.g2o", b"VERTEX_SE3:QUAT 0 0 0 0 0 0 0 0\n", read_g2o, _graph_ok),  # a zero quaternion
    ("s.txt", b"1.0\n\xff\n", lambda p: read_speeds(p, 2), finite),
    (
        "c.ply",
        PLY_BIN + b"element vertex 1\nproperty float x\n" + XYZ + b"end_header\n" + bytes(16),
        read_scan,
        _scan_ok,
    ),
    ("c.pcd", b"FIELDS x y z\nTYPE FI F F\nPOINTS 1\nDATA ascii\n1 2 3\n", read_scan, _scan_ok),
    ("c.pcd", b"FIELDS x y z\nWIDTH\nDATA ascii\n1 2 3\n", read_scan, _scan_ok),
    ("c.pcd", b"FIELDS x y z\nCOUNT 0 1 1\nPOINTS 1\nDATA binary\n" + bytes(12), read_scan, _scan_ok),
    ("c.pcd", b"FIELDS x y z\nCOUNT -1 1 1\nPOINTS 1\nDATA binary\n" + bytes(12), read_scan, _scan_ok),
    ("c.pcd", b"FIELDS x y z\nCOUNT 4294967295 1 1\nPOINTS 1\nDATA binary\n" + bytes(12), read_scan, _scan_ok),
    ("c.pcd", b"FIELDS x y z rgb\nPOINTS 0\nDATA ascii\n", read_scan, _scan_ok),
    (
        "c.pcd",
        b"FIELDS x y z\nPOINTS 333333333\nDATA binary_compressed\n"
        + np.array([10, 3999999996], "<u4").tobytes()
        + bytes(10),
        read_scan,
        _scan_ok,
    ),  # 4 GB declared for 10 bytes of LZF  # fmt: skip
    ("sensor.yaml", b"name: \xff\n", read_sensor_file, _sensor_ok),
    ("sensor.yaml", DEEP, read_sensor_file, _sensor_ok),  # minutes in the pure-Python YAML parser
    (
        "sensor.yaml",
        b"beams: 99999999999999\nfov_deg: [-10, 10]\nmax_range_m: 100\nrate_hz: 10\n",
        read_sensor_file,
        _sensor_ok,
    ),  # fmt: skip
    ("sensor.yaml", b"beams: 16\nfov_deg: [-10, 10]\nmax_range_m: .inf\nrate_hz: 10\n", read_sensor_file, _sensor_ok),
    ("recipe.yaml", TRAJECTORY_5, load_recipe, _recipe_ok),  # drive.trajectory not a path
    (
        "corrections.jsonl",
        DEEP + b"\n" + JOURNAL[2].to_json().encode() + b"\n",
        lambda p: Journal(p).read(),
        _journal_ok,
    ),  # fmt: skip
    (
        "corrections.jsonl",
        b'{"seq": 1, "action": "accept", "edges": [[0, 1]], "T_after": [[[NaN]]]}\n{}\n',
        lambda p: Journal(p).read(),
        _journal_ok,
    ),  # fmt: skip
    ("predictions.json", b"[]", lambda p: read_predictions(p, small_scene()), _predictions_ok),
    ("predictions.json", DEEP, lambda p: read_predictions(p, small_scene()), _predictions_ok),
    ("w.pt", b"", _load, None),  # an empty weights file: an unpickling error without a message
]


def test_known_cases():
    for name, data, read, check in KNOWN:
        fuzz_file(name, data, read, check, peak=None if name.endswith(".pt") else PEAK_BYTES)


def test_known_folders():
    src = scene_folder()
    meta = yaml.safe_load((src / "scene.yaml").read_bytes())
    edits = ({"n_scans": 10**12}, {"n_scans": "three"}, {"timestamps": [1, [2]]}, {"sensor": {"beams": "x"}},
             {"loop_edges": [[[0], 1]]}, {"meta": [1]})  # fmt: skip
    for text in (*(as_yaml({**meta, **e}) for e in edits), b"\xff", DEEP):
        with tempfile.TemporaryDirectory() as d:
            root = Path(shutil.copytree(src, Path(d) / "scene"))
            (root / "scene.yaml").write_bytes(text)
            outcome(lambda root=root: load_scene(root), root, _scene_ok)
    for table, text in (("scene", b"\xff"), ("sample_data", DEEP), ("scene", b'[{"name": [1], "token": "x"}]')):
        with tempfile.TemporaryDirectory() as d:
            root = Path(shutil.copytree(nuscenes_root(), Path(d) / "nuscenes"))
            (root / "v1.0-mini" / f"{table}.json").write_bytes(text)
            outcome(lambda root=root: import_nuscenes(root, "scene-0001", use_gt_as_estimate=True), root, _scene_ok)


def test_weights_sizes_the_file_cannot_hold():
    """A weights file whose model_config declares huge sizes: refused before anything of that size is built."""
    raw, d = weights()
    for change in ({"nblocks": 2**40}, {"transformer_dim": 10**9, "base_channels": 10**6}, {"nblocks": "x"},
                   {"base_channels": -1}, {"dropout": 2.0}):  # fmt: skip
        doc = {**d, "model_config": {**d["model_config"], **change}}
        fuzz_file("w.pt", _written("w.pt", lambda p, doc=doc: torch.save(doc, p)), _load, peak=None)
    for change in ({"task": []}, {"feature_names": 5}, {"class_bounds_m": [None]}, {"recalibration": {"weight": "x"}}):
        fuzz_file("w.pt", _written("w.pt", lambda p, ch=change: torch.save({**d, **ch}, p)), _load, peak=None)
