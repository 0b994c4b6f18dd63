"""A loaded model's class probabilities of network inputs: the network alone, and what the product reports."""

from __future__ import annotations

import numpy as np
import torch

from fact.features.pairstats import pair_statistics
from fact.learn.model import denormals_flushed
from fact.learn.trees import combine
from fact.learn.weights import LoadedModel, with_prior, with_recalibration, with_temperature

TTA_DRAWS = 4  # random point subsets averaged when the network takes fewer points than extracted


@torch.no_grad()
def _mean_output(loaded: LoadedModel, coords: np.ndarray, features: np.ndarray, seed: int, post) -> np.ndarray:
    """post(network output) of coords (n, 2m, 3), features (n, 2m, 8): the mean over TTA_DRAWS random point
    subsets (seeded) when the network takes fewer points than given."""
    coords, x = torch.from_numpy(np.ascontiguousarray(coords)), torch.from_numpy(np.ascontiguousarray(features))
    n_all, n = coords.shape[1], loaded.config.npoints
    with denormals_flushed():
        if n >= n_all:
            return post(loaded.model(coords, x)).numpy()
        gen = torch.Generator().manual_seed(seed)
        out = 0
        for _ in range(TTA_DRAWS):
            idx = torch.randperm(n_all, generator=gen)[:n]
            out = out + post(loaded.model(coords[:, idx], x[:, idx])) / TTA_DRAWS
    return out.numpy()


def network_probabilities(loaded: LoadedModel, coords: np.ndarray, features: np.ndarray, seed: int = 0) -> np.ndarray:
    """(n, n_classes) the network's own softmax (no prior, no trees)."""
    return _mean_output(loaded, coords, features, seed, lambda out: torch.softmax(out, -1))


def regressed_epsilon(loaded: LoadedModel, coords: np.ndarray, features: np.ndarray, seed: int = 0) -> np.ndarray:
    """(n,) epsilon in metres of a regression-head network."""
    if loaded.config.head != "regression":
        raise ValueError("regressed_epsilon needs a regression-head network")
    return _mean_output(loaded, coords, features, seed, lambda out: out).astype(np.float64)


def class_probabilities(loaded: LoadedModel, coords: np.ndarray, features: np.ndarray, seed: int = 0) -> np.ndarray:
    """(n, n_classes) the model's verdict: the network pooled with its statistics trees where it has them
    (fact.learn.trees.combine), under its class prior (with_prior), at its temperature (meta "temperature",
    with_temperature: chosen on validation data), through its recalibration where it was adapted to a sensor
    (meta "recalibration", with_recalibration). Every prediction goes through here."""
    probs = network_probabilities(loaded, coords, features, seed)
    if loaded.trees is not None:
        stats = loaded.trees.log_probabilities(pair_statistics(features))
        probs = combine(probs, stats, loaded.trees.weight).astype(np.float32)
    probs = with_temperature(with_prior(probs, loaded.class_prior), loaded.meta.get("temperature"))
    return with_recalibration(probs, loaded.meta.get("recalibration"))
