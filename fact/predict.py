"""Scoring edges with a trained model: one pair (the viewer's API) or a whole scene (`fact predict`).

torch and the feature code load on first use (Predictor.loaded, the functions that extract): the viewer opens a
scene and draws it without them, seconds sooner.
"""

from __future__ import annotations

import hashlib
import multiprocessing as mp
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from fact.children import die_with_parent
from fact.errors import FactError, InsufficientOverlap
from fact.io.scene import Edge, Scene
from fact.learn.modelfile import model_id, weights_file
from fact.sensors import SensorModel
from fact.verdicts import EdgePrediction, Scored, Unscorable, summarise

if TYPE_CHECKING:
    from fact.features.pair import PairFeatures
    from fact.learn.weights import LoadedModel


def _torch_threads(n: int) -> None:
    import torch

    torch.set_num_threads(n)


# A pair is judged only where FPS draws each co-visible point at most this many times: fewer co-visible points
# than n_samples / COVISIBLE_REPEATS in a cloud is "insufficient overlap" (the network never saw such inputs).
COVISIBLE_REPEATS = 2


class Predictor:
    """A loaded model that scores pairs; keep one and call it after every edit (no reload).

    ``threads`` sets torch's intra-op threads (default 1: one forward takes ~0.2 s; with 2 threads next to
    busy feature workers torch's spinning threads made it ~20x slower here). None leaves torch's setting.
    A model named by path or name is found at once and loaded on first use; ``task`` (e.g. "pcr") is then
    checked (FactError on a model of another task).
    """

    def __init__(self, model: str | Path | LoadedModel = "pcr", *, threads: int | None = 1, seed: int = 0,
                 task: str | None = None):  # fmt: skip
        self.seed, self.threads, self.task = seed, threads, task
        self._lock = threading.Lock()
        if isinstance(model, (str, Path)):  # the file is found now, loaded (torch) on first use
            self.path: Path | None = weights_file(model)
            self.name, self._loaded = str(model), None
            self._model_id = model_id(self.path.read_bytes())
        else:
            self.path, self.name, self._loaded = None, model.meta.get("name", "model"), model
            self._model_id = model.model_id
            if threads:
                _torch_threads(threads)

    def __getstate__(self) -> dict:  # a Ray task's copy (fact.cluster): loaded, without the lock
        return {**self.__dict__, "_loaded": self.loaded, "_lock": None}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state, _lock=threading.Lock())

    @property
    def loaded(self) -> LoadedModel:
        """The network and its metadata (fact.learn.weights.load_model), loaded on the first call."""
        if self._loaded is not None:  # no lock once loaded (forked workers copy it as it is)
            return self._loaded
        with self._lock:
            if self._loaded is None:
                from fact.learn.weights import load_model

                loaded = load_model(self.path, task=self.task)
                if loaded.model_id != self._model_id:  # what was checked against it (predictions.json) is stale
                    raise FactError(f"the weights file changed since it was named (id {self._model_id}, now "
                                    f"{loaded.model_id}); restart to use the new weights", self.path)  # fmt: skip
                self._loaded = loaded
                if self.threads:
                    _torch_threads(self.threads)
            return self._loaded

    def ready(self) -> Predictor:
        """Load the model and import the feature code now: before forking workers (they inherit both), or in
        the background of a viewer that opened without them."""
        import fact.features.pair  # noqa: F401

        _ = self.loaded
        return self

    @property
    def model_id(self) -> str:
        """Hash of the weights file: tells predictions of two versions of one model name apart."""
        return self._model_id

    @property
    def n_points(self) -> int:
        return self.loaded.config.npoints

    @property
    def feature_options(self) -> dict:
        """extract_pair_features' options from the feature settings the weights store (samples, Sinkhorn cap,
        cloud cap, moving-object rule) and the insufficient-overlap rule."""
        settings = self.loaded.meta.get("feature_settings") or {}
        n = settings.get("n_samples", 1024)
        options = {"n_samples": n, "min_covisible": max(1, n // COVISIBLE_REPEATS),
                   "sinkhorn_max_points": settings.get("sinkhorn_max_points"), "max_points": settings.get("max_points")}  # fmt: skip
        if settings.get("moving") is not None:  # only when set: feature-cache keys of models without it kept
            options["moving"] = settings["moving"]
        return options

    def features(self, target_pts, source_pts, T: np.ndarray, sensor: SensorModel, workers: int = 2) -> PairFeatures:
        """The pair's network input and diagnostics."""
        from fact.features.pair import extract_pair_features

        return extract_pair_features(target_pts, source_pts, T, sensor, seed=self.seed, workers=workers,
                                     **self.feature_options)  # fmt: skip

    def probabilities(self, coords: np.ndarray, features: np.ndarray) -> np.ndarray:
        """(n, n_classes) class probabilities of network inputs, coords (n, 2m, 3) and features (n, 2m, 8)
        (fact.learn.infer.class_probabilities)."""
        from fact.learn.infer import class_probabilities

        return class_probabilities(self.loaded, coords, features, self.seed)

    def pair_probabilities(self, feats: list[PairFeatures]) -> np.ndarray:
        """(n, n_classes) class probabilities of featurised pairs."""
        return self.probabilities(np.stack([f.coords for f in feats]), np.stack([f.features for f in feats]))

    def score_pair(self, target_pts, source_pts, T: np.ndarray, sensor: SensorModel) -> tuple[np.ndarray, PairFeatures]:
        """Class probabilities of one registered pair, and its features for display."""
        f = self.features(target_pts, source_pts, T, sensor)
        return self.pair_probabilities([f])[0], f

    def score_edge(self, scene: Scene, edge: Edge, T: np.ndarray | None = None) -> EdgePrediction:
        """Score one edge of a scene (optionally with another estimate T)."""
        probs, _ = self.score_pair(scene.scans[edge.target].points, scene.scans[edge.source].points,
                                   edge.T if T is None else T, scene.sensor)  # fmt: skip
        return summarise(probs, edge.target, edge.source, edge.kind)


_JOB: dict = {}


def features_or_reason(scene: Scene, e: Edge, predictor: Predictor) -> PairFeatures | str | None:
    """An edge's features (one thread), or why it has insufficient overlap, or None where it cannot be scored
    otherwise."""
    _torch_threads(1)
    try:
        return predictor.features(scene.scans[e.target].points, scene.scans[e.source].points, e.T, scene.sensor,
                                  workers=1)  # fmt: skip
    except InsufficientOverlap as exc:
        return str(exc)
    except FactError:
        return None


def edge_inputs(scene: Scene, e: Edge, predictor: Predictor) -> tuple[PairFeatures | str | None, float | None]:
    """What scoring an edge needs from its scans: features_or_reason, and the registration drift (None where the
    registration fails). The local pool's job and a Ray task's (fact.cluster)."""
    from fact.mapping.evidence import registration_drift
    from fact.mapping.registration import crop_range

    try:
        drift = registration_drift(crop_range(scene.scans[e.source].points, scene.sensor),
                                   crop_range(scene.scans[e.target].points, scene.sensor), e.T, num_threads=1)  # fmt: skip
    except FactError:
        drift = None
    return features_or_reason(scene, e, predictor), drift


def _features_job(k: int) -> PairFeatures | None:
    from fact.features.pair import PairFeatures

    f = features_or_reason(_JOB["scene"], _JOB["edges"][k], _JOB["predictor"])
    return f if isinstance(f, PairFeatures) else None


def _edge_job(k: int) -> tuple[PairFeatures | str | None, float | None]:
    return edge_inputs(_JOB["scene"], _JOB["edges"][k], _JOB["predictor"])


def predict_scene(scene: Scene, predictor: Predictor, *, edges: list[Edge] | None = None, workers: int | None = None,
                  progress: bool = True, batch: int = 8, callback=None, inputs=None) -> list[Scored]:  # fmt: skip
    """Score edges (default all) of a scene, features and registration drift in parallel over the cores, or by
    ``inputs(scene, predictor, edges)``, an iterator of each edge's edge_inputs in order (fact.cluster.ray_inputs:
    Ray tasks); Unscorable where the pair has insufficient overlap, None where it cannot be scored otherwise."""
    from fact.features.pair import PairFeatures

    edges = scene.edges if edges is None else edges
    workers = workers or min(2, os.cpu_count() or 1)
    out: list[Scored] = [None] * len(edges)
    pending: list[tuple[int, PairFeatures, float | None]] = []

    def flush() -> None:
        if pending:
            probs = predictor.pair_probabilities([f for _, f, _ in pending])
            for (k, _, drift), p in zip(pending, probs):
                out[k] = replace(summarise(p, edges[k].target, edges[k].source, edges[k].kind), drift_m=drift)
            pending.clear()

    if inputs is None:
        found = parallel_edge_features(scene, predictor, edges, workers, _edge_job)
    else:
        found = inputs(scene, predictor, edges)
    with tqdm(total=len(edges), desc="predict", unit="edge", disable=not progress) as bar:
        for k, (f, drift) in enumerate(found):
            if isinstance(f, PairFeatures):
                pending.append((k, f, drift))
            elif f is not None:
                out[k] = Unscorable.of(edges[k], f)
            if len(pending) >= batch:
                flush()
            bar.update()
            if callback is not None:
                callback(k + 1, len(edges))
    flush()
    return out


def measured_predict_scene(scene: Scene, predictor: Predictor, **options) -> tuple[list[Scored], float, float]:
    """predict_scene, with its wall time (s) and the peak memory (GB) of the process and its workers together."""
    from fact.memory import PeakMemory

    with PeakMemory() as mem:
        t0 = time.perf_counter()
        preds = predict_scene(scene, predictor, **options)
        seconds = time.perf_counter() - t0
    return preds, seconds, mem.peak_gb


class Stopped(Exception):
    """Raised by parallel_edge_features when stop_feature_workers stopped it."""


_RUNNING: dict[int, list] = {}  # each running parallel_edge_features: id -> [its executor, stopped?]


def _terminate(ex: ProcessPoolExecutor) -> None:
    for p in list((getattr(ex, "_processes", None) or {}).values()):
        p.terminate()


def stop_feature_workers() -> None:
    """Stop every running parallel_edge_features of this process now, from any thread: its workers are
    terminated (the edges in hand are dropped) and it raises Stopped (a closing viewer)."""
    for run in list(_RUNNING.values()):
        run[1] = True
        _terminate(run[0])


def parallel_edge_features(scene: Scene, predictor: Predictor, edges: list[Edge], workers: int, job=_features_job):
    """Each edge's PairFeatures (None where unscorable), in order, extracted by forked workers (or what ``job``
    of an edge index returns)."""
    _JOB.update(scene=scene, edges=edges, predictor=predictor.ready())
    # Unlike multiprocessing.Pool, which waits forever for a worker that died, the executor raises.
    ex = ProcessPoolExecutor(workers, mp_context=mp.get_context("fork"), initializer=die_with_parent,
                             initargs=(os.getpid(),))  # fmt: skip
    run = _RUNNING[id(ex)] = [ex, False]
    done = 0
    try:
        # Runs of consecutive edges per worker: they share scans, whose own-sensor HPR the worker then reuses.
        for f in ex.map(job, range(len(edges)), chunksize=max(1, min(4, len(edges) // (2 * workers)))):
            yield f
            done += 1
    except BrokenProcessPool:
        if run[1]:
            raise Stopped from None
        e = edges[done]
        raise FactError(f"a feature worker died (a crash, or the memory limit) on edge {e.target}-{e.source}; "
                        "nothing was written") from None  # fmt: skip
    finally:
        _RUNNING.pop(id(ex), None)
        if done < len(edges):  # a stopped caller (a closing viewer, Ctrl-C) waits for none of the edges in hand
            _terminate(ex)
        ex.shutdown(wait=True, cancel_futures=True)  # ... and leaves no queued edges running
        _JOB.clear()


def scene_inputs(scene: Scene, predictor: Predictor, cache: str | Path | None = None, progress: bool = True):
    """Network inputs of every edge: coords (E, 2m, 3), features (E, 2m, 8) and a mask of the scorable edges.

    With ``cache`` (a folder) they are kept in a file named for the scene, the model's feature settings, the
    edges' estimates and a sample of the scans' points (a re-simulated scene gets new features), so that
    evaluating another model with the same feature settings skips extraction.
    """
    from fact.learn.shards import config_hash

    settings = predictor.loaded.meta.get("feature_settings") or {}
    scans = hashlib.blake2b(digest_size=16)
    for scan in scene.scans:  # every 101st point of each scan: cheap, and new whenever the scans are
        scans.update(np.ascontiguousarray(scan.points[::101], np.float32).tobytes())
    key = config_hash({"settings": settings, "seed": predictor.seed, "edges": [e.key for e in scene.edges],
                       "T": np.round([e.T for e in scene.edges], 9).tolist(), "scans": scans.hexdigest()})  # fmt: skip
    path = Path(cache) / f"{scene.name}-{key}.npz" if cache is not None else None
    if path is not None and path.is_file():
        z = np.load(path)
        return z["coords"], z["features"], z["ok"]
    m = 2 * settings.get("n_samples", 1024)
    coords = np.zeros((len(scene.edges), m, 3), np.float32)
    feats = np.zeros((len(scene.edges), m, 8), np.float32)
    ok = np.zeros(len(scene.edges), bool)
    jobs = parallel_edge_features(scene, predictor, scene.edges, min(2, os.cpu_count() or 1))
    for k, f in enumerate(tqdm(jobs, total=len(scene.edges), desc="features", unit="edge", disable=not progress)):
        if f is not None:
            coords[k], feats[k], ok[k] = f.coords, f.features, True
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, coords=coords, features=feats, ok=ok)
        os.replace(tmp, path)
    return coords, feats, ok


def predict_inputs(
    scene: Scene, predictor: Predictor, coords, feats, ok, batch: int = 8
) -> list[EdgePrediction | None]:
    """Predictions of every edge from its network inputs (None where unscorable)."""
    out: list[EdgePrediction | None] = [None] * len(scene.edges)
    idx = np.flatnonzero(ok)
    for a in range(0, len(idx), batch):
        ks = idx[a : a + batch]
        for k, p in zip(ks, predictor.probabilities(coords[ks], feats[ks])):
            e = scene.edges[k]
            out[k] = summarise(p, e.target, e.source, e.kind)
    return out
