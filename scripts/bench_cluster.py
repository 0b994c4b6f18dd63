"""Ray against the local process pool on this machine: a Ray head of 2 CPUs on 127.0.0.1 (the local pool has 2
workers), the same scene scored and the same dataset built both ways; the results compared, the wall times and
their ratio written to --json (docs/SCALING.md quotes them). Each Ray run is timed between two local runs of
the same work and compared with their mean (the machine's own speed drifts).

    .venv/bin/python scripts/bench_cluster.py [--scans 60] [--scenes 4] [--json reports/scaling/cluster.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))
from ray_head import local_head  # noqa: E402

from fact.cluster import ray_inputs, ray_scenes  # noqa: E402
from fact.io.scene import load_scene, save_scene  # noqa: E402
from fact.learn.dataset import BuildConfig, build_dataset  # noqa: E402
from fact.learn.shards import load_shard, shard_files  # noqa: E402
from fact.predict import Predictor, predict_scene  # noqa: E402
from fact.sim.recipe import Recipe  # noqa: E402
from fact.sim.simulate import simulate_scene  # noqa: E402


def timed(f):
    t0 = time.perf_counter()
    out = f()
    return out, time.perf_counter() - t0


def log(what: str, seconds: float) -> None:
    print(f"{what}: {seconds:.1f} s", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=int, default=60, help="scans of the scored scene (urban, GICP odometry, loops)")
    ap.add_argument("--scenes", type=int, default=4, help="scenes of the dataset build (12 scans, gaps 1,2)")
    ap.add_argument("--json", type=Path, default=REPO / "reports" / "scaling" / "cluster.json")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-cluster-"))
    rec = Recipe.model_validate({
        "name": "bench-cluster", "seed": 3, "sensor": "hdl32", "world": {"style": "urban", "seed": 3,
        "length_m": 40 + 5 * a.scans}, "drive": {"speed_mps": 10, "n_scans": a.scans, "scan_every": 5},
        "registration": {"method": "gicp", "loop_radius_m": 8, "loop_min_gap": 20},
    })  # fmt: skip
    scene_dir = save_scene(simulate_scene(rec, progress=False), tmp / "scene")
    scene, predictor = load_scene(scene_dir), Predictor().ready()
    cfg = BuildConfig(n_scenes=a.scenes, scans_per_scene=12, gaps=(1, 2), sensors=("hdl32",), workers=2)
    # This machine's own speed drifts by tens of % over minutes: each Ray run sits between two local runs of
    # the same work and is compared with their mean. One head throughout (a process reads Ray's token once);
    # it idles during the local runs (about 3 % of a core).
    with local_head(tmp / "ray") as head:

        def on_ray(work: str):
            return timed(
                lambda: predict_scene(scene, predictor, progress=False, inputs=ray_inputs(head, scene_dir, tmp / work))
            )

        local, t_local = timed(lambda: predict_scene(scene, predictor, progress=False))
        log("predict, local", t_local)
        remote, t_ray = on_ray("edges")  # its workers start (and import fact) on the first tasks
        log("predict, Ray", t_ray)
        again, t_warm = on_ray("edges-again")  # the same workers, every edge computed again
        log("predict, Ray again", t_warm)
        _, t_local_after = timed(lambda: predict_scene(scene, predictor, progress=False))
        log("predict, local again", t_local_after)
        _, t_build_local = timed(lambda: build_dataset(cfg, tmp / "local", progress=False))
        log("build, local", t_build_local)
        _, t_build_ray = timed(lambda: build_dataset(cfg, tmp / "shards-ray", progress=False, scenes=ray_scenes(head)))
        log("build, Ray", t_build_ray)
        _, t_build_after = timed(lambda: build_dataset(cfg, tmp / "local-after", progress=False))
        log("build, local again", t_build_after)
    t_local_mean, t_build_mean = (t_local + t_local_after) / 2, (t_build_local + t_build_after) / 2

    def same(a: list, b: list) -> bool:
        return all(
            (x is None and y is None) or (type(x) is type(y) and getattr(x, "predicted_class", None)
                                          == getattr(y, "predicted_class", None)
                                          and np.allclose(getattr(x, "probabilities", 0), getattr(y, "probabilities", 0),
                                                          rtol=0, atol=1e-6))
            for x, y in zip(a, b)
        )  # fmt: skip

    pairs = list(zip(shard_files(tmp / "local"), shard_files(tmp / "shards-ray")))
    feature_diff = max(float(np.abs(load_shard(p)["features"] - load_shard(q)["features"]).max()) for p, q in pairs)
    same_items = all(np.array_equal(load_shard(p)[f], load_shard(q)[f]) for p, q in pairs for f in ("key", "label"))
    doc = {
        "machine": "2 cores; Ray head of 2 CPUs on 127.0.0.1; local pool of 2 workers",
        "predict": {"edges": len(scene.edges), "local_s": round(t_local, 1), "ray_s": round(t_ray, 1),
                    "ray_warm_s": round(t_warm, 1), "local_after_s": round(t_local_after, 1),
                    "ray_over_local": round(t_ray / t_local_mean, 3), "ray_warm_over_local": round(t_warm / t_local_mean, 3),
                    "same_predictions": same(local, remote) and same(local, again)},
        "dataset_build": {"scenes": a.scenes, "scans_per_scene": 12, "samples": sum(len(load_shard(p)["key"])
                          for p in shard_files(tmp / "local")), "local_s": round(t_build_local, 1),
                          "ray_s": round(t_build_ray, 1), "local_after_s": round(t_build_after, 1),
                          "ray_over_local": round(t_build_ray / t_build_mean, 3),
                          "same_keys_and_labels": same_items, "features_max_abs_diff": feature_diff},
    }  # fmt: skip
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
