"""`fact bench`: per-pair feature extraction time by stage, against the reference pipeline in the same run,
per-pair time against points per scan, and a whole scene's throughput and peak memory (docs/PERFORMANCE.md)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fact.geometry import relative
from fact.sensors import SensorModel, get_sensor

SWEEP_POINTS = (10_000, 30_000, 100_000, 250_000)  # points per scan of the sweep
SWEEP_SENSOR = "os128"  # ... drawn from its scans, simulated with 4096 columns (~300k returns in a street)
SWEEP_COLUMNS = 4096

Pair = tuple[np.ndarray, np.ndarray, np.ndarray, SensorModel]  # target, source, T_target_source, sensor


def _drive(style: str, seed: int, sensor: str, n_scans: int):
    from fact.sim.recipe import Recipe

    return Recipe.model_validate({
        "name": f"bench-{style}", "seed": seed, "sensor": sensor,
        "world": {"style": style, "seed": seed, "length_m": 400},
        "drive": {"speed_mps": 10, "n_scans": n_scans, "scan_every": 6, "start_m": 20},
        "registration": {"loop_radius_m": 0},
    })  # fmt: skip


def bench_scenes(n_pairs: int, sensor: str = "hdl32", seed: int = 0, styles=("urban", "suburban")):
    """Simulated drives (by default an urban and a suburban one) with n_pairs consecutive pairs between them; each
    scene's edges are its odometry at the ground truth."""
    from fact.io.scene import Edge
    from fact.sim.simulate import simulate_scans

    scenes = []
    for k, style in enumerate(styles):
        n = (n_pairs + len(styles) - 1 - k) // len(styles)
        if n < 1:
            continue
        scene = simulate_scans(_drive(style, seed + k, sensor, n + 1), progress=False)
        scene.edges = [Edge(i, i + 1, relative(scene.gt_poses[i], scene.gt_poses[i + 1]), "odometry")
                       for i in range(len(scene) - 1)]  # fmt: skip
        scenes.append(scene)
    return scenes


def scene_pairs(scenes) -> list[Pair]:
    return [(s.scans[e.target].points, s.scans[e.source].points, e.T, s.sensor) for s in scenes for e in s.edges]


def bench_pairs(n_pairs: int, sensor: str = "hdl32", seed: int = 0) -> list[Pair]:
    """n simulated consecutive pairs of a sensor preset (target, source, T, sensor)."""
    return scene_pairs(bench_scenes(n_pairs, sensor, seed))[:n_pairs]


def dense_pairs(n_pairs: int, seed: int = 0) -> tuple[list[Pair], SensorModel]:
    """Consecutive pairs of an OS1-128 with SWEEP_COLUMNS columns in a street: scans dense enough to draw every
    sweep size from."""
    from fact.sim.lidar import Lidar
    from fact.sim.recipe import get_poses, get_world

    rec = _drive("urban", seed, SWEEP_SENSOR, n_pairs + 1)
    sensor = replace(get_sensor(SWEEP_SENSOR), name=f"{SWEEP_SENSOR}-{SWEEP_COLUMNS}", azimuth_steps=SWEEP_COLUMNS)
    world = get_world(rec)
    lidar = Lidar(world, sensor, effects=rec.effects(), seed=rec.seed)
    poses = get_poses(rec, world)
    rng = np.random.default_rng(seed)
    scans = [lidar.scan(T, rng).points for T in poses]
    return [(scans[i], scans[i + 1], relative(poses[i], poses[i + 1]), sensor) for i in range(n_pairs)], sensor


def _stats(x: list[float]) -> dict:
    return {"median": float(np.median(x)), "min": float(np.min(x)), "max": float(np.max(x))}


def time_pairs(pairs: list[Pair], progress: bool = True, desc: str = "bench", **settings) -> dict:
    """Per-pair and per-stage times (median, min, max) of extract_pair_features with ``settings``."""
    from fact.features.pair import extract_pair_features

    totals, stages = [], {}
    for p0, p1, T, sensor in tqdm(pairs, desc=desc, unit="pair", disable=not progress):
        f = extract_pair_features(p0, p1, T, sensor, **settings)
        totals.append(f.timings["total"])
        for k, v in f.timings.items():
            if k != "total":
                stages.setdefault(k, []).append(v)
    return {"per_pair_s": _stats(totals), "stages_s": {k: _stats(v) for k, v in stages.items()}, "pairs_s": totals}


def _subsample(points: np.ndarray, n: int, seed: int) -> np.ndarray:
    """n points of a scan, a seeded random choice (all where it has fewer)."""
    if len(points) <= n:
        return points
    return points[np.sort(np.random.default_rng(seed).choice(len(points), n, replace=False))]


def points_sweep(pairs: list[Pair], counts=SWEEP_POINTS, progress: bool = True, **settings) -> list[dict]:
    """Per-pair time at each number of points per scan (each scan a random subset of that size)."""
    rows = []
    for n in counts:
        sized = [(_subsample(a, n, 2 * k), _subsample(b, n, 2 * k + 1), T, s) for k, (a, b, T, s) in enumerate(pairs)]
        res = time_pairs(sized, progress, desc=f"{n} points", **settings)
        rows.append({"points": int(np.mean([min(len(a), len(b)) for a, b, _, _ in sized])), **res})
    return rows


def scaling_exponent(rows: list[dict]) -> float:
    """Slope of log(per-pair median) against log(points): 1 is linear; n log n reads ~1.1 over this range."""
    x = np.log([r["points"] for r in rows])
    y = np.log([r["per_pair_s"]["median"] for r in rows])
    return float(np.polyfit(x, y, 1)[0])


def scene_throughput(scene, model: str = "pcr", progress: bool = True) -> dict:
    """`fact predict`'s work on a scene (features, registration drift, network): edges per second and the peak
    memory of the process and its workers together."""
    from fact.predict import Predictor, measured_predict_scene

    preds, dt, peak_gb = measured_predict_scene(scene, Predictor(model).ready(), progress=progress)
    return {"scene": scene.name, "edges": len(preds), "seconds": dt, "edges_per_s": len(preds) / dt,
            "peak_memory_gb": peak_gb}  # fmt: skip


def warm_up() -> None:
    """Load the compiled kernels (numba) and the HPR code once, so that the first timed pair is like the rest."""
    from fact.features import compile_kernels
    from fact.features.pair import extract_pair_features

    compile_kernels()
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(3000, 3)) * 10
    extract_pair_features(pts, pts, np.eye(4), get_sensor("hdl32"), n_samples=64)


def run_bench(n_pairs: int = 5, *, sensor: str = "hdl32", reference_pairs: int = 2, sweep=SWEEP_POINTS,
              sweep_pairs: int = 2, throughput_scans: int = 25, throughput_scene: str | Path | None = None,
              settings: dict | None = None, json_path: str | Path | None = None, png_path: str | Path | None = None,
              progress: bool = True) -> dict:  # fmt: skip
    """Every figure of `fact bench` (see the module doc); optionally written as JSON and the sweep as a PNG.

    ``settings``: extract_pair_features options (default the shipped model's, Predictor.feature_options). Throughput: on
    ``throughput_scene`` (a scene folder), else on a simulated drive of ``throughput_scans`` scans (0: none)."""
    from fact.features.reference import reference_pair_features

    if settings is None:
        from fact.predict import Predictor

        settings = Predictor("pcr").feature_options
    warm_up()
    scenes = bench_scenes(n_pairs, sensor)
    pairs = scene_pairs(scenes)[:n_pairs]
    out = {"sensor": sensor, "n_pairs": len(pairs), "settings": settings,
           "points_per_scan": float(np.mean([len(p[0]) for p in pairs])), **time_pairs(pairs, progress, **settings)}  # fmt: skip
    if reference_pairs:
        sub = pairs[:reference_pairs]
        ref = [reference_pair_features(*p, n_samples=settings.get("n_samples", 1024)).timings["total"]
               for p in tqdm(sub, desc="reference", unit="pair", disable=not progress)]  # fmt: skip
        # The reference computes every feature exactly (no caps): the same output as the fast pipeline uncapped.
        exact = time_pairs(sub, False, **{**settings, "sinkhorn_max_points": None, "max_points": None})
        out["reference"] = {"n_pairs": len(sub), "per_pair_s": _stats(ref), "fast_exact_per_pair_s": exact["per_pair_s"],
                            "ratio_exact": float(np.median(ref) / exact["per_pair_s"]["median"]),
                            "ratio": float(np.median(ref) / np.median(out["pairs_s"][: len(sub)]))}  # fmt: skip
    if sweep:
        dense, dense_sensor = dense_pairs(sweep_pairs)
        rows = points_sweep(dense, sweep, progress, **{**settings, "max_points": None})
        out["sweep"] = {"sensor": dense_sensor.name, "rows": rows, "exponent": scaling_exponent(rows)}
    if throughput_scene is not None or throughput_scans:
        from fact.io.scene import load_scene

        scene = load_scene(throughput_scene) if throughput_scene is not None else \
            bench_scenes(throughput_scans - 1, sensor, seed=7, styles=("urban",))[0]  # fmt: skip
        out["throughput"] = scene_throughput(scene, progress=progress)
    if json_path is not None:
        Path(json_path).write_text(json.dumps(out, indent=2) + "\n")
    if png_path is not None and sweep:
        sweep_png(out["sweep"], png_path)
    return out


def _span(st: dict) -> str:
    return f"{st['median']:.3f} s (min {st['min']:.3f}, max {st['max']:.3f})"


def bench_report(res: dict) -> str:
    """The figures of run_bench for a person to read."""
    cap = res["settings"].get("max_points")
    lines = [f"{res['n_pairs']} {res['sensor']} pairs, {res['points_per_scan']:.0f} points per scan"
             + (f" (each cloud capped at {cap})" if cap else "") + f": per pair {_span(res['per_pair_s'])}"]  # fmt: skip
    lines += [f"  {k:13s} {_span(v)}" for k, v in res["stages_s"].items()]
    if r := res.get("reference"):
        lines.append(f"reference pipeline ({r['n_pairs']} pairs, every feature exact): {_span(r['per_pair_s'])}; "
                     f"{r['ratio']:.1f}x the fast pipeline, {r['ratio_exact']:.1f}x with it exact too")  # fmt: skip
    if sw := res.get("sweep"):
        lines.append(
            f"per pair against points per scan ({sw['sensor']}, no cap; slope {sw['exponent']:.2f} in log-log):"
        )
        lines += [f"  {r['points']:>7d} points  {_span(r['per_pair_s'])}" for r in sw["rows"]]
    if t := res.get("throughput"):
        lines.append(f"fact predict on {t['scene']}: {t['edges']} edges in {t['seconds']:.1f} s, "
                     f"{t['edges_per_s']:.2f} edges/s, peak memory {t['peak_memory_gb']:.2f} GB")  # fmt: skip
    return "\n".join(lines)


def sweep_png(sweep: dict, path: str | Path) -> Path:
    """Per-pair time against points per scan, log-log, with each stage and an n log n line through the first
    point (PIL: the project has no matplotlib)."""
    from PIL import Image, ImageDraw, ImageFont

    try:
        font = ImageFont.load_default(size=14)
    except TypeError:  # Pillow without FreeType sizes
        font = ImageFont.load_default()
    rows = sweep["rows"]
    W, H, left, right, top, bottom = 900, 560, 80, 190, 50, 60
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    n = np.array([r["points"] for r in rows], float)
    series = {"per pair": [r["per_pair_s"]["median"] for r in rows]}
    for stage in rows[0]["stages_s"]:
        series[stage] = [max(r["stages_s"][stage]["median"], 1e-4) for r in rows]
    nlogn = series["per pair"][0] * n * np.log(n) / (n[0] * np.log(n[0]))
    values = np.concatenate([np.ravel(v) for v in series.values()] + [nlogn])
    lo_x, hi_x = np.log10(n.min() / 1.3), np.log10(n.max() * 1.3)
    lo_y, hi_y = np.floor(np.log10(values.min())), np.ceil(np.log10(values.max()))

    def xy(x: float, y: float) -> tuple[float, float]:
        return (left + (W - left - right) * (np.log10(x) - lo_x) / (hi_x - lo_x),
                H - bottom - (H - top - bottom) * (np.log10(y) - lo_y) / (hi_y - lo_y))  # fmt: skip

    d.rectangle([left, top, W - right, H - bottom], outline="black")
    for e in np.arange(lo_y, hi_y + 1):
        x, y = xy(10**lo_x, 10**e)
        d.line([x - 4, y, x, y], fill="black")
        d.text((x - 8, y), f"{10**e:g} s", fill="black", font=font, anchor="rm")
    for v in n:
        x, y = xy(v, 10**lo_y)
        d.line([x, y, x, y + 4], fill="black")
        d.text((x, y + 8), f"{v / 1000:.0f}k", fill="black", font=font, anchor="mt")
    palette = [(0, 0, 0), (200, 0, 0), (0, 110, 200), (0, 150, 60), (150, 90, 0), (130, 0, 160), (0, 150, 150),
               (120, 120, 120)]  # fmt: skip
    lines = [*series.items(), ("n log n", nlogn)]
    for k, (name, v) in enumerate(lines):
        colour = (160, 160, 160) if name == "n log n" else palette[k % len(palette)]
        width = 4 if name == "per pair" else 2
        pts = [xy(a, b) for a, b in zip(n, v)]
        ly = top + 20 * k + 10
        if name == "n log n":  # dashed
            for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:]):
                for t in np.arange(0, 1, 0.04):
                    d.line([x0 + (x1 - x0) * t, y0 + (y1 - y0) * t, x0 + (x1 - x0) * (t + 0.02),
                            y0 + (y1 - y0) * (t + 0.02)], fill=colour, width=width)  # fmt: skip
            d.line([W - right + 8, ly, W - right + 14, ly], fill=colour, width=width)
            d.line([W - right + 20, ly, W - right + 26, ly], fill=colour, width=width)
        else:
            d.line(pts, fill=colour, width=width)
            for x, y in pts:
                d.ellipse([x - 3, y - 3, x + 3, y + 3], fill=colour)
            d.line([W - right + 8, ly, W - right + 30, ly], fill=colour, width=width)
        d.text((W - right + 36, ly), name, fill="black", font=font, anchor="lm")
    d.text((W / 2, 18), f"features of one pair against points per scan ({sweep['sensor']}, 2 cores; slope "
           f"{sweep['exponent']:.2f})", fill="black", font=font, anchor="mm")  # fmt: skip
    d.text(((left + W - right) / 2, H - 18), "points per scan", fill="black", font=font, anchor="mm")
    img.save(path)
    return Path(path)
