"""`fact bench`: per-pair feature extraction time on simulated HDL-32E pairs, against the reference pipeline."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fact.geometry import relative


def bench_pairs(n_pairs: int, seed: int = 0):
    """n simulated HDL-32E consecutive pairs from an urban and a suburban drive (target, source, T, sensor)."""
    from fact.sim.recipe import Recipe
    from fact.sim.simulate import simulate_scans

    pairs = []
    for k, style in enumerate(("urban", "suburban")):
        rec = Recipe.model_validate({
            "name": f"bench-{style}", "seed": seed + k, "sensor": "hdl32",
            "world": {"style": style, "seed": seed + k, "length_m": 400},
            "drive": {"speed_mps": 10, "n_scans": (n_pairs + 1) // 2 + 1, "scan_every": 6, "start_m": 20},
            "registration": {"loop_radius_m": 0},
        })  # fmt: skip
        scene = simulate_scans(rec, progress=False)
        for i in range(len(scene) - 1):
            T = relative(scene.gt_poses[i], scene.gt_poses[i + 1])
            pairs.append((scene.scans[i].points, scene.scans[i + 1].points, T, scene.sensor))
    return pairs[:n_pairs]


def _stats(x: list[float]) -> dict:
    return {"median": float(np.median(x)), "min": float(np.min(x)), "max": float(np.max(x))}


def run_bench(n_pairs: int = 5, *, reference: bool = True, sinkhorn_max_points: int | None = 64,
              json_path: str | Path | None = None, progress: bool = True) -> dict:  # fmt: skip
    """Time the fast pipeline (and the reference one) on the same pairs; optionally write JSON."""
    from fact.features.pair import extract_pair_features
    from fact.features.reference import reference_pair_features

    pairs = bench_pairs(n_pairs)
    fast, stages, ref = [], {}, []
    for p0, p1, T, sensor in tqdm(pairs, desc="bench", unit="pair", disable=not progress):
        f = extract_pair_features(p0, p1, T, sensor, sinkhorn_max_points=sinkhorn_max_points)
        fast.append(f.timings["total"])
        for k, v in f.timings.items():
            if k != "total":
                stages.setdefault(k, []).append(v)
        if reference:
            ref.append(reference_pair_features(p0, p1, T, sensor).timings["total"])
    out = {
        "n_pairs": len(pairs),
        "points_per_scan": float(np.mean([len(p[0]) for p in pairs])),
        "sinkhorn_max_points": sinkhorn_max_points,
        "per_pair_s": _stats(fast),
        "stages_s": {k: float(np.median(v)) for k, v in stages.items()},
    }
    if ref:
        out["reference_per_pair_s"] = _stats(ref)
    if json_path is not None:
        Path(json_path).write_text(json.dumps(out, indent=2))
    return out
