"""Statistics trees: gradient-boosted trees on a pair's feature statistics (fact.features.pairstats), second opinion
to the network.

Fitted with scikit-learn's HistGradientBoostingClassifier (class-balanced sample weights, so that its
posteriors, like the network's, are for equally likely classes), then flattened into plain arrays so a
weights file holds them and loads with torch.load(weights_only=True); prediction is numpy only.
`fact train-trees` fits them on a training config's split and stores them beside the network
(fact.learn.weights); fact.predict pools the two (``combine``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from fact.errors import FactError
from fact.features.pairstats import STAT_NAMES, STATS_VERSION

_ARRAYS = ("feature", "threshold", "left", "right", "value", "leaf", "missing_left")


@dataclass
class TreeEnsemble:
    """Boosted trees for C classes: raw score_c = baseline_c + sum over iterations of tree (it, c)'s leaf.

    Nodes of all trees are concatenated; ``roots`` (iterations, C) indexes each tree's root, ``left`` /
    ``right`` are absolute node indices. A split sends x[feature] <= threshold left (NaN by missing_left).
    """

    baseline: np.ndarray  # (C,)
    roots: np.ndarray  # (iterations, C) int
    feature: np.ndarray  # (nodes,) int
    threshold: np.ndarray  # (nodes,) float64
    left: np.ndarray  # (nodes,) int
    right: np.ndarray  # (nodes,) int
    value: np.ndarray  # (nodes,) float64, the leaf's score
    leaf: np.ndarray  # (nodes,) bool
    missing_left: np.ndarray  # (nodes,) bool
    weight: float = 0.3  # its share in the pooled log-probabilities (combine)

    @property
    def n_classes(self) -> int:
        return len(self.baseline)

    def raw_scores(self, stats: np.ndarray) -> np.ndarray:
        """(n, C) summed leaf scores for statistics rows (n, len(STAT_NAMES))."""
        x = np.asarray(stats, np.float64)
        if x.ndim != 2 or x.shape[1] != len(STAT_NAMES):
            raise FactError(f"statistics of shape {x.shape}, expected (n, {len(STAT_NAMES)})")
        node = np.broadcast_to(self.roots.reshape(1, -1), (len(x), self.roots.size)).copy()  # (n, trees)
        while True:
            inner = ~self.leaf[node]
            if not inner.any():
                break
            r, t = np.nonzero(inner)
            nd = node[r, t]
            v = x[r, self.feature[nd]]
            go_left = np.where(np.isnan(v), self.missing_left[nd], v <= self.threshold[nd])
            node[r, t] = np.where(go_left, self.left[nd], self.right[nd])
        scores = self.value[node].reshape(len(x), *self.roots.shape).sum(1)
        return scores + self.baseline

    def log_probabilities(self, stats: np.ndarray) -> np.ndarray:
        """(n, C) log-softmax of the raw scores: balanced-class log-posteriors."""
        s = self.raw_scores(stats)
        s = s - s.max(1, keepdims=True)
        return s - np.log(np.exp(s).sum(1, keepdims=True))

    def to_dict(self) -> dict:
        """Plain tensors and numbers for a weights file."""
        d = {k: torch.from_numpy(np.ascontiguousarray(getattr(self, k))) for k in _ARRAYS}
        return {"stats_version": STATS_VERSION, "stat_names": list(STAT_NAMES), "weight": float(self.weight),
                "baseline": torch.from_numpy(self.baseline.copy()), "roots": torch.from_numpy(self.roots.copy()), **d}  # fmt: skip

    @classmethod
    def from_dict(cls, d: dict) -> TreeEnsemble:
        """Inverse of to_dict, checking that the statistics and array shapes are this version's."""
        if d.get("stats_version") != STATS_VERSION or list(d.get("stat_names", [])) != list(STAT_NAMES):
            raise FactError(
                f"statistics trees built on {d.get('stats_version')!r}, this version computes {STATS_VERSION!r}"
            )
        try:
            a = {k: np.asarray(d[k]) for k in (*_ARRAYS, "baseline", "roots")}
            weight = float(d["weight"])
        except (KeyError, TypeError, ValueError) as exc:
            raise FactError(f"statistics trees incomplete ({exc})") from None
        n = len(a["feature"])
        inner = ~a["leaf"].astype(bool)
        ok = (
            all(len(a[k]) == n for k in _ARRAYS)
            and a["roots"].ndim == 2
            and a["roots"].shape[1] == len(a["baseline"])
            and ((a["roots"] >= 0) & (a["roots"] < n)).all()
            and ((a["feature"][inner] >= 0) & (a["feature"][inner] < len(STAT_NAMES))).all()
            and all(((a[k][inner] > np.flatnonzero(inner)) & (a[k][inner] < n)).all() for k in ("left", "right"))
            and 0.0 <= weight <= 1.0
        )
        if not ok:
            raise FactError("statistics trees malformed (node indices, features or weight out of range)")
        return cls(a["baseline"].astype(np.float64), a["roots"].astype(np.int64), a["feature"].astype(np.int64),
                   a["threshold"].astype(np.float64), a["left"].astype(np.int64), a["right"].astype(np.int64),
                   a["value"].astype(np.float64), a["leaf"].astype(bool), a["missing_left"].astype(bool), weight)  # fmt: skip


def from_sklearn(clf, weight: float = 0.3) -> TreeEnsemble:
    """Flatten a fitted HistGradientBoostingClassifier (numerical splits only) into a TreeEnsemble."""
    n_classes = len(clf.classes_)
    if list(clf.classes_) != list(range(n_classes)):
        raise FactError(f"classes {list(clf.classes_)} are not 0..{n_classes - 1}")
    parts, roots, offset = [], [], 0
    for iteration in clf._predictors:  # one TreePredictor per class (one in all for two classes)
        if len(iteration) != n_classes:
            raise FactError("binary boosted trees are not supported; fit at least three classes")
        row = []
        for tree in iteration:
            nodes = tree.nodes
            if nodes["is_categorical"].any():
                raise FactError("categorical splits are not supported")
            row.append(offset)
            parts.append((nodes, offset))
            offset += len(nodes)
        roots.append(row)
    cat = lambda f, dtype: np.concatenate([n[f].astype(dtype) for n, _ in parts])  # noqa: E731
    shift = np.concatenate([np.full(len(n), o) for n, o in parts])
    leaf = cat("is_leaf", bool)
    left = np.where(leaf, 0, cat("left", np.int64) + shift)
    right = np.where(leaf, 0, cat("right", np.int64) + shift)
    return TreeEnsemble(np.asarray(clf._baseline_prediction, np.float64).reshape(-1), np.asarray(roots, np.int64),
                        cat("feature_idx", np.int64), cat("num_threshold", np.float64), left, right,
                        cat("value", np.float64), leaf, cat("missing_go_to_left", bool), weight)  # fmt: skip


def combine(net_probs: np.ndarray, tree_logp: np.ndarray, weight: float) -> np.ndarray:
    """Log-linear pool of the network's and the trees' balanced posteriors: p ~ p_net^(1-w) p_trees^w."""
    logp = (1.0 - weight) * np.log(np.clip(np.asarray(net_probs, np.float64), 1e-12, None)) + weight * tree_logp
    logp -= logp.max(1, keepdims=True)
    p = np.exp(logp)
    return p / p.sum(1, keepdims=True)
