"""Scene prediction and dataset builds as Ray tasks (`fact predict SCENE --ray ADDRESS`,
`fact dataset build ... --ray ADDRESS`; Ray is an optional extra: pip install '.[ray]'). docs/SCALING.md.
``ray_inputs`` and ``ray_scenes`` are what fact.predict.predict_scene and fact.learn.dataset.build_dataset take
in place of their local pools.

Prediction: the edges go out in runs of consecutive edges (they share scans, whose own-sensor visibility a worker
then computes once). A worker reads the scans from the scene folder, a path every worker sees, and computes what
the local pool computes (fact.predict.edge_inputs: the pair's features and registration drift), and writes it to
the work folder, one file per edge named by the edge, its transform and the feature settings. The driver runs the
network on them as it does for the local pool, so the predictions are the same. A rerun submits only the edges
without a file; a task whose worker dies is retried by Ray.

Dataset builds: one task per scene (simulate, register, featurise its items), writing its own shard folder under
the build's; a rerun resumes each scene from what it wrote (fact.learn.dataset).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from fact.errors import FactError

TASK_RETRIES = 3  # a task whose worker died (a crash, a lost node, the memory limit) runs again up to this often
EDGES_PER_TASK = 4


def connect(address: str):
    """The ray module, connected to the cluster at ``address`` (host:port, ray://host:port, or auto); a clear
    error where Ray is not installed or the cluster cannot be reached."""
    try:
        import ray
    except ImportError:
        raise FactError(
            "--ray needs Ray: pip install '.[ray]' (or pip install ray) on the driver and every node"
        ) from None
    if not ray.is_initialized():
        try:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise FactError(f"cannot reach the Ray cluster at {address}: {exc}") from None
    return ray


def ray_inputs(address: str, scene_dir: str | Path, work: str | Path | None = None):
    """predict_scene's ``inputs``: the edges' inputs computed by Ray tasks reading the scene from ``scene_dir``."""
    return lambda scene, predictor, edges: ray_edge_inputs(address, scene_dir, predictor, edges, work)


def ray_scenes(address: str):
    """build_dataset's ``scenes``: each scene's samples made by a Ray task."""
    return lambda cfg, todo, out: ray_scene_samples(address, cfg, todo, out)


def edge_file(work: Path, target: int, source: int, T: np.ndarray, settings: dict) -> Path:
    """The file of one edge's inputs: named by the edge, its transform (to the bit) and the feature settings."""
    h = hashlib.sha1(np.ascontiguousarray(T, dtype=np.float64).tobytes())
    h.update(json.dumps(settings, sort_keys=True, default=str).encode())
    return work / f"{target:06d}-{source:06d}-{h.hexdigest()[:16]}.npz"


def _write_edge(path: Path, f, drift: float | None) -> None:
    from fact.features.pair import PairFeatures

    arrays: dict = {"drift": np.float64(np.nan if drift is None else drift)}
    if isinstance(f, PairFeatures):
        arrays.update(coords=f.coords, features=f.features)
    else:
        arrays["reason"] = np.str_("" if f is None else f)  # "": unscorable for another reason than overlap
    _save(path, arrays)


def _save(path: Path, arrays: dict) -> None:
    """An npz written whole or not at all (a temporary name, then renamed): a killed task leaves no half file."""
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def read_edge(path: Path):
    """(PairFeatures | reason | None, drift) as fact.predict.edge_inputs returned them (only the network's input
    of the features: what scoring needs)."""
    from fact.features.pair import PairFeatures

    with np.load(path, allow_pickle=False) as z:
        drift = None if np.isnan(z["drift"]) else float(z["drift"])
        if "coords" in z:
            empty = np.zeros(0, np.int64)
            f = PairFeatures(z["coords"], z["features"], empty, empty, empty, empty, empty, empty, empty, empty)
            return f, drift
        reason = str(z["reason"])
    return (reason or None), drift


_SCENES: dict = {}  # per worker process: the scene folders it has opened (scans are read lazily)


def _edge_run(scene_dir: str, predictor, rows: list, paths: list[str]) -> int:
    """A Ray task: the inputs of a run of edges (target, source, T, kind), each written to its path."""
    from fact.io.scene import Edge, load_scene
    from fact.predict import edge_inputs

    if scene_dir not in _SCENES:
        _SCENES.clear()
        _SCENES[scene_dir] = load_scene(scene_dir)
    done = 0
    for (target, source, T, kind), path in zip(rows, paths):
        if not Path(path).exists():
            f, drift = edge_inputs(_SCENES[scene_dir], Edge(target, source, np.asarray(T), kind), predictor)
            _write_edge(Path(path), f, drift)
            done += 1
    return done


def ray_edge_inputs(address: str, scene_dir: str | Path, predictor, edges: list, work: str | Path | None = None
                    ) -> Iterator[tuple]:  # fmt: skip
    """Each edge's (features | reason | None, drift), in order, computed by Ray tasks (fact.predict.edge_inputs)
    and kept in ``work`` (default SCENE/.fact-edges): what a rerun finds there is not computed again."""
    ray = connect(address)
    scene_dir = Path(scene_dir).resolve()
    work = Path(work) if work is not None else scene_dir / ".fact-edges"
    work.mkdir(parents=True, exist_ok=True)
    settings = {**predictor.feature_options, "seed": predictor.seed}
    paths = [edge_file(work, e.target, e.source, e.T, settings) for e in edges]
    task = ray.remote(num_cpus=1, max_retries=TASK_RETRIES, retry_exceptions=False)(_edge_run)
    predictor_ref = ray.put(predictor)  # its feature settings and seed: the features are the local pool's
    runs = []
    for a in range(0, len(edges), EDGES_PER_TASK):
        todo = [k for k in range(a, min(a + EDGES_PER_TASK, len(edges))) if not paths[k].exists()]
        ref = None
        if todo:
            rows = [(edges[k].target, edges[k].source, np.asarray(edges[k].T).tolist(), edges[k].kind) for k in todo]
            ref = task.remote(str(scene_dir), predictor_ref, rows, [str(paths[k]) for k in todo])
        runs.append((a, ref))
    for a, ref in runs:
        if ref is not None:
            try:
                ray.get(ref)
            except Exception as exc:  # a task failed past its retries: what was written stays for a rerun
                raise FactError(f"a Ray task failed on edges from {a} ({type(exc).__name__}: {exc}); "
                                "run the same command again to compute only what is missing") from None  # fmt: skip
        for k in range(a, min(a + EDGES_PER_TASK, len(edges))):
            yield read_edge(paths[k])


def _write_samples(path: Path, keys: list[str], samples: list) -> None:
    from fact.learn.shards import STR_FIELDS

    made = [s for s in samples if s is not None]
    arrays = {"keys": np.array(keys, dtype=str), "made": np.array([s is not None for s in samples])}
    if made:
        arrays.update(coords=np.stack([s.coords for s in made]), features=np.stack([s.features for s in made]),
                      eps=np.array([s.eps for s in made], np.float64), label=np.array([s.label for s in made]),
                      pair=np.array([s.pair for s in made], np.int64).reshape(len(made), 2),
                      **{f: np.array([str(getattr(s, f)) for s in made], dtype=str) for f in STR_FIELDS})  # fmt: skip
    _save(path, arrays)


def _read_samples(path: Path, keys: list[str]) -> list | None:
    """A scene's samples (None where an item made none) as a task wrote them; None when the file is missing or
    holds other items."""
    from fact.learn.shards import STR_FIELDS, Sample

    if not _covers(path, keys):
        return None
    with np.load(path, allow_pickle=False) as z:
        out, m = [], 0
        for made in z["made"]:
            if not made:
                out.append(None)
                continue
            s = {f: str(z[f][m]) for f in STR_FIELDS}
            out.append(Sample(s["key"], z["coords"][m], z["features"][m], float(z["eps"][m]), int(z["label"][m]),
                              s["scene_id"], s["sensor"], tuple(int(v) for v in z["pair"][m]), s["source"]))  # fmt: skip
            m += 1
    return out


def _covers(path: Path, keys: list[str]) -> bool:
    """Whether a scene's file is there with these items (only its key list read)."""
    if not path.exists():
        return False
    with np.load(path, allow_pickle=False) as z:
        return z["keys"].tolist() == keys


def _scene_run(cfg, k: int, items: list, path: str) -> None:
    """A Ray task: the k-th scene's items (fact.learn.dataset.scene_samples), written to ``path``."""
    from fact.learn.dataset import scene_samples

    keys = [it[0] for it in items]
    if not _covers(Path(path), keys):
        _write_samples(Path(path), keys, scene_samples(cfg, k, items))


def ray_scene_samples(address: str, cfg, todo: list, out: Path) -> Iterator[list]:
    """The samples of each scene of ``todo`` ((k, name, items) as fact.learn.dataset.build_dataset lists them), in
    order, each scene a Ray task writing its samples under OUT/.ray-scenes; a scene's file is removed once the
    driver has written its shards, and a rerun reads the files it finds there instead of computing them."""
    ray = connect(address)
    work = Path(out).resolve() / ".ray-scenes"
    work.mkdir(parents=True, exist_ok=True)
    task = ray.remote(num_cpus=1, max_retries=TASK_RETRIES, retry_exceptions=False)(_scene_run)
    cfg_ref = ray.put(cfg)
    runs = []
    for k, _, items in todo:
        path = work / f"scene_{k:05d}.npz"
        keys = [it[0] for it in items]
        ref = None if _covers(path, keys) else task.remote(cfg_ref, k, items, str(path))
        runs.append((k, path, keys, ref))
    for k, path, keys, ref in runs:
        if ref is not None:
            try:
                ray.get(ref)
            except Exception as exc:  # past its retries: the scenes written stay for a rerun
                raise FactError(f"the Ray task of scene {k} failed ({type(exc).__name__}: {exc}); run the same "
                                "command again to build only what is missing") from None  # fmt: skip
        yield _read_samples(path, keys)
        path.unlink()  # the driver has written this scene's shards
