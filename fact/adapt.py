"""Self-supervised adaptation of a model to the user's own sensor and places, with no ground truth.

`fact adapt SCENE --out MODEL`: anchor pairs the scene vouches for (fact.mapping.anchors) are taken as error-free;
around each, errors of every class are injected by the paper's scheme (an epsilon drawn inside the class, a
random rotation axis and translation direction; no slides along the travel, which the training data adds for
weakly constrained scans and anchors never are) and featurised as the model extracts features. The anchors are split
into an adapting two thirds and a checking third: the last third along the scene, less any anchor that shares a
scan with an adapting one, so that the check sees places and clouds the adaptation did not (an interleaved
split, whose checking pairs share scans with adapting ones, let a fine-tune that overfitted one drive pass its
check). Three candidates are scored
on the checking third by the training selection score (0.7 exact + 0.3 mean-class accuracy; ties by the
negative log likelihood; a fine-tune must lead the recalibration by one standard error, `choose_candidate`):
- ``start``: the starting model unchanged;
- ``recalibrate``: matrix scaling of the pooled output (fact.eval.calibration.fit_recalibration) fitted on
  the adapting samples; the network and trees unchanged;
- ``fine-tune``: the network fine-tuned on the adapting samples with distillation from the starting model
  (learning without forgetting, fact.learn.train), the epoch chosen on the checking third.
The best is written (a recalibration refitted on all samples), with its provenance under meta "adaptation":
the scene, the anchors, the settings and every candidate's checked figures. `fact probe --calibrate` does the
same from one pair the user trusts (its draws split instead of anchors).
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import asdict, dataclass, replace
from datetime import date
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from fact.errors import FactError
from fact.eval.calibration import expected_calibration_error, fit_recalibration
from fact.geometry import N_CLASSES, pcr_class
from fact.io.scene import Edge, Scene
from fact.learn.metrics import class_figures
from fact.learn.modelfile import resolve_weights
from fact.learn.shards import Sample, ShardMeta, ShardWriter
from fact.learn.weights import LoadedModel, load_model, write_with
from fact.mapping.injected import errors_around, scan_returns
from fact.predict import Predictor, parallel_edge_features

Method = Literal["auto", "recalibrate", "fine-tune"]
ROLES = {0: "adapts", 1: "checks", -1: "left out"}  # of an anchor (checking_anchors)


@dataclass(frozen=True)
class AdaptSettings:
    """What an adaptation depends on (stored in the written model's provenance)."""

    max_anchors: int = 40
    per_class: int = 2  # injected errors of each class around each anchor
    method: Method = "auto"
    epochs: int = 4  # of fine-tuning
    lr: float = 5e-5
    distill_weight: float = 0.5
    seed: int = 0

    def __post_init__(self):
        if self.max_anchors < 1 or self.per_class < 1 or self.epochs < 1:
            raise FactError("max_anchors, per_class and epochs must be positive")
        if self.method not in ("auto", "recalibrate", "fine-tune"):
            raise FactError(f"unknown adaptation method {self.method!r}; choose auto, recalibrate or fine-tune")


@dataclass
class Samples:
    """Featurised pairs with injected errors: network inputs, true epsilon and class, and the group (anchor)
    each belongs to; ``adapting`` marks the ones fitted on (the rest check)."""

    coords: np.ndarray
    features: np.ndarray
    eps: np.ndarray
    labels: np.ndarray
    group: np.ndarray
    adapting: np.ndarray

    def __len__(self) -> int:
        return len(self.labels)


def injected_edges(scene: Scene, anchors: list[Edge], per_class: int, seed: int) -> tuple[list[Edge], np.ndarray]:
    """Around each anchor: the anchor itself and ``per_class`` errors of every class (as fact probe draws them,
    fact.mapping.injected.errors_around); the edges and their epsilon."""
    rng = np.random.default_rng(seed)
    edges, eps = [], []
    for a in anchors:
        edges.append(Edge(a.target, a.source, a.T, "anchor"))
        eps.append(0.0)
        for T, e in errors_around(a.T, scan_returns(scene.scans[a.source].points), per_class, rng):
            edges.append(Edge(a.target, a.source, T, "injected"))
            eps.append(e)
    return edges, np.array(eps)


def checking_anchors(anchors: list[Edge]) -> np.ndarray:
    """Per anchor (in the order given, along the scene): 0 adapts, 1 checks, -1 is left out. The last third
    checks, less those sharing a scan with an adapting anchor (left out, unless that leaves none to check)."""
    n = len(anchors)
    role = np.where(np.arange(n) >= n - max(1, n // 3), 1, 0)
    adapting_scans = {k for a, r in zip(anchors, role) if r == 0 for k in (a.target, a.source)}
    shared = np.array([a.target in adapting_scans or a.source in adapting_scans for a in anchors])
    if ((role == 1) & ~shared).any():
        role[(role == 1) & shared] = -1
    return role


def adaptation_samples(
    scene: Scene, anchors: list[Edge], predictor: Predictor, settings: AdaptSettings, progress: bool = True
) -> Samples:
    """Featurised injected errors around the anchors, split by checking_anchors. With a single anchor a third
    of each class's draws check instead."""
    from tqdm import tqdm

    if not anchors:
        raise FactError("no anchor pairs to adapt on")
    role = checking_anchors(anchors) if len(anchors) > 1 else np.zeros(1, int)
    anchors = [a for a, r in zip(anchors, role) if r >= 0]
    role = role[role >= 0]
    edges, eps = injected_edges(scene, anchors, settings.per_class, settings.seed)
    per_anchor = 1 + N_CLASSES * settings.per_class
    group = np.repeat(np.arange(len(anchors)), per_anchor)
    m = 2 * (predictor.loaded.meta.get("feature_settings") or {}).get("n_samples", 1024)
    coords, feats = np.zeros((len(edges), m, 3), np.float32), np.zeros((len(edges), m, 8), np.float32)
    ok = np.zeros(len(edges), bool)
    jobs = parallel_edge_features(scene, predictor, edges, 2)
    for k, f in enumerate(tqdm(jobs, total=len(edges), desc="adaptation features", unit="pair", disable=not progress)):
        if f is not None:
            coords[k], feats[k], ok[k] = f.coords, f.features, True
    if len(anchors) > 1:
        adapting = role[group] == 0
    else:  # one trusted pair: every third draw of each class checks
        adapting = np.r_[True, np.arange(N_CLASSES * settings.per_class) % settings.per_class % 3 != 2]
    labels = np.asarray(pcr_class(eps), np.int64)
    s = Samples(coords[ok], feats[ok], eps[ok], labels[ok], group[ok], adapting[ok])
    if s.adapting.all() or not s.adapting.any():
        raise FactError("too few scorable pairs to both adapt and check; give more anchors or per_class")
    return s


def _figures(probs: np.ndarray, labels: np.ndarray) -> dict:
    f = class_figures(labels, probs.argmax(1), N_CLASSES)
    nll = float(-np.log(np.clip(probs[np.arange(len(labels)), labels], 1e-12, 1.0)).mean())
    return {**{k: f[k] for k in ("n", "accuracy", "mean_class_accuracy", "within_one", "score")}, "nll": nll,
            "ece": expected_calibration_error(probs, labels)}  # fmt: skip


def choose_candidate(checked: dict) -> str:
    """The candidate to write, from each one's figures on the checking pairs: the best selection score (ties by
    the negative log likelihood), except that a fine-tune leading the recalibration by less than one standard
    error of the checking accuracy gives way to it: the recalibration leaves the network as it was, so it cannot
    forget what the start knew, and so small a lead on the checking pairs is as likely chance as a gain."""
    best = max(checked, key=lambda k: (round(checked[k]["score"], 6), -checked[k]["nll"]))
    if best == "fine-tune" and "recalibrate" in checked:
        f, r = checked["fine-tune"], checked["recalibrate"]
        se = float(np.sqrt(f["accuracy"] * (1 - f["accuracy"]) / max(f["n"], 1)))
        if f["score"] - r["score"] < se and r["score"] > checked["start"]["score"]:
            return "recalibrate"
    return best


def _probabilities(predictor: Predictor, s: Samples, mask: np.ndarray, batch: int = 16) -> np.ndarray:
    """The model's class probabilities of the samples in ``mask``, a batch at a time."""
    idx = np.flatnonzero(mask)
    parts = [predictor.probabilities(s.coords[idx[a : a + batch]], s.features[idx[a : a + batch]])
             for a in range(0, len(idx), batch)]  # fmt: skip
    return np.concatenate(parts) if parts else np.zeros((0, N_CLASSES), np.float32)


def _without_recalibration(loaded: LoadedModel) -> LoadedModel:
    """The model with any earlier recalibration removed: a new one replaces it, never stacks on it."""
    return replace(loaded, meta={k: v for k, v in loaded.meta.items() if k != "recalibration"})


def _fine_tune(start: str | Path, loaded: LoadedModel, s: Samples, settings: AdaptSettings, work: Path,
               progress: bool) -> dict:  # fmt: skip
    """The network's state dict fine-tuned on the adapting samples, with distillation from the start."""
    from fact.learn.train import load_config, train

    meta = ShardMeta("pcr", tuple(loaded.feature_names), s.coords.shape[1], "adaptation",
                     extra={"feature_settings": loaded.meta.get("feature_settings", {})})  # fmt: skip
    with ShardWriter(work / "shards", meta) as w:
        for k in range(len(s)):
            split = "adapt" if s.adapting[k] else "check"
            w.append(Sample(f"{split}:{k}", s.coords[k], s.features[k], float(s.eps[k]), int(s.labels[k]), split,
                            "user", (int(s.group[k]), k), "perturbed"))  # fmt: skip
    cfg = loaded.config.to_dict()
    for key in ("in_features", "n_classes", "head"):
        cfg.pop(key)
    config = load_config(
        data=[work / "shards"], out=work / "train", model="paper", model_overrides=cfg, epochs=settings.epochs,
        lr=settings.lr, lr_step=max(settings.epochs, 1), seed=settings.seed, balance="weights",
        threads=min(os.cpu_count() or 1, 4),  # a Predictor leaves torch at one thread
        train_scenes=["adapt"], val_scenes=["check"], init_from=resolve_weights(start),
        distill_from=resolve_weights(start), distill_weight=settings.distill_weight, progress=progress,
    )  # fmt: skip
    train(config)
    return torch.load(work / "train" / "best.pt", map_location="cpu", weights_only=True)["model"]


def adapt_model(
    start: str | Path,
    samples: Samples,
    settings: AdaptSettings,
    out: str | Path,
    provenance: dict,
    *,
    progress: bool = True,
) -> dict:
    """Measure the candidates on the checking samples, write the best to ``out``; returns the report."""
    loaded = _without_recalibration(load_model(start))
    a, c = samples.adapting, ~samples.adapting
    probs = _probabilities(Predictor(loaded, threads=None), samples, np.ones(len(samples), bool))
    checked = {"start": _figures(probs[c], samples.labels[c])}
    recal = None
    if settings.method in ("auto", "recalibrate"):
        recal = fit_recalibration(probs[a], samples.labels[a])
        p = Predictor(replace(loaded, meta={**loaded.meta, "recalibration": recal}), threads=None)
        checked["recalibrate"] = _figures(_probabilities(p, samples, c), samples.labels[c])
    state = None
    if settings.method in ("auto", "fine-tune"):
        with tempfile.TemporaryDirectory(prefix="fact-adapt-") as work:
            state = _fine_tune(start, loaded, samples, settings, Path(work), progress)
        net = load_model(start)
        net.model.load_state_dict(state)
        p = Predictor(_without_recalibration(net), threads=None)
        checked["fine-tune"] = _figures(_probabilities(p, samples, c), samples.labels[c])
    best = choose_candidate(
        {k: v for k, v in checked.items() if settings.method == "auto" or k in ("start", settings.method)}
    )
    entries: dict = {"adaptation": {**provenance, "settings": asdict(settings), "date": date.today().isoformat(),
                                    "start_model": str(start), "start_model_id": loaded.model_id,
                                    "n_samples": len(samples), "n_adapting": int(a.sum()), "n_checking": int(c.sum()),
                                    "checked": checked, "chosen": best}}  # fmt: skip
    entries["recalibration"] = None
    if best == "recalibrate":
        entries["recalibration"] = fit_recalibration(probs, samples.labels)  # refitted on every sample
    elif best == "fine-tune":
        entries["state_dict"] = state
    path = write_with(start, out, **entries)
    return {"out": str(path), "model_id": load_model(path).model_id, **entries["adaptation"]}


def adapt_scene(scene: Scene, out: str | Path, start: str | Path = "pcr", settings: AdaptSettings | None = None, *,
                progress: bool = True) -> dict:  # fmt: skip
    """`fact adapt`: anchors of the scene, errors injected around them, the best candidate written to ``out``."""
    from fact.mapping.anchors import check_anchors, spread

    settings = settings or AdaptSettings()
    checks = check_anchors(scene, progress=progress)
    chosen = spread(checks, settings.max_anchors)
    if len(chosen) < 3:
        reasons = sorted({c.reason for c in checks if c.reason})
        raise FactError(f"only {len(chosen)} of {len(checks)} edges qualify as anchors (at least 3 are needed); "
                        f"refused because: {'; '.join(reasons) or 'none'}", scene.name)  # fmt: skip
    anchors = [c.edge for c in chosen]
    predictor = Predictor(start)
    samples = adaptation_samples(scene, anchors, predictor, settings, progress)
    refused: dict[str, int] = {}
    for c in checks:
        if c.failed:
            refused[c.failed] = refused.get(c.failed, 0) + 1
    roles = checking_anchors(anchors)
    provenance = {"scene": scene.name, "sensor": scene.sensor.name, "n_edges": len(checks),
                  "n_qualified": sum(c.ok for c in checks), "refused": refused,
                  "anchors": [{**c.to_json(), "role": ROLES[r]} for c, r in zip(chosen, roles)]}  # fmt: skip
    return adapt_model(start, samples, settings, out, provenance, progress=progress)


def pair_scene(target: np.ndarray, source: np.ndarray, T: np.ndarray, sensor, name: str = "pair") -> Scene:
    """A two-scan scene of one pair at T (the target at the origin)."""
    from fact.io.scene import Scan

    scans = [Scan(np.asarray(target, np.float32)[:, :3]), Scan(np.asarray(source, np.float32)[:, :3])]
    scene = Scene(scans, np.stack([np.eye(4), np.asarray(T, np.float64)]), [Edge(0, 1, np.asarray(T, np.float64))],
                  sensor, name=name)  # fmt: skip
    scene.validate()
    return scene


def adapt_pair(target: np.ndarray, source: np.ndarray, T: np.ndarray, sensor, out: str | Path,
               start: str | Path = "pcr", settings: AdaptSettings | None = None, *, name: str = "pair",
               progress: bool = True) -> dict:  # fmt: skip
    """`fact probe --calibrate`: adapt on one pair the user trusts (its T taken as error-free, no anchor checks)."""
    settings = settings or AdaptSettings(per_class=12)
    scene = pair_scene(target, source, T, sensor, name)
    samples = adaptation_samples(scene, scene.edges, Predictor(start), settings, progress)
    provenance = {"scene": name, "sensor": sensor.name, "trusted_pair": True,
                  "anchors": [{"target": 0, "source": 1, "kind": "trusted"}]}  # fmt: skip
    return adapt_model(start, samples, settings, out, provenance, progress=progress)
