"""A classical score with no learning, the baseline a learned model must beat on the user's own scans.

The score of a pair is its mean joint-minus-own differential entropy over the sampled points (CorAl's
quantity: about zero where the two clouds agree, growing with misalignment). Four thresholds turn it into
the five classes; they are fitted to maximise exact accuracy (an exact dynamic programme over the sorted
scores) and reported by k-fold cross-validation: each fold is classified by thresholds fitted on the others.
"""

from __future__ import annotations

import numpy as np

from fact.errors import FactError
from fact.features.local import FEATURE_INDEX


def entropy_gain(features: np.ndarray) -> np.ndarray:
    """Mean joint-minus-own entropy of each pair's points: features (n, N, 8) -> (n,) (or (N, 8) -> a float)."""
    f = np.asarray(features, np.float64)
    gain = (f[..., FEATURE_INDEX["entropy_joint"]] - f[..., FEATURE_INDEX["entropy_own"]]).mean(-1)
    return float(gain) if gain.ndim == 0 else gain


def worst_where_missing(x) -> np.ndarray:
    """Scores that grow with the misalignment, a non-finite one (no inlier, no overlap) made the worst: above
    every finite one."""
    x = np.asarray(x, np.float64)
    top = np.nanmax(x[np.isfinite(x)]) if np.isfinite(x).any() else 0.0
    return np.where(np.isfinite(x), x, top + 1.0)


def fit_thresholds(scores: np.ndarray, labels: np.ndarray, n_classes: int) -> np.ndarray:
    """The n_classes - 1 increasing thresholds that classify the most ``labels`` right by ``scores``
    (class k between thresholds k-1 and k): the best non-decreasing labelling of the sorted scores."""
    s, y = np.asarray(scores, np.float64), np.asarray(labels, np.int64)
    if len(s) == 0 or len(s) != len(y) or not np.isfinite(s).all():
        raise FactError("thresholds need finite scores, one per label")
    order = np.argsort(s, kind="stable")
    s, y = s[order], y[order]
    n = len(s)
    best = np.zeros((n + 1, n_classes))  # best[i, c]: most hits among the first i scores, the i-th in class c
    came = np.zeros((n + 1, n_classes), np.int64)
    for i in range(1, n + 1):
        hit = (np.arange(n_classes) == y[i - 1]).astype(float)
        prev = np.maximum.accumulate(best[i - 1])  # the previous score in any class <= c
        arg = np.array([int(np.argmax(best[i - 1][: c + 1])) for c in range(n_classes)])  # its class
        best[i], came[i] = prev + hit, arg
    cls = np.zeros(n, np.int64)
    c = int(np.argmax(best[n]))
    for i in range(n, 0, -1):  # back through the choices
        cls[i - 1] = c
        c = came[i, c]
    thresholds = []
    for k in range(1, n_classes):  # between the last score below class k and the first at or above it
        above = np.flatnonzero(cls >= k)
        if len(above) == 0:
            thresholds.append(np.inf)
        elif above[0] == 0:
            thresholds.append(-np.inf)
        else:
            thresholds.append(0.5 * (s[above[0] - 1] + s[above[0]]))
    return np.asarray(thresholds)


def classify(scores: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """Class of each score: how many thresholds it reaches."""
    return np.searchsorted(np.asarray(thresholds), np.asarray(scores, np.float64), side="right")


def cross_validated(
    scores: np.ndarray, labels: np.ndarray, n_classes: int, folds: int = 2, seed: int = 0
) -> np.ndarray:
    """Each score's class from thresholds fitted on the other folds (a seeded random split)."""
    s, y = np.asarray(scores, np.float64), np.asarray(labels, np.int64)
    if len(s) < folds:
        raise FactError(f"cross-validation over {folds} folds needs at least {folds} pairs")
    fold = np.random.default_rng(seed).permutation(len(s)) % folds
    pred = np.zeros(len(s), np.int64)
    for k in range(folds):
        pred[fold == k] = classify(s[fold == k], fit_thresholds(s[fold != k], y[fold != k], n_classes))
    return pred
