"""`fact dataset build`: simulated scenes -> registered pairs -> features, into resumable shards.

Two tasks share one builder:
- ``pcr``: the five epsilon classes. Each pair gives an 'odometry' item (the registration a mapping
  pipeline really makes: chained odometry from a constant-velocity guess with a coarse stage, the scene's
  method alternating between point-to-plane ICP and GICP; pairs several scans apart are registered from
  the chained guess; labelled by the epsilon reached, sliding failures on degenerate stretches included)
  and a 'perturbed' item (ground truth perturbed so that epsilon hits a value drawn uniformly inside a
  class drawn uniformly; half of them slide along the direction of travel, the rest about a random axis
  and direction), so that the model judges alignment, not one registration's error pattern, and every
  class gets a fair share.
- ``synthetic``: the CorAl-style ten classes (theta, e_d) = (0.01 k, 0.1 k), random sign and direction.

Scenes are generated from a seed: world style and sensor cycle over the lists given, so all styles and
both sensors appear. Items are keyed ``scene:target-source:source``; a restarted build skips done keys.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fact.children import die_with_parent
from fact.errors import FactError
from fact.features.moving import MovingRule
from fact.geometry import (
    SYNTHETIC_LEVELS,
    epsilon,
    pcr_class,
    relative,
    synthetic_perturbation,
    training_perturbation,
)
from fact.learn.shards import Sample, ShardMeta, ShardWriter, config_hash, read_meta
from fact.sensors import SENSORS
from fact.sim.worlds import STYLES

DEFAULT_SENSORS = ("hdl32", "hdl64")  # the sensors of a build that names none
BUILD_SENSORS = tuple(SENSORS)  # any preset (fact.sensors)
ODOMETRY_METHODS = ("gicp", "icp_p2l")  # alternate per scene
# Dataset-only world presets: a style name for --styles, built as a simulator style with other parameters.
WORLD_PRESETS = {
    "alley": ("urban", {"road_half_width_m": 3.0, "lane_offset_m": 0.8, "sidewalk_m": 1.2, "block_m": (25.0, 45.0),
                        "building_height_m": (4.0, 14.0), "gap_prob": 0.15, "car_density": 0.4,
                        "pole_spacing_m": 12.0, "tree_street_prob": 0.5}),  # narrow streets: most points within 6 m
    "facade": ("urban", {"facade_relief": 0.8}),  # city blocks whose facades have piers, spandrels and windows
    "houses": ("suburban", {"facade_relief": 0.8}),  # the same for suburban houses
}  # fmt: skip


@dataclass(frozen=True)
class BuildConfig:
    """What a dataset build makes; the feature settings enter the shards' config hash."""

    task: str = "pcr"
    n_scenes: int = 40
    scans_per_scene: int = 24
    gaps: tuple[int, ...] = (1, 2, 3)
    styles: tuple[str, ...] = STYLES
    sensors: tuple[str, ...] = DEFAULT_SENSORS
    seed: int = 0
    perturbed_per_pair: int = 1  # perturbed items per pair (pcr): more of them evens out the classes
    spacing_m: tuple[float, float] = (1.5, 4.5)  # range of metres between consecutive scans (KITTI's: ~0.5-1.4)
    n_samples: int = 1024
    sinkhorn_max_points: int | None = (
        64  # Sinkhorn cap per side: ~1.8x faster pairs; its effect on the values: docs/MODEL_CARD.md
    )
    max_points: int | None = None  # points kept per cloud (fact.features.pair.align_pair); None: all
    lidar_variation: bool = False  # per scene: range noise 1-3.5 cm, a per-beam range bias, more dropped returns
    sweep_realism: bool = False  # per scene: instantaneous, raw or deskewed sweeps (a third each) and actors
    drop_moving: bool = False  # the features leave out moving objects (fact.features.moving, its default rule)
    workers: int = 2

    def feature_settings(self) -> dict:
        s = {"n_samples": self.n_samples, "sinkhorn_max_points": self.sinkhorn_max_points, "version": 1}
        if self.max_points is not None:  # only when set: older builds' hash kept
            s["max_points"] = self.max_points
        if self.drop_moving:
            s["moving"] = asdict(MovingRule())
        return s


SWEEP_MODES = ("instant", "raw", "deskewed")  # sweep_realism: one revolution at once, raw as KITTI's, deskewed
ACTOR_VEHICLES_PER_KM = (0.0, 30.0)
ACTOR_PEDESTRIANS_PER_KM = (0.0, 80.0)


def scene_recipe(cfg: BuildConfig, k: int):
    """The k-th generated scene: style and sensor cycle, spacing and speed vary with the seed."""
    from fact.sensors import get_sensor
    from fact.sim.recipe import Recipe

    rng = np.random.default_rng([cfg.seed, k])
    style = cfg.styles[k % len(cfg.styles)]
    sensor = cfg.sensors[(k // len(cfg.styles)) % len(cfg.sensors)]
    rate = get_sensor(sensor).rate_hz
    speed = float(rng.uniform(6.0, 14.0))
    spacing = float(rng.uniform(*cfg.spacing_m))  # metres between consecutive scans
    every = max(1, int(round(spacing * rate / speed)))
    need = (cfg.scans_per_scene - 1) * every * speed / rate * 1.1
    world_style, params = WORLD_PRESETS.get(style, (style, {}))
    recipe = {
        "name": f"{cfg.task}-{cfg.seed}-{k:03d}-{style}-{sensor}",
        "seed": int(rng.integers(1 << 30)),
        "sensor": sensor,
        "world": {"style": world_style, "seed": int(rng.integers(1 << 30)), "length_m": need + 150.0,
                  "params": params},
        "drive": {"speed_mps": speed, "n_scans": cfg.scans_per_scene, "scan_every": every, "start_m": 20.0},
        "registration": {"loop_radius_m": 0},
    }  # fmt: skip
    if cfg.lidar_variation:  # drawn after the rest: the scene's other choices are those of a build without it
        recipe["lidar"] = {"range_noise_m": float(rng.uniform(0.01, 0.035)),
                           "beam_range_bias_m": float(rng.uniform(0.0, 0.02)),
                           "random_drop": float(rng.uniform(0.03, 0.15))}  # fmt: skip
    if cfg.sweep_realism:  # drawn last, likewise
        mode = SWEEP_MODES[int(rng.integers(len(SWEEP_MODES)))]
        recipe["lidar"] = {**recipe.get("lidar", {}), "sweep_motion": mode != "instant"}
        recipe["registration"]["deskew"] = mode == "deskewed"
        recipe["actors"] = {"vehicles_per_km": float(rng.uniform(*ACTOR_VEHICLES_PER_KM)),
                            "pedestrians_per_km": float(rng.uniform(*ACTOR_PEDESTRIANS_PER_KM))}  # fmt: skip
    return Recipe.model_validate(recipe)


# Worker state: the current scene's scans, handed to each (spawned) worker once per scene.
_SCENE: dict = {}


def _init_worker(state: dict, parent_pid: int) -> None:
    die_with_parent(parent_pid)
    _SCENE.clear()
    _SCENE.update(state)


def _item(args: tuple) -> Sample | None:
    """Estimate, label and featurise one item (runs in a worker)."""
    import torch

    from fact.features.pair import extract_pair_features
    from fact.mapping.odometry import ODOMETRY_DEFAULTS
    from fact.mapping.registration import crop_range, register

    torch.set_num_threads(1)
    key, i, j, source, seed = args
    cfg: BuildConfig = _SCENE["cfg"]
    scans, gt, sensor, odo = _SCENE["scans"], _SCENE["gt"], _SCENE["sensor"], _SCENE["odometry"]
    rng = np.random.default_rng(seed)
    T_true = relative(gt[i], gt[j])
    src, tgt = scans[j].points, scans[i].points
    if source == "odometry":
        T_est = relative(odo[i], odo[j])  # the chained estimate, re-registered when the scans are not adjacent
        if j - i > 1:
            T_est = register(crop_range(src, sensor), crop_range(tgt, sensor), T_est, _SCENE["method"],
                             **ODOMETRY_DEFAULTS.get(_SCENE["method"], {})).T  # fmt: skip
    elif source == "perturbed":
        T_est = training_perturbation(T_true, src, rng)
    else:
        level = int(rng.integers(len(SYNTHETIC_LEVELS)))
        T_est = T_true @ synthetic_perturbation(*SYNTHETIC_LEVELS[level], rng)
    eps = epsilon(src, T_true, T_est)
    label = level if source == "synthetic" else int(pcr_class(eps))
    try:
        f = extract_pair_features(tgt, src, T_est, sensor, n_samples=cfg.n_samples, seed=rng,
                                  sinkhorn_max_points=cfg.sinkhorn_max_points, max_points=cfg.max_points,
                                  moving=cfg.feature_settings().get("moving"), workers=1)  # fmt: skip
    except FactError:  # a pair without co-visible points yields no sample
        return None
    return Sample(key, f.coords, f.features, eps, label, _SCENE["scene_id"], sensor.name, (i, j), source)


def _odometry(scans, sensor, method: str, start: np.ndarray, times: np.ndarray | None = None) -> np.ndarray:
    """The chained odometry's poses; with ``times``, scans with per-point times are deskewed as it goes."""
    from fact.mapping.odometry import estimate_odometry

    return estimate_odometry(scans, sensor, method, start_pose=start, progress=False, times=times)[0]


def item_seed(key: str, seed: int) -> int:
    """A seed of its own for every item key (stable across runs and machines).

    Shards built before commit 9eda7ca (2026-12-15; pcr_v2, pcr_v3) used the byte sum of the key, under which
    about half of a scene's items shared a seed with another (e.g. pairs 1-12 and 2-11) and drew the same
    perturbation.
    """
    return int.from_bytes(hashlib.sha256(f"{seed}:{key}".encode()).digest()[:8], "little")


def scene_items(cfg: BuildConfig, scene_id: str, n_scans: int) -> list[tuple]:
    """(key, target, source, kind, seed) of every item of one scene."""
    if cfg.task == "pcr":  # (kind, key suffix): the first perturbed item keeps the plain key
        kinds = [("odometry", "odometry")] + [
            ("perturbed", f"perturbed{n or ''}") for n in range(cfg.perturbed_per_pair)
        ]
    else:
        kinds = [("synthetic", "synthetic")]
    items = []
    for gap in cfg.gaps:
        for i in range(n_scans - gap):
            for kind, suffix in kinds:
                key = f"{scene_id}:{i}-{i + gap}:{suffix}"
                items.append((key, i, i + gap, kind, item_seed(key, cfg.seed)))
    return items


# Build options that decide what the k-th scene is: a resumed build must keep them (more scenes, gaps or
# perturbed items per pair extend a build; the feature settings are checked by the shards' config hash).
SCENE_OPTIONS = ("seed", "styles", "sensors", "scans_per_scene", "spacing_m", "lidar_variation", "sweep_realism")


def check_resume(cfg: BuildConfig, out: str | Path) -> None:
    """Refuse to resume a folder built with other scene options (its scenes would differ under the same names)."""
    if not (Path(out) / "meta.json").exists():
        return
    old = read_meta(out).extra.get("build")
    if old is None:
        return
    plain = lambda c: json.loads(json.dumps(c.__dict__))  # noqa: E731  tuples as the stored lists
    new, default = plain(cfg), plain(BuildConfig())
    differ = [k for k in SCENE_OPTIONS if old.get(k, default[k]) != new[k]]
    if differ:
        was = ", ".join(f"{k} {old.get(k, default[k])} (now {new[k]})" for k in differ)
        raise FactError(
            f"this folder was built with {was}; resume with the same options or build into a new folder", out
        )


def scene_state(cfg: BuildConfig, k: int, odometry=None) -> dict:
    """What the items of the k-th scene are made from: its scans (deskewed by the estimated motion where the recipe
    says so, as a mapping pipeline hands them on), ground truth, sensor and chained odometry. ``odometry(f, *args)``
    runs the odometry (the local build runs it in a spawned process; default here)."""
    from fact.mapping.odometry import deskew_scans
    from fact.sensors import get_sensor
    from fact.sim.simulate import simulate_scans

    rec = scene_recipe(cfg, k)
    scene = simulate_scans(rec, progress=False)
    sensor, method = get_sensor(rec.sensor), ODOMETRY_METHODS[k % len(ODOMETRY_METHODS)]
    deskew = rec.registration.deskew and rec.effects().sweep_motion
    odo, scans = None, list(scene.scans)
    if cfg.task == "pcr" or deskew:
        times = scene.timestamps if deskew else None
        odo = (odometry or (lambda f, *a: f(*a)))(_odometry, scans, sensor, method, scene.gt_poses[0], times)
    if deskew:
        scans = deskew_scans(scans, odo, scene.timestamps)
    return dict(cfg=cfg, scans=scans, gt=scene.gt_poses, sensor=sensor, scene_id=rec.name, odometry=odo,
                method=method)  # fmt: skip


def _shard_meta(cfg: BuildConfig) -> ShardMeta:
    from fact.features.local import FEATURE_NAMES

    return ShardMeta(cfg.task, FEATURE_NAMES, 2 * cfg.n_samples, config_hash(cfg.feature_settings()),
                     extra={"build": dict(cfg.__dict__), "feature_settings": cfg.feature_settings()})  # fmt: skip


FLUSH_EVERY = 64  # samples a shard holds: a kill mid-scene loses at most those since the last one


def build_dataset(cfg: BuildConfig, out: str | Path, progress: bool = True, scenes=None) -> dict:
    """Build (or resume) a shard folder; returns the class histogram of everything written so far. The scenes'
    samples come from the local pool, or from ``scenes(cfg, todo, out)``, an iterator of each scene's in order
    (fact.cluster.ray_scenes: Ray tasks); the shards are the same."""
    check_resume(cfg, out)
    with ShardWriter(out, _shard_meta(cfg), shard_size=FLUSH_EVERY) as writer:
        todo = []
        for k in range(cfg.n_scenes):
            name = scene_recipe(cfg, k).name
            items = [it for it in scene_items(cfg, name, cfg.scans_per_scene) if it[0] not in writer]
            if items:
                todo.append((k, name, items))
        results = _local_scene_samples(cfg, todo, progress) if scenes is None else scenes(cfg, todo, Path(out))
        # results first: its generator runs to its end (a Ray run then removes the last scene's file)
        for samples, (_, _, items) in tqdm(zip(results, todo), total=len(todo), desc="scenes", unit="scene",
                                           disable=not progress):  # fmt: skip
            for it, sample in zip(items, samples):  # written as they come: a kill mid-scene keeps the shards
                if sample is None:
                    writer.skip(it[0])
                else:
                    writer.append(sample)
            writer.flush()
    return class_histogram(out)


def _local_scene_samples(cfg: BuildConfig, todo: list, progress: bool) -> Iterator[Iterator[Sample | None]]:
    """Each scene's samples (None: no sample), the items on the local process pool."""
    # Spawned, not forked: a child forked from a process that has run OpenMP (small_gicp, torch) can hang.
    ctx = mp.get_context("spawn")

    def in_process(f, *args):
        with _pool(1, ctx) as ex:
            return ex.submit(f, *args).result()

    def on_pool(state: dict, items: list) -> Iterator[Sample | None]:
        with _pool(cfg.workers, ctx, initializer=_init_worker, initargs=(state, os.getpid())) as ex:
            yield from ex.map(_item, items, chunksize=2)

    for k, name, items in todo:
        yield tqdm(on_pool(scene_state(cfg, k, in_process), items), total=len(items), desc=name, unit="pair",
                   leave=False, disable=not progress)  # fmt: skip


def scene_samples(cfg: BuildConfig, k: int, items: list) -> list[Sample | None]:
    """The items of the k-th scene made in this process, one after the other (a Ray task's work)."""
    _SCENE.clear()
    _SCENE.update(scene_state(cfg, k))
    try:
        return [_item(it) for it in items]
    finally:
        _SCENE.clear()


@contextmanager
def _pool(workers: int, ctx, **kw) -> Iterator[ProcessPoolExecutor]:
    """Worker processes that fail the build when one dies (multiprocessing.Pool waits forever); queued work is
    dropped on the way out, and what was written stays for a resumed build."""
    ex = ProcessPoolExecutor(workers, mp_context=ctx, **kw)
    try:
        yield ex
    except BrokenProcessPool:
        raise FactError("a dataset worker died (a crash, or the memory limit); run the same command again to "
                        "resume from the written shards") from None  # fmt: skip
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


def class_histogram(root: str | Path) -> dict:
    """Counts per class and per source over a shard folder."""
    from fact.learn.shards import load_shard, read_meta, shard_files

    n = read_meta(root).n_classes
    counts = np.zeros(n, np.int64)
    by_source: dict[str, np.ndarray] = {}
    for path in shard_files(root):
        z = load_shard(path)
        counts += np.bincount(z["label"], minlength=n)
        for s in np.unique(z["source"]):
            m = z["source"] == s
            by_source[str(s)] = by_source.get(str(s), np.zeros(n, np.int64)) + np.bincount(z["label"][m], minlength=n)
    return {"total": counts.tolist(), **{k: v.tolist() for k, v in by_source.items()}}


def styles_sensors(values: str, default: tuple[str, ...], allowed: tuple[str, ...] | None = None) -> tuple[str, ...]:
    """A comma list from the CLI, or the default; names outside ``allowed`` are refused."""
    chosen = tuple(v for v in values.split(",") if v) or default
    unknown = [v for v in chosen if allowed is not None and v not in allowed]
    if unknown:
        raise FactError(f"unknown {', '.join(unknown)}; choose from {', '.join(allowed)}")
    return chosen
