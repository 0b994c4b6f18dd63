"""How fast and how well the candidate search repairs a gross error: simulated HDL-32E pairs, each given an
error of about 8 m and 30 deg (random direction and sign), repaired by fact.repair with the shipped model.

    .venv/bin/python scripts/bench_repair.py [--pairs 6] [--json bench_repair.json]

Prints per pair the seconds, FACT's class before and after, the true error after and the winning candidate;
the target is I0-I1 within 10 s on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import numpy as np

from fact.eval.bench import bench_pairs
from fact.geometry import epsilon, from_xyz_rpy
from fact.io.scene import Edge, Scan, Scene
from fact.predict import Predictor
from fact.repair import repair_edge

TARGET_S = 10.0


def gross_error(rng: np.random.Generator) -> np.ndarray:
    """About 8 m of translation in a random horizontal direction and 30 deg of yaw of a random sign."""
    a = rng.uniform(0, 2 * np.pi)
    return from_xyz_rpy(8.0 * np.cos(a), 8.0 * np.sin(a), 0.0, 0.0, 0.0, np.radians(30) * rng.choice([-1, 1]))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=6)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    predictor, rng, rows = Predictor("pcr").ready(), np.random.default_rng(0), []
    for target, source, T_true, sensor in bench_pairs(args.pairs):
        scene = Scene([Scan(target), Scan(source)], np.stack([np.eye(4), T_true]), [], sensor)
        edge = Edge(0, 1, T_true @ gross_error(rng), "odometry")
        r = repair_edge(predictor, scene, edge)
        best = r.best
        rows.append({"seconds": r.seconds, "class_before": r.before.predicted_class,
                     "class_after": None if best is None else best.prediction.predicted_class,
                     "true_error_before_m": epsilon(source, T_true, edge.T),
                     "true_error_after_m": None if best is None else epsilon(source, T_true, best.candidate.T),
                     "winner": None if best is None else best.candidate.source, "candidates": len(r.verdicts)})  # fmt: skip
        print(" ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in rows[-1].items()), flush=True)
    ok = [r for r in rows if r["class_after"] is not None and r["class_after"] <= 1]
    summary = {"pairs": len(rows), "recovered_to_I0_I1": len(ok), "median_s": statistics.median(r["seconds"] for r in rows),
               "max_s": max(r["seconds"] for r in rows), "target_s": TARGET_S, "rows": rows}  # fmt: skip
    print(
        f"recovered to I0-I1: {len(ok)} of {len(rows)}; seconds median {summary['median_s']:.1f}, "
        f"max {summary['max_s']:.1f} (target {TARGET_S:.0f})"
    )
    if args.json:
        args.json.write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
