"""Shipped network weights: one torch file holding the state dict and the metadata needed to check and use it.

The file is a dict of plain values only (tensors, dicts, lists, str, numbers, bools, None), so it loads with
``torch.load(weights_only=True)``: {format, state_dict, model_config, task, head, n_classes, class_bounds_m,
feature_names, trained_on, metrics, optional class_prior and trees (fact.learn.trees, the statistics trees beside the
network)}. Shipped weights live in ``fact/models/{pcr,synthetic}.pt``.
"""

from __future__ import annotations

import importlib
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fact.errors import FactError, first_line
from fact.geometry import CLASS_BOUNDS_M, N_CLASSES, SYNTHETIC_LEVELS
from fact.learn.model import ModelConfig, PointTransformerNet, build_model
from fact.learn.modelfile import model_id, resolve_weights, weights_file
from fact.learn.trees import TreeEnsemble

FORMAT = "fact-model/1"
TASK_CLASSES = {"pcr": N_CLASSES, "synthetic": len(SYNTHETIC_LEVELS)}
REQUIRED = ("state_dict", "model_config", "task", "n_classes", "class_bounds_m", "feature_names")


@dataclass
class LoadedModel:
    """A network in eval mode with the metadata it was saved with."""

    model: PointTransformerNet
    config: ModelConfig
    task: str
    feature_names: list[str]
    class_bounds_m: tuple[float, ...]
    meta: dict = field(default_factory=dict)
    model_id: str = ""  # first 12 hex digits of the weights file's sha256 ("" when not loaded from a file)
    trees: TreeEnsemble | None = None  # statistics trees pooled with the network's output (fact.predict)

    @property
    def n_classes(self) -> int:
        """Number of classes the network predicts (or maps its regressed epsilon into)."""
        return self.config.n_classes

    @property
    def class_prior(self) -> np.ndarray | None:
        """The training set's class shares when training balanced the classes (see with_prior), else None."""
        prior = self.meta.get("class_prior")
        return None if prior is None else np.asarray(prior, np.float64)


def with_prior(probs: np.ndarray, prior: np.ndarray | None) -> np.ndarray:
    """Class probabilities (n, C) under the class prior ``prior`` (C,): p_c prior_c, renormalised.

    A network trained with balanced classes (inverse-frequency loss weights, or a balancing sampler)
    outputs posteriors for equally likely classes; weighting them by the training set's class shares
    gives the posteriors for the data's own mix (measured when the prior was added, 2026-12-15, on validation
    and held-out scenes: more exact hits, the same within-one accuracy). None leaves ``probs`` as they are.
    """
    if prior is None:
        return probs
    q = np.asarray(probs, np.float64) * prior
    return (q / q.sum(-1, keepdims=True)).astype(np.asarray(probs).dtype)


LOG_FLOOR = 1e-8  # probabilities below it count as it when their logs are taken


def _softmax_of_logs(probs: np.ndarray, weight: np.ndarray, bias: np.ndarray | float) -> np.ndarray:
    """softmax(weight log p + bias), row by row, in the dtype of ``probs``."""
    z = np.log(np.clip(np.asarray(probs, np.float64), LOG_FLOOR, 1.0)) @ np.asarray(weight, np.float64).T + bias
    q = np.exp(z - z.max(-1, keepdims=True))
    return (q / q.sum(-1, keepdims=True)).astype(np.asarray(probs).dtype)


def with_temperature(probs: np.ndarray, temperature: float | None) -> np.ndarray:
    """Probabilities with their logs divided by ``temperature`` and renormalised (fact.eval.calibration chooses
    it on validation data; it never changes the predicted class). None or 1 leaves ``probs`` as they are."""
    if temperature is None or temperature == 1.0:
        return probs
    if not np.isfinite(temperature) or temperature <= 0:
        raise FactError(f"a temperature must be a positive number (got {temperature})")
    return _softmax_of_logs(probs, np.eye(np.shape(probs)[-1]) / temperature, 0.0)


def with_recalibration(probs: np.ndarray, recalibration: dict | None) -> np.ndarray:
    """Probabilities through a fitted affine map of their logs, softmax(W log p + b) (matrix scaling; meta
    "recalibration" = {"weight": C x C, "bias": C}, fitted by fact.eval.calibration.fit_recalibration on scans
    of the user's own sensor, fact.adapt). None leaves ``probs`` as they are."""
    if recalibration is None:
        return probs
    return _softmax_of_logs(probs, recalibration["weight"], np.asarray(recalibration["bias"], np.float64))


def _plain(x: Any) -> Any:
    """x with paths, tuples, numpy values turned into plain str, lists and numbers (weights_only safe)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    if x is None or isinstance(x, str | int | float | bool | torch.Tensor):
        return x
    raise TypeError(f"cannot store {type(x).__name__} in a weights file")


def expected_feature_names() -> list[str] | None:
    """fact.features.local.FEATURE_NAMES when that module exists, else None."""
    try:
        module = importlib.import_module("fact.features.local")
    except ImportError:
        return None
    names = getattr(module, "FEATURE_NAMES", None)
    return list(names) if names is not None else None


def validate_meta(d: dict, *, feature_names: list[str] | None = None, source: str | Path | None = None) -> ModelConfig:
    """Check a weights file's metadata; its ModelConfig, or FactError saying what is wrong."""

    def fail(msg: str) -> FactError:
        return FactError(f"invalid model weights: {msg}", source)

    missing = [k for k in REQUIRED if k not in d]
    if missing:
        raise fail(f"missing {', '.join(missing)}")
    try:
        config = ModelConfig.from_dict(d["model_config"])
    except (TypeError, ValueError) as exc:
        raise fail(f"bad model_config ({exc})") from None
    task = d["task"]
    if task not in TASK_CLASSES:
        raise fail(f"unknown task {task!r}")
    if d["n_classes"] != TASK_CLASSES[task] or config.n_classes != d["n_classes"]:
        raise fail(f"{d['n_classes']} classes (network {config.n_classes}) but task {task!r} has {TASK_CLASSES[task]}")
    if task == "pcr" and not _same_floats(d["class_bounds_m"], CLASS_BOUNDS_M):
        raise fail(f"class bounds {list(d['class_bounds_m'])} differ from this version's {list(CLASS_BOUNDS_M)}")
    names = list(d["feature_names"])
    if len(names) != config.in_features:
        raise fail(f"{len(names)} feature names for a network of {config.in_features} input features")
    expected = feature_names if feature_names is not None else expected_feature_names()
    if expected is not None and names != list(expected):
        raise fail(f"trained on features {names}, but this version computes {list(expected)}")
    t = d.get("temperature")
    if t is not None and (isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t) or t <= 0):
        raise fail(f"temperature must be a positive number (got {t!r})")
    r = d.get("recalibration")
    if r is not None:
        C = config.n_classes
        ok = isinstance(r, dict) and set(r) == {"weight", "bias"}
        W, b = (np.asarray(r["weight"], np.float64), np.asarray(r["bias"], np.float64)) if ok else (None, None)
        if not ok or W.shape != (C, C) or b.shape != (C,) or not (np.isfinite(W).all() and np.isfinite(b).all()):
            raise fail(f"recalibration must be {{weight: {C} x {C}, bias: {C}}} of finite numbers")
    prior = d.get("class_prior")
    if prior is not None:
        p = np.asarray(prior, np.float64)
        if config.head != "classification" or p.shape != (config.n_classes,) or not (np.isfinite(p) & (p > 0)).all():
            raise fail(f"class_prior {list(prior)} is not one positive value per class of a classification head")
    read_trees(d, config, source)
    return config


def read_trees(d: dict, config: ModelConfig, source: str | Path | None = None) -> TreeEnsemble | None:
    """The statistics trees of a weights dict (None when it has none), checked against its network."""
    if d.get("trees") is None:
        return None
    if config.head != "classification":
        raise FactError("invalid model weights: statistics trees need a classification head", source)
    try:
        trees = TreeEnsemble.from_dict(d["trees"])
    except FactError as exc:
        raise FactError(f"invalid model weights: {exc.args[0]}", source) from None
    if trees.n_classes != config.n_classes:
        raise FactError(
            f"invalid model weights: trees for {trees.n_classes} classes, network {config.n_classes}", source
        )
    return trees


def _network(config: ModelConfig, state: Any, path: Path) -> PointTransformerNet:
    """The network of ``config`` holding the tensors of ``state``. Its shapes are compared on the meta device
    first, so that sizes the file does not hold are never allocated."""
    if not isinstance(state, dict):
        raise FactError("invalid model weights: state_dict is not a dict", path)
    if not 0 <= config.nblocks < len(state):  # every stage holds tensors
        raise FactError(f"weights do not fit the network: {config.nblocks} stages, {len(state)} tensors", path)
    try:
        with torch.device("meta"):
            shapes = {k: v.shape for k, v in build_model(config).state_dict().items()}
    except (RuntimeError, ValueError) as exc:  # e.g. a negative width, a dropout above 1
        raise FactError(f"invalid model weights: bad model_config ({first_line(exc)})", path) from None
    held = {k: tuple(v.shape) if isinstance(v, torch.Tensor) else None for k, v in state.items()}
    if bad := next((k for k in [*shapes, *held] if held.get(k) != shapes.get(k)), None):
        raise FactError(f"weights do not fit the network: {bad} is {held.get(bad)}, the network's "
                        f"{shapes.get(bad)}", path)  # fmt: skip
    model = build_model(config)
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise FactError(f"weights do not fit the network: {first_line(exc)}", path) from None
    return model


def _same_floats(a: Any, b: tuple[float, ...]) -> bool:
    a = list(a)
    return len(a) == len(b) and all(math.isclose(float(x), y, rel_tol=0, abs_tol=1e-12) for x, y in zip(a, b))


def save_model(path: str | Path, model: PointTransformerNet, config: ModelConfig, meta: dict) -> Path:
    """Write weights + metadata (meta: task, feature_names, class_bounds_m, trained_on, metrics); validated first."""
    path = Path(path)
    d = {
        "format": FORMAT,
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "model_config": config.to_dict(),
        "head": config.head,
        "n_classes": config.n_classes,
        "class_bounds_m": list(CLASS_BOUNDS_M),
        **_plain(meta),
    }
    validate_meta(d, feature_names=list(d.get("feature_names", [])), source=path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(d, tmp)
    os.replace(tmp, path)
    return path


def write_with(src: str | Path, out: str | Path, **entries: Any) -> Path:
    """Copy weights file ``src`` (path or shipped name) to ``out`` with metadata entries added or replaced.

    The network's tensors and the other entries are kept as they are; the result is validated before it
    is written (atomically, so ``out`` may be ``src`` itself).
    """
    path, out = resolve_weights(src), Path(out)
    load_model(path)  # checks the source
    d = torch.load(path, map_location="cpu", weights_only=True)
    d.update(_plain(entries))
    validate_meta(d, source=out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    torch.save(d, tmp)
    os.replace(tmp, out)
    return out


def load_model(
    path_or_name: str | Path,
    *,
    feature_names: list[str] | None = None,
    task: str | None = None,
    device: str | torch.device = "cpu",
) -> LoadedModel:
    """Load and check weights (weights_only); feature names default to fact.features.local.FEATURE_NAMES."""
    path = weights_file(path_or_name)
    try:
        raw = path.read_bytes()
        d = torch.load(io.BytesIO(raw), map_location=device, weights_only=True)
    except Exception as exc:  # unpickling errors have many types; the message says which
        raise FactError(f"cannot read model weights ({type(exc).__name__}: {first_line(exc)})", path) from None
    if not isinstance(d, dict):
        raise FactError("invalid model weights: not a dict", path)
    try:
        config = validate_meta(d, feature_names=feature_names, source=path)
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:  # entries of the wrong kind
        raise FactError(f"invalid model weights ({type(exc).__name__}: {first_line(exc)})", path) from None
    if task is not None and d["task"] != task:
        raise FactError(f"weights are for the {d['task']!r} task, not {task!r}", path)
    model = _network(config, d["state_dict"], path)
    model.to(device).eval()
    meta = {k: v for k, v in d.items() if k != "state_dict"}
    trees = read_trees(d, config, path)
    return LoadedModel(
        model, config, d["task"], list(d["feature_names"]), tuple(d["class_bounds_m"]), meta, model_id(raw), trees
    )
