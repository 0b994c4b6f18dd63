"""Classification figures, one definition for training, tree fitting and evaluation."""

from __future__ import annotations

from typing import Any

import numpy as np

SELECTION_WEIGHTS = (0.7, 0.3)  # checkpoint selection: overall and mean-class accuracy


def class_figures(true: np.ndarray, pred: np.ndarray, n_classes: int) -> dict[str, Any]:
    """Count, exact, mean-class (over the classes present) and within-one accuracy, confusion (rows true), and
    the selection score. Accuracies of no items are None, so that a report stays valid JSON."""
    true, pred = np.asarray(true, int), np.asarray(pred, int)
    cm = np.zeros((n_classes, n_classes), np.int64)
    np.add.at(cm, (true, pred), 1)
    support = cm.sum(1)
    n = len(true)
    acc = float(np.trace(cm) / n) if n else None
    mca = float((np.diag(cm)[support > 0] / support[support > 0]).mean()) if n else None
    return {
        "n": n,
        "accuracy": acc,
        "mean_class_accuracy": mca,
        "within_one": float((np.abs(true - pred) <= 1).mean()) if n else None,
        "confusion": cm.tolist(),
        "score": SELECTION_WEIGHTS[0] * acc + SELECTION_WEIGHTS[1] * mca if n else None,
    }
