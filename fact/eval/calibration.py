"""Whether the class probabilities mean what they say: expected calibration error, the reliability diagram,
and temperature scaling.

ECE: the predictions binned by confidence (the top class's probability) into equal-width bins; the mean over
bins, weighted by their share, of |accuracy - mean confidence|. Temperature scaling divides the log
probabilities by T (T > 1 softens, T < 1 sharpens) and renormalises; it never changes the predicted class.
T is chosen by the negative log likelihood on validation data, never on the data it is reported on.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import minimize, minimize_scalar

from fact.errors import FactError
from fact.learn.weights import LOG_FLOOR, with_recalibration, with_temperature

ECE_BINS = 15
T_BOUNDS = (0.05, 20.0)
RECALIBRATION_REG = 0.003  # the penalty on (W - I, b): measured on the real probes' rows (fit on half, score the rest)


def rows_probabilities(rows: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """The probabilities (n, C) and true classes (n,) of scored rows (predictions.json edges, probe pairs)."""
    return np.array([r["probabilities"] for r in rows]), np.array([r["true_class"] for r in rows])


def _checked(probs: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p, y = np.asarray(probs, np.float64), np.asarray(labels)
    if p.ndim != 2 or len(p) != len(y) or len(p) == 0:
        raise FactError(f"calibration needs (n, C) probabilities and n labels, got {p.shape} and {y.shape}")
    if y.min() < 0 or y.max() >= p.shape[1]:
        raise FactError(f"labels must lie in 0..{p.shape[1] - 1}")
    return p, y.astype(np.int64)


def reliability(probs: np.ndarray, labels: np.ndarray, bins: int = ECE_BINS) -> list[dict]:
    """Per confidence bin: its bounds, count, mean confidence and accuracy (None when empty)."""
    p, y = _checked(probs, labels)
    conf, hit = p.max(1), p.argmax(1) == y
    which = np.minimum((conf * bins).astype(int), bins - 1)
    out = []
    for b in range(bins):
        m = which == b
        out.append({"lo": b / bins, "hi": (b + 1) / bins, "n": int(m.sum()),
                    "confidence": float(conf[m].mean()) if m.any() else None,
                    "accuracy": float(hit[m].mean()) if m.any() else None})  # fmt: skip
    return out


def expected_calibration_error(probs: np.ndarray, labels: np.ndarray, bins: int = ECE_BINS) -> float:
    """ECE over equal-width confidence bins (see the module docstring)."""
    n = len(labels)
    return float(sum(b["n"] / n * abs(b["accuracy"] - b["confidence"]) for b in reliability(probs, labels, bins)
                     if b["n"]))  # fmt: skip


def fit_temperature(probs: np.ndarray, labels: np.ndarray) -> float:
    """The temperature that minimises the negative log likelihood of ``labels`` (validation data)."""
    p, y = _checked(probs, labels)

    def nll(log_t: float) -> float:
        q = with_temperature(p, float(np.exp(log_t)))
        return float(-np.log(np.clip(q[np.arange(len(y)), y], 1e-12, 1.0)).mean())

    lo, hi = np.log(T_BOUNDS)
    return float(np.exp(minimize_scalar(nll, bounds=(lo, hi), method="bounded", options={"xatol": 1e-4}).x))


def fit_recalibration(probs: np.ndarray, labels: np.ndarray, reg: float = RECALIBRATION_REG) -> dict:
    """Matrix scaling (fact.learn.weights.with_recalibration): the W, b that minimise the negative log likelihood
    of ``labels`` plus ``reg`` x (|W - I|^2 + |b|^2), so that few samples leave the map near the identity.
    Unlike a temperature it may change the predicted class: it undoes a shift of the classes on a new sensor."""
    p, y = _checked(probs, labels)
    n, C = p.shape
    X, Y, eye = np.log(np.clip(p, LOG_FLOOR, 1.0)), np.eye(C)[y], np.eye(C)

    def loss(theta: np.ndarray) -> tuple[float, np.ndarray]:
        W, b = theta[: C * C].reshape(C, C), theta[C * C :]
        z = X @ W.T + b
        z -= z.max(1, keepdims=True)
        logq = z - np.log(np.exp(z).sum(1, keepdims=True))
        G = (np.exp(logq) - Y) / n
        value = -logq[np.arange(n), y].mean() + reg * (((W - eye) ** 2).sum() + (b**2).sum())
        return value, np.r_[(G.T @ X + 2 * reg * (W - eye)).ravel(), G.sum(0) + 2 * reg * b]

    theta = minimize(loss, np.r_[eye.ravel(), np.zeros(C)], jac=True, method="L-BFGS-B").x
    fit = {"weight": theta[: C * C].reshape(C, C).tolist(), "bias": theta[C * C :].tolist()}
    with_recalibration(p[:1], fit)  # a fit that cannot be applied is a bug here, not in a later prediction
    return fit


def reliability_png(probs: np.ndarray, labels: np.ndarray, path: str | Path, title: str = "") -> Path:
    """The reliability diagram: accuracy against confidence per bin (bars, widths by share), the diagonal."""
    from PIL import Image, ImageDraw

    rows = reliability(probs, labels)
    W, pad = 420, 50
    img = Image.new("RGB", (W + 2 * pad, W + 2 * pad), "white")
    d = ImageDraw.Draw(img)
    n = max(sum(r["n"] for r in rows), 1)

    def xy(x: float, y: float) -> tuple[float, float]:
        return pad + x * W, pad + (1 - y) * W

    d.rectangle((*xy(0, 1), *xy(1, 0)), outline="black")
    for r in rows:
        if r["n"]:
            shade = int(230 - 180 * min(1.0, 5 * r["n"] / n))
            d.rectangle((*xy(r["lo"], r["accuracy"]), *xy(r["hi"], 0)), fill=(shade, shade, 255), outline="navy")
    d.line((*xy(0, 0), *xy(1, 1)), fill="red", width=2)
    for v in (0.0, 0.5, 1.0):
        x, y = xy(v, v)
        d.text((x - 8, pad + W + 3), f"{v:.1f}", fill="black")
        d.text((pad - 28, y - 6), f"{v:.1f}", fill="black")
    ece = expected_calibration_error(probs, labels)
    d.text((pad, 10), f"{title}  ECE {ece:.3f}  (n {n})", fill="black")
    d.text((pad + W // 2 - 40, pad + W + 18), "confidence", fill="black")
    d.text((5, pad - 15), "accuracy", fill="black")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    img.save(out)
    return out
