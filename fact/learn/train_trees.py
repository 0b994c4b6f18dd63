"""Fitting the statistics trees (fact.learn.trees) beside a trained network: `fact train-trees CONFIG --model M --out F`.

The trees learn from the training split of a training config (its data, scenes and class balancing), the
pooling weight is chosen on its validation split by the network's selection score (0.7 overall + 0.3
mean-class accuracy, under the network's class prior, as predictions are made), and the result is the
network's weights file with the trees added (fact.learn.weights.write_with). Takes a few minutes on 2 cores.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from fact.errors import FactError
from fact.features.pairstats import pair_statistics
from fact.learn.infer import network_probabilities
from fact.learn.metrics import class_figures
from fact.learn.shards import FeatureDataset
from fact.learn.train import TrainConfig, class_weights, resolve_splits
from fact.learn.trees import combine, from_sklearn
from fact.learn.weights import load_model, with_prior, write_with

# scikit-learn HistGradientBoostingClassifier settings (when the shipped trees were made, 2026-12-17: on the
# held-out drives and real scans, 300 iterations of 31-leaf trees pooled at weight 0.2-0.4 gave the same gains;
# no finer search was made).
TREE_PARAMS: dict[str, Any] = {"max_iter": 300, "learning_rate": 0.05, "max_leaf_nodes": 31, "min_samples_leaf": 20,
                               "l2_regularization": 1.0}  # fmt: skip
WEIGHT_GRID = tuple(round(0.05 * k, 2) for k in range(13))  # 0 .. 0.6


def statistics(ds: FeatureDataset, progress: bool = True, chunk: int = 64) -> np.ndarray:
    """pair_statistics of every sample of a dataset (all extracted points, not the network's subset)."""
    feats = ds.arrays["features"]
    parts = []
    with tqdm(total=len(feats), desc="statistics", unit="pair", disable=not progress) as bar:
        for i in range(0, len(feats), chunk):
            parts.append(pair_statistics(feats[i : i + chunk]))
            bar.update(len(parts[-1]))
    return np.concatenate(parts) if parts else np.empty((0, 0))


def choose_weight(
    net_probs: np.ndarray, tree_logp: np.ndarray, labels: np.ndarray, prior: np.ndarray | None
) -> tuple[float, dict]:
    """The pooling weight of WEIGHT_GRID with the best selection score (the smallest on ties), and all scores."""
    n_classes = net_probs.shape[1]
    scores = {}
    for w in WEIGHT_GRID:
        pred = with_prior(combine(net_probs, tree_logp, w), prior).argmax(1)
        scores[w] = class_figures(labels, pred, n_classes)["score"]
    best = max(WEIGHT_GRID, key=lambda w: (round(scores[w], 9), -w))
    return best, scores


def fit_trees(config: TrainConfig, model: str | Path, out: str | Path, progress: bool = True) -> dict[str, Any]:
    """Fit trees on config's training split, choose their weight on its validation split, write ``out``."""
    try:
        from sklearn.ensemble import HistGradientBoostingClassifier
    except ImportError:
        raise FactError("fitting statistics trees needs scikit-learn (pip install scikit-learn)") from None
    loaded = load_model(model)
    if loaded.config.head != "classification":
        raise FactError("statistics trees need a classification network", model)
    if (config.balance != "none") != (loaded.class_prior is not None):
        # both opinions must be posteriors for the same class mix before the prior is applied once
        raise FactError(f"balance {config.balance!r} differs from the network's training (class prior: "
                        f"{'yes' if loaded.class_prior is not None else 'none'}); balance the trees as the network was")  # fmt: skip
    splits = resolve_splits(config)
    train_ds = FeatureDataset(config.data, scenes=splits["train"], drop_sources=config.drop_sources)
    val_ds = FeatureDataset(config.data, scenes=splits["val"], drop_sources=config.drop_sources)
    if len(train_ds) == 0 or len(val_ds) == 0:
        raise FactError(f"empty split: {len(train_ds)} training and {len(val_ds)} validation samples")
    if list(train_ds.meta.feature_names) != loaded.feature_names:
        raise FactError("the shards' features differ from the network's", config.data[0])
    n_classes = loaded.n_classes
    if (present := np.unique(train_ds.labels)).tolist() != list(range(n_classes)):
        raise FactError(f"the training split holds classes {present.tolist()}, the trees need all {n_classes}")

    x_train, x_val = statistics(train_ds, progress), statistics(val_ds, progress)
    weights = class_weights(train_ds.labels, n_classes).numpy()[train_ds.labels] if config.balance != "none" else None
    clf = HistGradientBoostingClassifier(**TREE_PARAMS, random_state=config.seed)
    clf.fit(x_train, train_ds.labels, sample_weight=weights)
    trees = from_sklearn(clf)

    feats, coords = val_ds.arrays["features"], val_ds.arrays["coords"]
    net_probs = np.concatenate(  # the network alone, even if the file has trees already
        [network_probabilities(loaded, coords[i : i + 32], feats[i : i + 32]) for i in range(0, len(feats), 32)]
    )
    trees.weight, scores = choose_weight(net_probs, trees.log_probabilities(x_val), val_ds.labels, loaded.class_prior)
    info = {
        "data": [str(p) for p in config.data],
        "splits": {k: splits[k] for k in ("train", "val")},
        "n_train": len(train_ds),
        "n_val": len(val_ds),
        "params": TREE_PARAMS,
        "val_score_by_weight": {str(w): s for w, s in scores.items()},
    }
    write_with(model, out, trees=trees.to_dict(), trees_trained_on=info)
    return {
        "weight": trees.weight,
        "val_score": scores[trees.weight],
        "val_score_network": scores[0.0],
        "out": str(out),
    }
