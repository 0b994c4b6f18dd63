"""Training of the FACT network on feature shards: config, loop, evaluation, checkpoints, resume, model selection.

Output folder: config.yaml (the resolved config), splits.json (scenes per split), metrics.jsonl (one line per
epoch), last.pt (after every epoch: model, optimiser, scheduler, epoch, best score, RNG states), best.pt (on a
new best validation score 0.7 accuracy + 0.3 mean-class accuracy) and model.pt (the best weights with metadata,
see fact.learn.weights). Every file is written atomically, so training can be killed at any moment and resumed with
the same command and ``resume: true``. Each epoch re-seeds all generators from (seed, epoch), so a resumed run
draws the same numbers as an uninterrupted one. ``train(..., distributed=True)`` (`fact train --ddp` under
torchrun) shares each global batch among processes and gives the weights one process gives
(fact.learn.distributed); the first process writes every file.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import yaml
from pydantic import BaseModel, ConfigDict, ValidationError
from torch import nn
from torch.utils.data import DataLoader, RandomSampler, WeightedRandomSampler
from tqdm.auto import tqdm

from fact.errors import FactError
from fact.geometry import CLASS_BOUNDS_M, pcr_class
from fact.learn import distributed
from fact.learn.losses import distillation_loss, get_loss
from fact.learn.metrics import class_figures
from fact.learn.model import ModelConfig, PointTransformerNet, build_model, denormals_flushed, model_config
from fact.learn.seed import rng_state, seed_everything, seed_worker, set_rng_state
from fact.learn.shards import FeatureDataset, ShardMeta, collate, read_meta, shard_files, split_scenes
from fact.learn.weights import load_model, save_model, with_prior

RESUMABLE_CHANGES = {"out", "epochs", "resume", "progress", "device", "num_workers", "threads"}


class TrainConfig(BaseModel):
    """Everything a training run depends on; loadable from YAML, written resolved into the output folder."""

    model_config = ConfigDict(extra="forbid", protected_namespaces=())

    data: list[Path]
    out: Path
    head: Literal["classification", "regression"] = "classification"
    model: Literal["paper", "small"] = "paper"
    model_overrides: dict[str, Any] = {}
    epochs: int = 100
    batch_size: int = 16
    lr: float = 1e-4
    weight_decay: float = 1e-4
    lr_step: int = 30
    lr_gamma: float = 0.7
    seed: int = 0
    device: str = "auto"
    num_workers: int = 0
    threads: int | None = None
    augment: bool = True
    normalize_inputs: bool = True
    balance: Literal["none", "sampler", "weights"] = "none"
    split_fractions: tuple[float, float, float] = (0.6, 0.15, 0.25)
    split_seed: int = 0
    train_scenes: list[str] | None = None
    val_scenes: list[str] | None = None
    test_scenes: list[str] | None = None
    resume: bool = False
    progress: bool = True
    init_from: Path | None = None  # start from these weights (a model file or shipped name; same network body)
    drop_sources: dict[str, list[str]] | None = None  # per data folder, item sources left out (FeatureDataset)
    # Learning without forgetting: the loss becomes (1 - w) * task loss + w * KL(teacher || network), the
    # teacher (a model file or shipped name, same network config) scoring the same augmented batch.
    distill_from: Path | None = None
    distill_weight: float = 0.5


def load_config(path: str | Path | None = None, **overrides: Any) -> TrainConfig:
    """TrainConfig from an optional YAML file, with keyword overrides on top."""
    d: dict = {}
    if path is not None:
        try:
            d = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise FactError(f"cannot read training config: {exc}", path) from None
    try:
        return TrainConfig(**{**d, **overrides})
    except ValidationError as exc:
        raise FactError(f"invalid training config: {exc}", path) from None


def resolve_device(name: str) -> torch.device:
    """'auto' -> cuda when available, else cpu; anything else as given."""
    return torch.device("cuda" if torch.cuda.is_available() else "cpu") if name == "auto" else torch.device(name)


def _atomic_save(obj: Any, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


# --- data --------------------------------------------------------------------------------------


def resolve_splits(config: TrainConfig) -> dict[str, list[str]]:
    """Scenes per split: the explicit lists where given (no train list: every other scene), else a seeded
    split of all scenes by fraction."""
    if config.train_scenes is not None and config.val_scenes is not None:
        return {"train": config.train_scenes, "val": config.val_scenes, "test": config.test_scenes or []}
    scenes: set[str] = set()
    for root in config.data:
        for path in shard_files(root):
            with np.load(path, allow_pickle=False) as z:
                scenes.update(z["scene_id"].tolist())
    if config.val_scenes is not None:
        held = set(config.val_scenes) | set(config.test_scenes or [])
        return {"train": sorted(scenes - held), "val": config.val_scenes, "test": config.test_scenes or []}
    train, val, test = split_scenes(sorted(scenes), config.split_fractions, config.split_seed)
    return {"train": train, "val": val, "test": test}


def class_counts(labels: np.ndarray, n_classes: int) -> np.ndarray:
    """Samples per class."""
    return np.bincount(labels, minlength=n_classes)[:n_classes]


def class_weights(labels: np.ndarray, n_classes: int) -> torch.Tensor:
    """Inverse-frequency weights n / (C * count_c), 0 for absent classes."""
    counts = class_counts(labels, n_classes).astype(np.float64)
    w = np.where(counts > 0, len(labels) / (n_classes * np.maximum(counts, 1)), 0.0)
    return torch.tensor(w, dtype=torch.float32)


def class_prior(labels: np.ndarray, n_classes: int, balance: str) -> np.ndarray | None:
    """The decision prior of a balanced run: training class shares (floored at 1e-3); None when unbalanced."""
    if balance == "none":
        return None
    shares = class_counts(labels, n_classes) / max(len(labels), 1)
    return np.maximum(shares, 1e-3)


def input_stats(ds: FeatureDataset, coords_in_input: bool, chunk: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std of the network input [coords, features] over a dataset (x, y pooled when rotating)."""
    parts = [ds.arrays["features"]]
    if coords_in_input:
        parts.insert(0, ds.arrays["coords"])
    dim = sum(p.shape[-1] for p in parts)
    s, s2, n = np.zeros(dim), np.zeros(dim), 0
    for i in range(0, len(ds), chunk):
        x = np.concatenate([p[i : i + chunk] for p in parts], axis=-1).reshape(-1, dim).astype(np.float64)
        if not np.isfinite(x).all():
            raise FactError("training inputs contain NaN or inf values")
        s, s2, n = s + x.sum(0), s2 + (x**2).sum(0), n + len(x)
    mean = s / max(n, 1)
    var = s2 / max(n, 1) - mean**2
    if coords_in_input and ds.augment:  # random z-rotation: x and y share a zero mean and one spread
        mean[:2] = 0.0
        var[:2] = (s2[0] + s2[1]) / (2 * max(n, 1))
    return mean, np.sqrt(np.maximum(var, 0.0))


def train_loader(ds: FeatureDataset, config: TrainConfig, epoch: int) -> DataLoader:
    """Shuffled (or class-balanced) loader whose order and draws depend only on (seed, epoch); in a distributed
    run, this process's share of each global batch."""
    gen = torch.Generator().manual_seed(config.seed * 100_003 + epoch)
    ds.draw_seed = config.seed * 100_003 + epoch
    if config.balance == "sampler":
        counts = class_counts(ds.labels, int(ds.labels.max()) + 1)
        weights = torch.tensor(1.0 / counts[ds.labels], dtype=torch.double)
        sampler = WeightedRandomSampler(weights, len(ds), replacement=True, generator=gen)
    else:
        sampler = RandomSampler(ds, generator=gen)
    rank, size = distributed.world()
    batches = {"batch_size": config.batch_size, "sampler": sampler}
    if size > 1:
        batches = {"batch_sampler": distributed.GlobalBatchShares(sampler, config.batch_size, rank, size)}
    return DataLoader(ds, collate_fn=collate, num_workers=config.num_workers, worker_init_fn=seed_worker,
                      **batches)  # fmt: skip


def eval_loader(ds: FeatureDataset, batch_size: int, num_workers: int = 0) -> DataLoader:
    """Loader in dataset order."""
    return DataLoader(ds, batch_size=batch_size, shuffle=False, collate_fn=collate, num_workers=num_workers)


# --- loop --------------------------------------------------------------------------------------


def _to(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) if torch.is_tensor(v) else v for k, v in batch.items()}


def predicted_classes(out: torch.Tensor, head: str) -> torch.Tensor:
    """Class of each output: argmax of logits, or the PCR class of a regressed epsilon."""
    if head == "classification":
        return out.argmax(-1)
    return torch.as_tensor(pcr_class(out.detach().cpu().numpy()), device=out.device)


def train_one_epoch(
    model: nn.Module,
    loader: DataLoader,
    loss_fn: Callable[[torch.Tensor, dict], torch.Tensor],
    optimizer: torch.optim.Optimizer,
    device: torch.device,
    progress: bool = True,
) -> dict[str, float]:
    """One pass over the loader; mean loss and running accuracy (train mode, augmented; over every process's
    share in a distributed run). ``model``: the network, or the DistributedDataParallel that holds it."""
    head = getattr(model, "module", model).config.head
    model.train()
    total, correct, loss_sum = 0, 0, 0.0
    bar = tqdm(loader, desc="train", leave=False, disable=not progress)
    for batch in bar:
        batch = _to(batch, device)
        out = model(batch["coords"], batch["features"])
        loss = loss_fn(out, batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        n = len(batch["label"])  # a process's loss sums its share over the global batch's normaliser: weigh it so
        share = float(distributed.global_normaliser(torch.tensor(float(n))))
        total, loss_sum = total + n, loss_sum + float(loss.detach()) * share
        correct += int((predicted_classes(out, head) == batch["label"]).sum())
        bar.set_postfix(loss=f"{loss_sum / total:.4f}")
    total, loss_sum, correct = distributed.summed([total, loss_sum, correct])
    return {"loss": loss_sum / max(total, 1), "accuracy": correct / max(total, 1)}


@torch.no_grad()
def evaluate(
    model: PointTransformerNet, loader: DataLoader, device: torch.device | None = None, prior: np.ndarray | None = None
) -> dict[str, Any]:
    """Figures (fact.learn.metrics.class_figures) plus per-sample labels, predictions, probabilities or epsilon, keys.

    ``prior`` (classification): the class prior the predictions are made under, as fact predict does.
    """
    device = device or next(model.parameters()).device
    model.eval()
    outs, labels, keys = [], [], []
    for batch in loader:
        out = model(batch["coords"].to(device), batch["features"].to(device)).float().cpu()
        outs.append(out)
        labels.append(batch["label"])
        keys.extend(batch["key"])
    if not outs:
        raise FactError("nothing to evaluate: the loader is empty")
    head, n_classes = model.config.head, model.config.n_classes
    out, y = torch.cat(outs), torch.cat(labels).numpy()
    if head == "classification":
        probs = with_prior(torch.softmax(out, -1).numpy(), prior)
        pred, output = probs.argmax(-1), {"probabilities": probs}
    else:
        pred, output = predicted_classes(out, head).numpy().astype(np.int64), {"eps_pred": out.numpy()}
    return {**class_figures(y, pred, n_classes), "labels": y, "predictions": pred, "keys": keys, **output}


# --- run ---------------------------------------------------------------------------------------


def _check_resume(saved: dict, config: TrainConfig) -> None:
    now = config.model_dump(mode="json")
    changed = sorted(k for k in now if k not in RESUMABLE_CHANGES and saved.get(k) != now[k])
    if changed:
        raise FactError(f"cannot resume: settings changed since the checkpoint: {', '.join(changed)}")


def _truncate_metrics(path: Path, epochs_done: int) -> None:
    if not path.exists():
        return
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    kept = [ln for ln in lines if json.loads(ln)["epoch"] <= epochs_done]
    path.write_text("".join(ln + "\n" for ln in kept))


def build_network(config: TrainConfig, meta: ShardMeta) -> ModelConfig:
    """The model config for a training config and the shards it reads."""
    fields = {"in_features": len(meta.feature_names), "n_classes": meta.n_classes, "head": config.head}
    try:
        return model_config(config.model, **{**fields, **config.model_overrides})
    except TypeError as exc:
        raise FactError(f"invalid model_overrides: {exc}") from None


def _same_network(path: Path, mcfg: ModelConfig, meta: ShardMeta) -> PointTransformerNet:
    """The network of a model file or shipped name, checked to match this run's configuration."""
    loaded = load_model(path, feature_names=list(meta.feature_names), task=meta.task)
    if loaded.config.to_dict() != mcfg.to_dict():
        raise FactError("has another network configuration than this run", path)
    return loaded.model


# What a start from weights may change: the output (another task's classes, or the regression head).
HEAD_FIELDS = ("n_classes", "head")


def start_state(path: Path, mcfg: ModelConfig, meta: ShardMeta, model: nn.Module) -> dict[str, torch.Tensor]:
    """The state dict a run starts from: the whole network of a model file with this run's configuration, or,
    where only its output differs (HEAD_FIELDS), every tensor but the output layer's, which keeps its fresh
    initialisation (a body trained on one task, fine-tuned for another)."""
    loaded = load_model(path, feature_names=list(meta.feature_names))
    theirs, ours = loaded.config.to_dict(), mcfg.to_dict()
    body = lambda d: {k: v for k, v in d.items() if k not in HEAD_FIELDS}  # noqa: E731
    if body(theirs) != body(ours):
        raise FactError("has another network configuration than this run", path)
    if theirs == ours and loaded.task != meta.task:
        raise FactError(f"weights are for the {loaded.task!r} task, not {meta.task!r}", path)
    state, fresh = dict(model.state_dict()), model.state_dict()
    for name, t in loaded.model.state_dict().items():
        if name in fresh and fresh[name].shape == t.shape:
            state[name] = t
    return state


def train(
    config: TrainConfig, on_epoch_end: Callable[[int, dict], None] | None = None, *, distributed_run: bool = False
) -> dict[str, Any]:
    """Train (or resume) as configured; returns the best epoch, its validation metrics and the output paths.
    ``distributed_run``: this process is one of a torchrun launch (fact.learn.distributed)."""
    with denormals_flushed():
        if not distributed_run:
            return _train(config, on_epoch_end, resolve_device(config.device))
        device = distributed.start(config.device)
        try:
            if not config.threads:  # the processes share the machine's cores
                local = int(os.environ.get("LOCAL_WORLD_SIZE", distributed.world()[1]))
                torch.set_num_threads(max(1, (os.cpu_count() or 1) // local))
            return _train(config, on_epoch_end, device)
        finally:
            distributed.stop()


def _train(
    config: TrainConfig, on_epoch_end: Callable[[int, dict], None] | None, device: torch.device
) -> dict[str, Any]:
    out = Path(config.out)
    rank, size = distributed.world()
    last_path, best_path = out / "last.pt", out / "best.pt"
    if last_path.exists() and not config.resume:
        raise FactError("holds a checkpoint; pass resume to continue it or choose another output folder", out)
    if config.threads:
        torch.set_num_threads(config.threads)
    seed_everything(config.seed)
    meta = read_meta(config.data[0])
    if config.head == "regression" and meta.task != "pcr":
        raise FactError("the regression head needs epsilon labels; only the pcr task has them")
    splits = resolve_splits(config)
    mcfg = build_network(config, meta)
    train_ds = FeatureDataset(config.data, scenes=splits["train"], n_points=mcfg.npoints, augment=config.augment,
                              drop_sources=config.drop_sources)  # fmt: skip
    val_ds = FeatureDataset(config.data, scenes=splits["val"], n_points=mcfg.npoints, drop_sources=config.drop_sources)
    if len(train_ds) == 0 or len(val_ds) == 0:
        raise FactError(f"empty split: {len(train_ds)} training and {len(val_ds)} validation samples")

    model = build_model(mcfg).to(device)
    if config.init_from is not None:
        model.load_state_dict(start_state(config.init_from, mcfg, meta, model))
    if config.normalize_inputs and config.init_from is None:  # a start from weights keeps their input stats
        model.set_input_stats(*(torch.from_numpy(a) for a in input_stats(train_ds, mcfg.coords_in_input)))
    stepped: nn.Module = model  # what the optimiser steps through: the network, or its DistributedDataParallel
    if size > 1:
        stepped = torch.nn.parallel.DistributedDataParallel(distributed.with_global_batch_norms(model),
                                                            forward_sync_buffers=False)  # fmt: skip
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, step_size=config.lr_step, gamma=config.lr_gamma)
    weights = class_weights(train_ds.labels, mcfg.n_classes).to(device) if config.balance == "weights" else None
    loss_fn = get_loss(mcfg.head, weights)
    if config.distill_from is not None:
        if mcfg.head != "classification":
            raise FactError("distillation needs the classification head")
        teacher = _same_network(config.distill_from, mcfg, meta).to(device).eval()
        task_loss, w = loss_fn, config.distill_weight

        def loss_fn(out: torch.Tensor, batch: dict) -> torch.Tensor:  # the teacher scores the same augmented batch
            with torch.no_grad():
                teacher_probs = torch.softmax(teacher(batch["coords"], batch["features"]), -1)
            return (1 - w) * task_loss(out, batch) + w * distillation_loss(out, teacher_probs)

    prior = class_prior(train_ds.labels, mcfg.n_classes, config.balance) if mcfg.head == "classification" else None

    start, best, best_epoch = 0, -math.inf, 0
    if config.resume and last_path.exists():
        state = torch.load(last_path, map_location=device, weights_only=True)
        _check_resume(state["config"], config)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        set_rng_state(state["rng"])
        start, best, best_epoch = state["epoch"], state["best_score"], state["best_epoch"]
    resolved = config.model_dump(mode="json")
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        _truncate_metrics(out / "metrics.jsonl", start)  # drop lines of epochs whose checkpoint never landed
        (out / "config.yaml").write_text(yaml.safe_dump({**resolved, "network": mcfg.to_dict()}, sort_keys=False))
        (out / "splits.json").write_text(json.dumps(splits, indent=1))

    val_loader = eval_loader(val_ds, config.batch_size, config.num_workers)
    for epoch in tqdm(range(start, config.epochs), desc="epochs", initial=start, total=config.epochs,
                      disable=not config.progress):  # fmt: skip
        seed_everything(config.seed * 100_003 + epoch + 1_000_003 * rank)  # dropout: each process its own masks
        t0 = time.perf_counter()
        lr = optimizer.param_groups[0]["lr"]
        tr = train_one_epoch(stepped, train_loader(train_ds, config, epoch), loss_fn, optimizer, device,
                             config.progress and rank == 0)  # fmt: skip
        scheduler.step()
        if rank != 0:  # the first process validates and writes; the others wait for its checkpoint
            distributed.barrier()
            continue
        val = evaluate(model, val_loader, device, prior)
        improved = val["score"] > best
        record = {
            "epoch": epoch + 1,
            "lr": lr,
            "train_loss": tr["loss"],
            "train_accuracy": tr["accuracy"],
            **{f"val_{k}": val[k] for k in ("accuracy", "mean_class_accuracy", "within_one", "score")},
            "val_confusion": val["confusion"],
            "best": improved,
            "time_s": round(time.perf_counter() - t0, 3),
        }
        with open(out / "metrics.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")
        if improved:
            best, best_epoch = val["score"], epoch + 1
            _atomic_save({"model": model.state_dict(), "epoch": epoch + 1, "metrics": record}, best_path)
        checkpoint = {
            "model": model.state_dict(),
            "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(),
            "epoch": epoch + 1,
            "best_score": best,
            "best_epoch": best_epoch,
            "rng": rng_state(),
            "config": resolved,
            "model_config": mcfg.to_dict(),
        }
        _atomic_save(checkpoint, last_path)
        distributed.barrier()
        if on_epoch_end is not None:
            on_epoch_end(epoch + 1, record)

    if rank != 0:
        return {"best_epoch": None, "best_score": None, "metrics": None, "out": str(out)}

    best_state = torch.load(best_path, map_location="cpu", weights_only=True)
    final = build_model(mcfg)
    final.load_state_dict(best_state["model"])
    info = {
        "task": meta.task,
        "feature_names": list(meta.feature_names),
        "class_bounds_m": list(CLASS_BOUNDS_M),
        "feature_settings": meta.extra.get("feature_settings", {}),
        "trained_on": {
            "data": [str(p) for p in config.data],
            "config_hash": meta.config_hash,
            "n_train": len(train_ds),
            "n_val": len(val_ds),
            "splits": splits,
            "init_from": None if config.init_from is None else str(config.init_from),
            "distill_from": None if config.distill_from is None else str(config.distill_from),
            "distill_weight": config.distill_weight if config.distill_from is not None else None,
        },
        "metrics": best_state["metrics"],
        "class_prior": prior,
    }
    save_model(out / "model.pt", final, mcfg, info)
    return {"best_epoch": best_epoch, "best_score": best, "metrics": best_state["metrics"], "out": str(out)}
