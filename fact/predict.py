"""Scoring edges with a trained model: one pair (the viewer's API) or a whole scene (`fact predict`)."""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from fact.children import die_with_parent
from fact.errors import INSUFFICIENT, FactError, InsufficientOverlap
from fact.features.pair import PairFeatures, extract_pair_features
from fact.geometry import BAD_CLASS, CLASS_BOUNDS_M, CLASS_EPS_M, SYNTHETIC_LEVELS, pcr_class
from fact.io.scene import Edge, Scene
from fact.learn.infer import class_probabilities
from fact.learn.weights import LoadedModel, load_model
from fact.mapping.degeneracy import scan_constraint
from fact.sensors import SensorModel


@dataclass
class EdgePrediction:
    """A model's verdict on one edge."""

    target: int
    source: int
    kind: str
    probabilities: list[float]
    predicted_class: int
    expected_error_m: float
    entropy: float
    # m that GICP re-registration from this T moves it (fact.mapping.evidence.registration_drift): evidence of
    # the registration, measured by `fact predict` on the scene's own edges; None where not measured
    drift_m: float | None = None

    @property
    def p_bad(self) -> float:
        """Probability that epsilon >= 0.25 m (classes BAD_CLASS and up)."""
        return float(sum(self.probabilities[BAD_CLASS:]))

    @property
    def error_text(self) -> str:
        """The expected error for a person to read: "0.5 m or more" in the open class, whose midpoint is no
        measurement of how far off the edge is."""
        if self.predicted_class >= len(CLASS_BOUNDS_M):
            return f"{CLASS_BOUNDS_M[-1]:g} m or more"
        return f"{self.expected_error_m:.3f} m"


def summarise(probs: np.ndarray, target: int, source: int, kind: str) -> EdgePrediction:
    """EdgePrediction from class probabilities."""
    p = np.asarray(probs, np.float64)
    ent = float(-(p * np.log(np.clip(p, 1e-12, None))).sum())
    exp = float(p @ np.asarray(CLASS_EPS_M[: len(p)])) if len(p) == len(CLASS_EPS_M) else float("nan")
    return EdgePrediction(target, source, kind, [float(x) for x in p], int(p.argmax()), exp, ent)


# A pair is judged only where FPS draws each co-visible point at most this many times: fewer co-visible points
# than n_samples / COVISIBLE_REPEATS in a cloud is "insufficient overlap" (the network never saw such inputs).
COVISIBLE_REPEATS = 2


@dataclass
class Unscorable:
    """An edge FACT cannot judge (fact.errors.InsufficientOverlap), and why: no class is guessed for it."""

    target: int
    source: int
    kind: str
    reason: str

    @classmethod
    def of(cls, edge: Edge, reason: str) -> Unscorable:
        return cls(edge.target, edge.source, edge.kind, reason)


class Predictor:
    """A loaded model that scores pairs; keep one and call it after every edit (no reload).

    ``threads`` sets torch's intra-op threads (default 1: one forward takes ~0.2 s; with 2 threads next to
    busy feature workers torch's spinning threads made it ~20x slower here). None leaves torch's setting.
    """

    def __init__(self, model: str | Path | LoadedModel = "pcr", *, threads: int | None = 1, seed: int = 0):
        self.loaded = model if isinstance(model, LoadedModel) else load_model(model)
        self.name = str(model) if not isinstance(model, LoadedModel) else self.loaded.meta.get("name", "model")
        self.seed = seed
        if threads:
            torch.set_num_threads(threads)

    @property
    def model_id(self) -> str:
        """Hash of the weights file: tells predictions of two versions of one model name apart."""
        return self.loaded.model_id

    @property
    def n_points(self) -> int:
        return self.loaded.config.npoints

    @property
    def feature_options(self) -> dict:
        """extract_pair_features' options from the feature settings the weights store (samples, Sinkhorn cap,
        cloud cap) and the insufficient-overlap rule."""
        settings = self.loaded.meta.get("feature_settings") or {}
        n = settings.get("n_samples", 1024)
        return {"n_samples": n, "min_covisible": max(1, n // COVISIBLE_REPEATS),
                "sinkhorn_max_points": settings.get("sinkhorn_max_points"), "max_points": settings.get("max_points")}  # fmt: skip

    def features(self, target_pts, source_pts, T: np.ndarray, sensor: SensorModel, workers: int = 2) -> PairFeatures:
        """The pair's network input and diagnostics."""
        return extract_pair_features(target_pts, source_pts, T, sensor, seed=self.seed, workers=workers,
                                     **self.feature_options)  # fmt: skip

    def probabilities(self, coords: np.ndarray, features: np.ndarray) -> np.ndarray:
        """(n, n_classes) class probabilities of network inputs, coords (n, 2m, 3) and features (n, 2m, 8)
        (fact.learn.infer.class_probabilities)."""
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


PREDICTIONS_FORMAT = 2  # of predictions.json: 2 has each edge's registration drift (drift_m)
_JOB: dict = {}


def features_or_reason(scene: Scene, e: Edge, predictor: Predictor) -> PairFeatures | str | None:
    """An edge's features (one thread), or why it has insufficient overlap, or None where it cannot be scored
    otherwise."""
    torch.set_num_threads(1)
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
    f = features_or_reason(_JOB["scene"], _JOB["edges"][k], _JOB["predictor"])
    return f if isinstance(f, PairFeatures) else None


def _edge_job(k: int) -> tuple[PairFeatures | str | None, float | None]:
    return edge_inputs(_JOB["scene"], _JOB["edges"][k], _JOB["predictor"])


Scored = EdgePrediction | Unscorable | None  # an edge's verdict: a prediction, insufficient overlap, or not scored


def predict_scene(scene: Scene, predictor: Predictor, *, edges: list[Edge] | None = None, workers: int | None = None,
                  progress: bool = True, batch: int = 8, callback=None, inputs=None) -> list[Scored]:  # fmt: skip
    """Score edges (default all) of a scene, features and registration drift in parallel over the cores, or by
    ``inputs(scene, predictor, edges)``, an iterator of each edge's edge_inputs in order (fact.cluster.ray_inputs:
    Ray tasks); Unscorable where the pair has insufficient overlap, None where it cannot be scored otherwise."""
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
    _JOB.update(scene=scene, edges=edges, predictor=predictor)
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


def predictions_json(
    model_name: str,
    preds: list[Scored],
    scene: Scene | None = None,
    task: str = "pcr",
    model_id: str = "",
) -> dict:
    """The predictions.json document; with the scene, each edge also gets how well its target scan constrains
    translation (constraint_share, weak_axis, weakly_constrained), and with ground truth its true epsilon
    (and PCR class).

    A ``synthetic`` model's ten classes are CorAl levels, not epsilon intervals: the document then names the
    levels (theta rad, e_d m) instead of class bounds and has no expected error or true class.
    """
    rows = []
    for k, p in enumerate(preds):
        if isinstance(p, Unscorable):
            rows.append(
                {"target": p.target, "source": p.source, "kind": p.kind, "error": INSUFFICIENT, "reason": p.reason}
            )
            continue
        if p is None:
            e = scene.edges[k] if scene is not None else None
            rows.append({"target": e.target if e else None, "source": e.source if e else None, "error": "unscored"})
            continue
        row = asdict(p)
        if task != "pcr" or not math.isfinite(row["expected_error_m"]):
            row["expected_error_m"] = None
        if scene is not None:  # what the target scan's geometry cannot confirm (fact.mapping.degeneracy)
            c = scan_constraint(scene, p.target)
            row.update(constraint_share=c.share, weak_axis=list(c.axis), weakly_constrained=c.weak)
        if scene is not None and scene.gt_poses is not None:
            eps = scene.true_epsilon(scene.edges[k])
            row["true_epsilon_m"] = eps
            if task == "pcr":
                row["true_class"] = int(pcr_class(eps))
        rows.append(row)
    head = (
        {"class_bounds_m": list(CLASS_BOUNDS_M)} if task == "pcr" else {"levels": [list(x) for x in SYNTHETIC_LEVELS]}
    )
    return {"model": model_name, "model_id": model_id, "format": PREDICTIONS_FORMAT, "task": task, **head,
            "edges": rows}  # fmt: skip


def predictions_stamp(path: str | Path) -> tuple[str, int] | None:
    """The model_id and format a predictions file was made with ("" and 1 for files older than the fields; None:
    unreadable)."""
    try:
        doc = json.loads(Path(path).read_text())
        return (str(doc.get("model_id", "")), int(doc.get("format", 1))) if isinstance(doc, dict) else None
    except (OSError, ValueError, TypeError, OverflowError, RecursionError):
        return None


def write_predictions(path: str | Path, doc: dict) -> Path:
    """Write predictions JSON atomically."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, path)
    return path
