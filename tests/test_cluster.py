"""Ray tasks (fact.cluster): a head started on 127.0.0.1 with 2 CPUs scores a scene and builds a dataset as the
local pool does, with a worker killed mid-run, and a rerun computes only what is missing."""

import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from ray_head import local_head
from simdrive import urban_drive
from test_predict import weights  # noqa: F401 (fixture)

from fact.cluster import ray_inputs, ray_scenes
from fact.errors import FactError
from fact.io.scene import save_scene
from fact.predict import Predictor, predict_scene


@pytest.fixture(scope="module")
def head(tmp_path_factory):
    """A Ray head of 2 CPUs on 127.0.0.1."""
    pytest.importorskip("ray", reason="Ray is an optional extra: pip install '.[ray]' (make test-slow does)")
    with local_head(tmp_path_factory.mktemp("ray")) as address:
        yield address


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    s = urban_drive("ray", seed=1, n_scans=7)
    s.edges[2].T[:3, 3] += [0.4, 0.0, 0.0]
    return save_scene(s, tmp_path_factory.mktemp("scene") / "ray")


def _workers(task: str) -> list[int]:
    out = subprocess.run(["pgrep", "-f", f"ray::{task}"], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _kill_a_worker_once(task: str, started, running) -> list[int]:
    """Kill the first worker seen running ``task`` once ``started()`` holds (mid-run), while ``running()``."""
    killed, deadline = [], time.time() + 300
    while not killed and time.time() < deadline and running():
        pids = _workers(task)
        if pids and started():
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])
        time.sleep(0.05)
    return killed


def _same(a, b):
    assert [type(x) for x in a] == [type(x) for x in b]
    for x, y in zip(a, b):
        np.testing.assert_allclose(x.probabilities, y.probabilities, rtol=0, atol=1e-6)
        assert x.predicted_class == y.predicted_class and x.drift_m == y.drift_m


@pytest.mark.slow
def test_ray_tasks_score_as_the_local_pool_with_a_worker_killed(head, scene_dir, weights, tmp_path):  # noqa: F811
    from fact.io.scene import load_scene

    scene = load_scene(scene_dir)
    local = predict_scene(scene, Predictor(weights), progress=False)
    result, on_ray = [], ray_inputs(head, scene_dir, tmp_path / "edges")

    def run():
        result.append(predict_scene(scene, Predictor(weights), progress=False, inputs=on_ray))

    t = threading.Thread(target=run)
    t.start()
    edges = tmp_path / "edges"
    killed = _kill_a_worker_once("_edge_run", lambda: len(list(edges.glob("*.npz"))) >= 1, t.is_alive)
    t.join(300)
    assert killed, "no Ray worker was seen running"
    _same(result[0], local)
    assert len(list((tmp_path / "edges").glob("*.npz"))) == len(scene.edges)
    assert not list((tmp_path / "edges").glob("*.tmp.npz"))

    # a rerun finds every edge done: no task runs, the same predictions
    t0 = time.perf_counter()
    again = predict_scene(scene, Predictor(weights), progress=False, inputs=on_ray)
    _same(again, local)
    assert time.perf_counter() - t0 < 5
    # a lost edge file is computed again, and only it
    lost = sorted((tmp_path / "edges").glob("*.npz"))[3]
    lost.unlink()
    _same(predict_scene(scene, Predictor(weights), progress=False, inputs=on_ray), local)
    assert lost.exists()


def test_without_ray_installed_or_a_cluster_the_error_says_what_to_do(monkeypatch, scene_dir, weights):  # noqa: F811
    from fact import cluster

    monkeypatch.setitem(sys.modules, "ray", None)  # as if not installed
    with pytest.raises(FactError, match=r"pip install '\.\[ray\]'"):
        cluster.connect("127.0.0.1:1")
    shutil.rmtree(scene_dir / ".fact-edges", ignore_errors=True)


@pytest.mark.slow
def test_a_ray_dataset_build_writes_the_local_builds_shards_with_a_worker_killed(head, tmp_path):
    from fact.learn.dataset import BuildConfig, build_dataset
    from fact.learn.shards import load_shard, shard_files

    cfg = BuildConfig(n_scenes=3, scans_per_scene=3, gaps=(1, 2), styles=("corridor", "urban"), sensors=("hdl32",),
                      n_samples=128, workers=2)  # fmt: skip
    build_dataset(cfg, tmp_path / "local", progress=False)
    errors = []

    def run():
        try:
            build_dataset(cfg, tmp_path / "ray", progress=False, scenes=ray_scenes(head))
        except Exception as exc:
            errors.append(exc)

    t = threading.Thread(target=run)
    t.start()
    killed = _kill_a_worker_once("_scene_run", lambda: True, t.is_alive)
    t.join(600)
    assert killed and not errors, errors
    local, remote = shard_files(tmp_path / "local"), shard_files(tmp_path / "ray")
    assert [p.name for p in local] == [p.name for p in remote] and len(local) == cfg.n_scenes
    for a, b in zip(local, remote):
        za, zb = load_shard(a), load_shard(b)
        assert za.keys() == zb.keys()
        for name in za:  # to the float rounding of numpy's BLAS, which sums in another order on Ray's one thread
            tol = {"eps": {"rtol": 1e-9}, "features": {"atol": 1e-6}}.get(name)
            same = np.testing.assert_array_equal if tol is None else np.testing.assert_allclose
            same(za[name], zb[name], err_msg=name, **(tol or {}))
    assert (tmp_path / "local" / "done.txt").read_text() == (tmp_path / "ray" / "done.txt").read_text()
    assert not list((tmp_path / "ray" / ".ray-scenes").iterdir())  # each scene's file gone once in the shards
    # a rerun builds only what is missing: the last scene, its shard and keys removed, comes back the same
    last = remote[-1]
    keys = set(load_shard(last)["key"].tolist())
    last.unlink()
    done = tmp_path / "ray" / "done.txt"
    done.write_text("".join(k + "\n" for k in done.read_text().split() if k not in keys))
    build_dataset(cfg, tmp_path / "ray", progress=False, scenes=ray_scenes(head))
    assert [p.name for p in shard_files(tmp_path / "ray")] == [p.name for p in local]
    np.testing.assert_allclose(load_shard(last)["features"], load_shard(local[-1])["features"], atol=1e-6)
