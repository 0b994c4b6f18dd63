"""The paper's experiments on the project's data, FACT beside its baselines on the same pairs (`fact eval` with no
scenes; the tables and figures: fact.eval.tables, fact.eval.report).

Sets (recipes simulated into the scene cache; with ``quick`` each truncated to a few scans):
- registered: the held-out drives of `make eval` (scenes/eval/*.yaml and the demo), each edge at its GICP estimate;
- errors: the held-out errors-of-every-class drives (scenes/eval/errors, first draws);
- validation: every other drive of scenes/val (errors of every class, seeds no evaluation uses; fact calibrate's
  too), never scored: CorAl's settings and every classical method's thresholds are tuned on these, so that each
  baseline is at its best without seeing the test pairs;
- synthetic: pairs of the registered and errors drives at their true transform and perturbed by CorAl's levels
  (the paper's Table 1), and likewise on the validation drives;
- real: errors of every class injected into the real pairs of scenes/real (fact.eval.probe).

A row is one (pair, transform): its truth and every method's measurement (FACT's probabilities, the regression
network's epsilon, CorAl's features at the settings asked, the registration residuals and whole-cloud distances).
Rows are kept per scene in WORK/rows (JSON lines, keyed by what made them), so an interrupted run resumes.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from fact.baselines.coral import MANY_PAIRS_MAX_POINTS, RADIUS_BOUNDS_M, REJECT_SHARES, CoralSettings, grid_features
from fact.errors import FactError, InsufficientOverlap
from fact.geometry import SYNTHETIC_LEVELS, epsilon, pcr_class, relative, synthetic_perturbation
from fact.io.scene import Scene, load_scene

ROOT = Path(__file__).resolve().parents[2]
TABLE1_LEVELS = (1, 3)  # (theta, e_d) = (0.01, 0.1) and (0.03, 0.3): the paper's Table 1
TABLE3_SENSOR = "hdl64"  # the paper's Table 3: KITTI's sensor, I0 and I1 merged
CORAL_POINTS = MANY_PAIRS_MAX_POINTS  # points per cloud whose CorAl neighbourhoods are measured
SINKHORN_POINTS = 1000  # points per cloud of the whole-cloud Sinkhorn divergence (the default's 2000 halved)


@dataclass(frozen=True)
class RealPair:
    """A real pair the user trusts (scenes/real): files, transform and sensor preset."""

    name: str
    target: str
    source: str
    transform: str
    sensor: str


REAL_PAIRS = (
    RealPair("hdl32_pair", "scenes/real/hdl32_pair/target.ply", "scenes/real/hdl32_pair/source.ply",
             "scenes/real/hdl32_pair/T_target_source.txt", "hdl32"),
    RealPair("os128_street", "scenes/real/os128_street/scan_0.ply", "scenes/real/os128_street/scan_1.ply",
             "scenes/real/os128_street/T_0_1.txt", "os128"),
)  # fmt: skip


@dataclass(frozen=True)
class Plan:
    """What one evaluation measures: the recipes of each set and how much of each."""

    registered: tuple[str, ...]
    errors: tuple[str, ...]
    validation: tuple[str, ...]
    n_scans: int | None = None  # recipes truncated to this many scans (None: as written)
    edges_per_scene: int = 30  # a seeded subset of each scene's edges
    synthetic_per_scene: int = 8  # pairs of each scene measured at levels 0 and TABLE1_LEVELS
    real_per_class: int = 10  # injected errors of each class per real pair
    seed: int = 0

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:10]


def _recipes(folder: str, exclude: tuple[str, ...] = ()) -> tuple[str, ...]:
    paths = sorted((ROOT / folder).glob("*.yaml"))
    return tuple(str(p.relative_to(ROOT)) for p in paths if not p.name.startswith(exclude))


def full_plan() -> Plan:
    return Plan(registered=(*_recipes("scenes/eval"), "factviz/demo.yaml"),
                errors=_recipes("scenes/eval/errors", exclude=("confirm_", "third_")),
                validation=_recipes("scenes/val")[::2])  # fmt: skip


def quick_plan() -> Plan:
    """Small subsets of every set (minutes on 2 cores): for checking that every table is produced."""
    full = full_plan()
    return Plan(registered=full.registered[:2], errors=full.errors[:2], validation=full.validation[:2], n_scans=8,
                edges_per_scene=5, synthetic_per_scene=3, real_per_class=2)  # fmt: skip


# ---- scenes ------------------------------------------------------------------------------------------------
def scene_root(recipe: str, n_scans: int | None, work: Path, cache: Path | None = None) -> Path:
    """The simulated scene of a recipe (cached); truncated to n_scans through a copy of the recipe in WORK."""
    from fact.sim.cache import cached_scene

    path = ROOT / recipe
    if n_scans is not None:
        doc = yaml.safe_load(path.read_text())
        doc["name"] = f"{doc['name']}-first{n_scans}"
        doc["drive"]["n_scans"] = min(int(doc["drive"]["n_scans"]), n_scans)
        path = work / "recipes" / f"{Path(recipe).stem}-first{n_scans}.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return cached_scene(path, cache)


# ---- measuring rows ----------------------------------------------------------------------------------------
@dataclass
class Models:
    """The models every row is measured with (a Predictor each; None: not measured)."""

    pcr: object | None
    regression: object | None = None
    synthetic: object | None = None
    finetuned: object | None = None  # fine-tuned for one sensor (Table 3): scored on that sensor's drives only

    def ids(self) -> dict[str, str | None]:
        return {k: (None if p is None else p.model_id) for k, p in vars(self).items()}


@dataclass(frozen=True)
class Item:
    """One (pair, transform) to measure: an edge at its estimate, or a pair at a synthetic level."""

    key: str
    target: int
    source: int
    kind: str  # "edge" or "synthetic"
    edge_kind: str = ""
    level: int = 0
    T: tuple = field(default=(), compare=False)


_JOB: dict = {}


def scene_items(scene: Scene, plan: Plan, rng_seed: int, synthetic: bool) -> list[Item]:
    """A seeded subset of the scene's edges at their estimates and, with ``synthetic``, pairs of that subset at
    their true transform perturbed to level 0 and each of TABLE1_LEVELS."""
    rng = np.random.default_rng(rng_seed)
    order = rng.permutation(len(scene.edges))
    items = []
    for k in sorted(order[: plan.edges_per_scene]):
        e = scene.edges[k]
        items.append(Item(f"edge:{e.target}-{e.source}:{e.kind}", e.target, e.source, "edge", e.kind,
                          T=tuple(np.asarray(e.T).ravel())))  # fmt: skip
    if synthetic and scene.gt_poses is not None:
        for k in sorted(order[: plan.synthetic_per_scene]):
            e = scene.edges[k]
            T_true = relative(scene.gt_poses[e.target], scene.gt_poses[e.source])
            for level in (0, *TABLE1_LEVELS):
                T = T_true @ synthetic_perturbation(*SYNTHETIC_LEVELS[level], rng)
                items.append(Item(f"synthetic:{e.target}-{e.source}:{level}", e.target, e.source, "synthetic",
                                  e.kind, level, tuple(T.ravel())))  # fmt: skip
    return items


def _features(predictor, target, source, T, sensor):
    """A predictor's features of the pair (one thread), or None where the pair cannot be scored."""
    try:
        return predictor.features(target, source, T, sensor, workers=1)
    except (InsufficientOverlap, FactError):
        return None


def _json_safe(x):
    """Infinities and NaN (no inlier, no overlap) as null, numpy scalars as Python's, through dicts and lists."""
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    return x


def _pair(item: Item) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    scene = _JOB["scene"]
    T = np.asarray(item.T, np.float64).reshape(4, 4)
    return scene.scans[item.target].points, scene.scans[item.source].points, T


def measure_baselines(item: Item) -> dict:
    """The item's truth and every baseline's measurement (runs in a worker; the scene and CorAl grid in _JOB)."""
    from fact.baselines.cloud_metrics import cloud_distances
    from fact.baselines.residuals import residuals
    from fact.mapping.registration import crop_range

    scene, coral = _JOB["scene"], _JOB["coral"]
    target, source, T = _pair(item)
    eps = float(epsilon(source, relative(scene.gt_poses[item.target], scene.gt_poses[item.source]), T))
    row = {"key": item.key, "kind": item.kind, "edge_kind": item.edge_kind, "pair": [item.target, item.source],
           "sensor": scene.sensor.name, "epsilon_m": eps, "true_class": int(pcr_class(eps))}  # fmt: skip
    if item.kind == "synthetic":
        row["level"] = item.level
    try:
        grid = grid_features(target, source, T, scene.sensor, *coral, max_points=CORAL_POINTS)
        row["coral"] = {k: [c.h_joint, c.h_sep, c.overlap_share, c.enough_overlap] for k, c in grid.items()}
    except FactError:
        row["coral"] = None
    if item.kind == "edge":
        tgt, src = crop_range(target[:, :3], scene.sensor), crop_range(source[:, :3], scene.sensor)
        r = residuals(tgt, src, T)
        d = cloud_distances(tgt, src, T, sinkhorn_points=SINKHORN_POINTS)
        row.update(fitness=r.fitness, point_rmse=r.point_rmse, plane_rmse=r.plane_rmse, gicp_rmse=r.gicp_rmse,
                   chamfer_m=d.chamfer_m, hausdorff_m=d.hausdorff_m, sinkhorn=d.sinkhorn)  # fmt: skip
    return _json_safe(row)


# Which model scores which items: the five-class ones the edges, the ten-level one the synthetic pairs.
SCORED_KIND = {"pcr": "edge", "regression": "edge", "synthetic": "synthetic", "finetuned": "edge"}
SCORED_SENSOR = {"finetuned": TABLE3_SENSOR}  # models scored on one sensor's drives only


def model_outputs(item: Item) -> dict:
    """{"key", name: output} of every model _JOB["models"] names (one feature extraction: they share their feature
    settings): probabilities, the regressed epsilon, or None where the pair cannot be scored (runs in a worker)."""
    import torch

    from fact.learn.infer import regressed_epsilon

    torch.set_num_threads(1)
    group = _JOB["models"]
    f = _features(group[0][1], *_pair(item), _JOB["scene"].sensor)
    row = {"key": item.key}
    for name, predictor in group:
        if f is None:
            row[name] = None
        elif predictor.loaded.config.head == "regression":
            row[name] = float(regressed_epsilon(predictor.loaded, f.coords[None], f.features[None], predictor.seed)[0])
        else:
            row[name] = [float(p) for p in predictor.pair_probabilities([f])[0]]
    return row


def _read_rows(path: Path) -> dict[str, dict]:
    """The rows of a JSON-lines file by key (a line cut by a kill is dropped: measured again)."""
    done = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                r = json.loads(line)
                done[r["key"]] = r
            except (json.JSONDecodeError, KeyError):
                continue
    return done


def _measured(path: Path, items: list[Item], job, what: str, workers: int, progress: bool) -> dict[str, dict]:
    """job(item) of every item not yet in the file at ``path``, appended to it as it comes; all rows by key."""
    done = _read_rows(path)
    todo = [it for it in items if it.key not in done]
    if todo:
        path.parent.mkdir(parents=True, exist_ok=True)
        ctx = multiprocessing.get_context("fork")  # workers inherit the scene and the loaded models
        with open(path, "a") as fh, ProcessPoolExecutor(max(1, workers), mp_context=ctx) as ex:
            for row in tqdm(ex.map(job, todo), total=len(todo), desc=what, unit="pair", disable=not progress):
                fh.write(json.dumps(row) + "\n")
                fh.flush()
                done[row["key"]] = row
    return done


def _tag(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:10]


def model_groups(models: Models, sensor: str) -> list[tuple[str, list]]:
    """(item kind, [(name, predictor)...]) for a scene of this sensor: the models that score the same items with
    the same features together (one extraction), those for another sensor left out."""
    groups: dict[tuple, list] = {}
    for name, predictor in vars(models).items():
        if predictor is not None and SCORED_SENSOR.get(name, sensor) == sensor:
            key = (SCORED_KIND[name], json.dumps(predictor.ready().feature_options, sort_keys=True))
            groups.setdefault(key, []).append((name, predictor))
    return [(kind, group) for (kind, _), group in groups.items()]


def measure_scene(root: Path, set_name: str, plan: Plan, models: Models, coral: tuple, work: Path,
                  workers: int = 2, progress: bool = True) -> list[dict]:  # fmt: skip
    """The rows of one scene. The baselines' measurements and each model's outputs are kept apart in WORK/rows
    (by plan and CorAl grid, by model id), so a new model is measured alone and an interrupted run resumes."""
    scene = load_scene(root)
    if scene.gt_poses is None:
        raise FactError("scene has no ground truth to evaluate against", root)
    seed = int.from_bytes(hashlib.sha256(f"{plan.seed}:{scene.name}".encode()).digest()[:4], "little")
    items = scene_items(scene, plan, seed, synthetic=True)
    rows_dir = work / "rows" / f"{set_name}-{scene.name}-{plan.digest()}"
    _JOB.update(scene=scene, coral=coral)
    try:
        rows = _measured(rows_dir / f"baselines-{_tag(coral)}.jsonl", items, measure_baselines,
                         f"{set_name} {scene.name}", workers, progress)  # fmt: skip
        for kind, group in model_groups(models, scene.sensor.name):
            _JOB["models"] = group
            mine = [it for it in items if it.kind == kind]
            names = "+".join(f"{n}-{p.model_id}" for n, p in group)
            out = _measured(rows_dir / f"{names}.jsonl", mine, model_outputs, f"{set_name} {scene.name} {names}",
                            workers, progress)  # fmt: skip
            for k, r in out.items():
                rows[k].update({n: r[n] for n, _ in group})
    finally:
        _JOB.clear()
    return [{**rows[it.key], "set": set_name, "scene": scene.name} for it in items]


def coral_grid(settings: list[str] | None = None) -> tuple:
    """(radius bounds, reject shares) to measure: the whole grid, or those of the named settings."""
    if settings is None:
        return (RADIUS_BOUNDS_M, REJECT_SHARES)
    picked = [CoralSettings(*_parse_setting(s)) for s in settings]
    return (tuple(sorted({(s.r_min_m, s.r_max_m) for s in picked})), tuple(sorted({s.reject_share for s in picked})))


def _parse_setting(name: str) -> tuple[float, float, float]:
    r, q = name.split("_q")
    lo, hi = r[1:].split("-")
    return float(lo), float(hi), float(q)


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))


# ---- the whole evaluation ------------------------------------------------------------------------------------
def probe_real(pair: RealPair, plan: Plan, predictor, work: Path, progress: bool = True) -> dict:
    """fact.eval.probe on one real pair with every baseline (cross-validated on its pairs); cached in WORK."""
    from fact.eval.probe import probe_pair
    from fact.io.pointcloud import read_scan
    from fact.io.transform import read_transform
    from fact.sensors import get_sensor

    path = work / "real" / f"{pair.name}-{predictor.model_id}-{plan.real_per_class}-{plan.seed}.json"
    if path.is_file():
        return json.loads(path.read_text())
    doc = probe_pair(read_scan(ROOT / pair.target).points, read_scan(ROOT / pair.source).points,
                     read_transform(ROOT / pair.transform), get_sensor(pair.sensor), predictor.ready(),
                     per_class=plan.real_per_class, seed=plan.seed, baselines=True, progress=progress,
                     measure_options={"coral_points": CORAL_POINTS, "sinkhorn_points": SINKHORN_POINTS})  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc))
    return doc


def run_experiments(plan: Plan, models: Models, work: Path, *, cache: Path | None = None,
                    workers: int | None = None, progress: bool = True, log=print) -> dict:  # fmt: skip
    """Measure every set of the plan and compute the report's tables (a JSON-ready dict)."""
    import time

    from fact.eval import tables

    workers = workers or default_workers()
    seconds, t0 = {}, time.perf_counter()

    def measured(set_name: str, recipes: tuple[str, ...], coral: tuple, scored: Models) -> list[dict]:
        t, rows = time.perf_counter(), []
        for recipe in recipes:
            log(f"{set_name}: {recipe}")
            root = scene_root(recipe, plan.n_scans, work, cache)
            rows += measure_scene(root, set_name, plan, scored, coral, work, workers, progress)
        seconds[set_name] = round(time.perf_counter() - t, 1)
        return rows

    val = measured("validation", plan.validation, coral_grid(), Models(None))  # tunes the baselines only
    tuned = tables.tuned_settings(val, TABLE1_LEVELS)
    test_coral = coral_grid(sorted({t["setting"] for t in tuned.values()})) if tuned else coral_grid()
    test = measured("registered", plan.registered, test_coral, models) + measured(
        "errors", plan.errors, test_coral, models
    )
    t = time.perf_counter()
    real = {p.name: probe_real(p, plan, models.pcr, work, progress) for p in REAL_PAIRS}
    seconds["real"] = round(time.perf_counter() - t, 1)

    five = {}
    for name, rows in (("registered", [r for r in test if r["set"] == "registered"]),
                       ("errors", [r for r in test if r["set"] == "errors"]), ("all", test)):  # fmt: skip
        preds, chosen = tables.five_class_predictions(val, rows, tuned)
        true = np.array([r["true_class"] for r in rows if r["kind"] == "edge"])
        five[name] = {m: tables.method_figures(true, p) for m, p in preds.items()}
    five["chosen"] = chosen  # what the classical methods chose on the validation drives (the same for every set)
    five_setting = tuned.get("five_class", {}).get("setting")
    edge_rows = [r for r in test if r["kind"] == "edge"]
    seconds["total"] = round(time.perf_counter() - t0, 1)
    return {
        "plan": asdict(plan),
        "models": {k: None if p is None else {"name": p.name, "model_id": p.model_id} for k, p in vars(models).items()},
        "sizes": {s: {"scenes": len({r["scene"] for r in rows}), "edges": sum(r["kind"] == "edge" for r in rows),
                      "synthetic": sum(r["kind"] == "synthetic" for r in rows)}
                  for s, rows in (("validation", val), ("registered", [r for r in test if r["set"] == "registered"]),
                                  ("errors", [r for r in test if r["set"] == "errors"]))},
        "coral_points": CORAL_POINTS,
        "tuned": tuned,
        "table1": tables.table1(val, test, tuned, TABLE1_LEVELS),
        "five_class": five,
        "collapsed_hdl64": tables.collapsed(test, TABLE3_SENSOR),
        "correlation": {"errors": tables.correlations([r for r in test if r["set"] == "errors"], five_setting),
                        "all": tables.correlations(test, five_setting)},
        "cloud_metrics": [{k: r.get(k) for k in ("epsilon_m", "true_class", "chamfer_m", "hausdorff_m", "sinkhorn",
                                                  "set")} for r in edge_rows],
        "real": {name: {k: d[k] for k in ("model", "model_id", "sensor", "per_class", "metrics", "classical",
                                          "baselines") if k in d} for name, d in real.items()},
        "seconds": seconds,
    }  # fmt: skip
