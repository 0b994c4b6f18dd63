"""Per-pair statistics of the eight point features: the input of the statistics trees (fact.learn.trees).

The network pools its point features by a global average; these are the distributions themselves:
quantiles and means of each feature channel over the target's points, the source's points and both,
plus the joint-minus-own entropy by range band. One row of STAT_NAMES values per pair, computed from
the same (2048, 8) matrix the network takes, so nothing is extracted twice.
"""

from __future__ import annotations

import numpy as np

from fact.features.local import FEATURE_INDEX, SINKHORN_EMPTY

QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)
RANGE_BANDS_M = ((0.0, 8.0), (8.0, 16.0), (16.0, 30.0), (30.0, np.inf))
_SETS = ("target", "source", "both")
_CHANNELS = (
    "entropy_gain",  # entropy_joint - entropy_own: CorAl's quantity, ~0 where the clouds agree
    "entropy_joint",
    "entropy_own",
    "log1p_sinkhorn",  # over points whose neighbourhood holds the other cloud (SINKHORN_EMPTY excluded)
    "covisibility_score",
    "log_count_ratio",  # log(count_ratio_joint / count_ratio_own)
    "range",
)
_SUMMARIES = tuple(f"q{round(q * 100):02d}" for q in QUANTILES) + ("mean",)

STAT_NAMES: tuple[str, ...] = (
    tuple(f"{s}.{c}.{m}" for s in _SETS for c in _CHANNELS for m in _SUMMARIES)
    + tuple(f"{s}.sinkhorn_empty_share" for s in _SETS)
    + ("both.entropy_gain.covisibility_weighted_mean",)
    + tuple(f"band{lo:g}-{hi:g}m.{m}" for lo, hi in RANGE_BANDS_M for m in ("entropy_gain.median", "share"))
)
STATS_VERSION = "pairstats/1"  # stored with the trees; bump when a statistic's definition changes


def _channels(f: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """The per-point channel values of one pair's (N, 8) features, and the non-empty-Sinkhorn mask."""
    i = FEATURE_INDEX
    gain = f[:, i["entropy_joint"]] - f[:, i["entropy_own"]]
    sk = f[:, i["sinkhorn"]]
    has_other = sk > SINKHORN_EMPTY / 2
    ratio = np.log(np.maximum(f[:, i["count_ratio_joint"]], 1e-12) / np.maximum(f[:, i["count_ratio_own"]], 1e-12))
    chans = [gain, f[:, i["entropy_joint"]], f[:, i["entropy_own"]], np.log1p(np.maximum(sk, 0.0)),
             f[:, i["covisibility_score"]], ratio, f[:, i["range"]]]  # fmt: skip
    return chans, has_other


def _summary(v: np.ndarray) -> list[float]:
    """Quantiles and mean of v; zeros for an empty selection."""
    if len(v) == 0:
        return [0.0] * len(_SUMMARIES)
    return [*np.quantile(v, QUANTILES), float(v.mean())]


def pair_statistics(features: np.ndarray) -> np.ndarray:
    """(n, len(STAT_NAMES)) float64 statistics of n pairs' features (n, N, 8) (or one pair's (N, 8))."""
    feats = np.asarray(features, np.float64)
    if feats.ndim == 2:
        return pair_statistics(feats[None])[0]
    rows = []
    for f in feats:
        chans, has_other = _channels(f)
        source = f[:, FEATURE_INDEX["origin"]] > 0.5
        sets = (~source, source, np.ones(len(f), bool))
        row: list[float] = []
        for sel in sets:
            for k, c in enumerate(chans):
                row += _summary(c[sel & has_other] if _CHANNELS[k] == "log1p_sinkhorn" else c[sel])
        row += [float((~has_other[sel]).mean()) if sel.any() else 0.0 for sel in sets]
        w = f[:, FEATURE_INDEX["covisibility_score"]]
        row.append(float((w * chans[0]).sum() / max(w.sum(), 1e-12)))
        rng = f[:, FEATURE_INDEX["range"]]
        for lo, hi in RANGE_BANDS_M:
            band = (rng >= lo) & (rng < hi)
            row += [float(np.median(chans[0][band])) if band.any() else 0.0, float(band.mean())]
        rows.append(row)
    return np.asarray(rows, np.float64).reshape(len(feats), len(STAT_NAMES))
