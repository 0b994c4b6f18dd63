"""Scoring predictions against ground truth: class figures, detection of bad edges, a confusion-matrix picture."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fact.geometry import BAD_CLASS, N_CLASSES, class_label
from fact.learn.metrics import class_figures


def pcr_metrics(true: np.ndarray, pred: np.ndarray, p_bad: np.ndarray | None = None) -> dict:
    """The class figures (fact.learn.metrics.class_figures) and the detection of epsilon >= 0.25 m edges.

    Detection uses the predicted class (>= 3) and, when ``p_bad`` (P(class >= 3)) is given, also the best
    recall reachable at precision >= 0.9 over thresholds on p_bad. A figure with nothing to count (recall
    without bad edges) is None, so that the report stays valid JSON.
    """
    true, pred = np.asarray(true, int), np.asarray(pred, int)
    bad, flagged = true >= BAD_CLASS, pred >= BAD_CLASS
    tp = int((bad & flagged).sum())
    out = {
        **class_figures(true, pred, N_CLASSES),
        "bad_recall": tp / int(bad.sum()) if bad.any() else None,
        "bad_precision": tp / int(flagged.sum()) if flagged.any() else None,
        "n_bad": int(bad.sum()),
    }
    if p_bad is not None and bad.any():
        out["recall_at_precision_0.9"] = recall_at_precision(bad, np.asarray(p_bad, float), 0.9)
    return out


def recall_at_precision(positive: np.ndarray, score: np.ndarray, min_precision: float) -> float:
    """Highest recall over score thresholds whose precision is at least min_precision (0 if none)."""
    order = np.argsort(-score, kind="stable")
    hits = np.cumsum(positive[order])
    precision = hits / np.arange(1, len(order) + 1)
    recall = hits / max(int(positive.sum()), 1)
    ok = precision >= min_precision
    return float(recall[ok].max()) if ok.any() else 0.0


def confusion_png(cm: np.ndarray, path: str | Path, title: str = "", labels: list[str] | None = None) -> Path:
    """Draw a confusion matrix (rows true, columns predicted) with counts, as a PNG; ``labels`` name the classes
    (default: the five classes')."""
    from PIL import Image, ImageDraw

    cm = np.asarray(cm)
    n, cell, pad = len(cm), 70, 150
    labels = labels or [class_label(i) for i in range(n)]
    img = Image.new("RGB", (pad + n * cell + 20, pad + n * cell + 40), "white")
    d = ImageDraw.Draw(img)
    rows = cm / np.maximum(cm.sum(1, keepdims=True), 1)
    for i in range(n):
        for j in range(n):
            v = rows[i, j]
            shade = int(255 - 200 * v)
            x, y = pad + j * cell, pad + i * cell
            d.rectangle([x, y, x + cell - 2, y + cell - 2], fill=(shade, shade, 255))
            d.text((x + cell // 2 - 12, y + cell // 2 - 6), str(int(cm[i, j])), fill="black" if v < 0.6 else "white")
        d.text((8, pad + i * cell + cell // 2 - 6), f"true {labels[i]}", fill="black")
        d.text((pad + i * cell + 4, pad - 20), f"pred {labels[i].split()[0]}", fill="black")
    d.text((8, 10), title, fill="black")
    img.save(path)
    return Path(path)
