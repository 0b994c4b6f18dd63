"""CorAl (Adolfsson et al. 2021; the FACT paper's Sec. 2.1), the learned classifier's classical baseline.

Per point of the registered pair, the differential entropy of its neighbourhood in the joint cloud and in its
own cloud (radius r = d sin(alpha), d the distance to its own sensor, alpha the vertical resolution, clipped to
[r_min, r_max]); per pair the paper's eq. 1 features H_joint = sum h_joint / |P01| and H_sep = sum h_own / |P01|
over the points that count: those whose joint neighbourhood holds points of both clouds (the overlap) and whose
own holds enough points for a covariance, less the lowest-entropy share (degenerate, near-planar neighbourhoods whose log-determinant swamps the mean). Too
little overlap is reported, not guessed: CoralFeatures.enough_overlap. A logistic regression on (H_joint,
H_sep) is the binary classifier; the ordinal form for the five classes stacks one per boundary ("class >= k").
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fact.baselines.classical import worst_where_missing
from fact.errors import FactError
from fact.features.local import gaussian_entropy, segment_covariances
from fact.features.pair import align_pair, ball_neighbourhoods
from fact.sensors import SensorModel


@dataclass(frozen=True)
class CoralSettings:
    """CorAl's parameters (radius bounds and rejected share tuned on validation data: ``tune``)."""

    r_min_m: float = 0.3
    r_max_m: float = 2.0
    reject_share: float = 0.1  # of the overlapping points, the lowest joint entropies dropped
    min_points: int = 6  # in a point's own neighbourhood, for its covariance to mean anything
    min_overlap_share: float = 0.05  # of the points: less is too little overlap to judge
    max_points: int = 6000  # points per cloud whose neighbourhoods are measured (a seeded random subset)
    seed: int = 0


@dataclass
class CoralFeatures:
    """One pair's CorAl measurement."""

    h_joint: float  # H_joint, mean joint entropy per counted point (nats)
    h_sep: float  # H_sep, mean own-cloud entropy per counted point
    overlap_share: float  # of the measured points, those that count (both clouds near, enough points)
    n_counted: int
    enough_overlap: bool

    @property
    def gain(self) -> float:
        """H_joint - H_sep: about zero for an aligned pair, growing with the misalignment."""
        return self.h_joint - self.h_sep


@dataclass
class PointEntropies:
    """Per measured point of a pair: its joint and own-cloud entropies and whether it counts (overlap)."""

    h_joint: np.ndarray
    h_own: np.ndarray
    counts: np.ndarray  # bool: its joint neighbourhood holds the other cloud, its own enough points


def point_entropies(
    target_pts: np.ndarray, source_pts: np.ndarray, T_target_source: np.ndarray, sensor: SensorModel,
    settings: CoralSettings = CoralSettings(),
) -> PointEntropies:  # fmt: skip
    """The entropies of the sampled points of both clouds at T (radius bounds and sampling of ``settings``)."""
    s = settings
    if not (0 < s.r_min_m <= s.r_max_m and 0 <= s.reject_share < 1 and s.max_points >= 1):
        raise FactError(f"bad CorAl settings {asdict(s)}")
    pair = align_pair(target_pts, source_pts, T_target_source, sensor)
    clouds, centres = (pair.p0, pair.p1), (pair.c0, pair.c1)
    if min(len(c) for c in clouds) < 4:
        raise FactError("CorAl needs at least 4 points in each cloud")
    rng = np.random.default_rng(s.seed)
    queries = [np.sort(rng.choice(len(c), min(len(c), s.max_points), replace=False)) for c in clouds]
    joint = np.vstack(clouds)
    side = np.r_[np.zeros(len(clouds[0]), np.int8), np.ones(len(clouds[1]), np.int8)]
    h_joint, h_own, both = [], [], []
    for i in (0, 1):
        q = clouds[i][queries[i]]
        r = np.clip(np.linalg.norm(q - centres[i], axis=1) * np.sin(sensor.vertical_resolution_rad),
                    s.r_min_m, s.r_max_m)  # fmt: skip
        flat, seg, starts = ball_neighbourhoods(joint, q, r)
        v = joint[flat] - q[seg]
        _, cov_joint = segment_covariances(v, starts)
        n_own, cov_own = segment_covariances(v, starts, side[flat] == i)
        h_joint.append(gaussian_entropy(cov_joint))
        h_own.append(gaussian_entropy(cov_own))
        other = np.add.reduceat((side[flat] != i).astype(np.int64), starts) if len(flat) else np.zeros(len(q), int)
        both.append((other > 0) & (n_own >= s.min_points))
    return PointEntropies(np.concatenate(h_joint), np.concatenate(h_own), np.concatenate(both))


def aggregate(points: PointEntropies, settings: CoralSettings = CoralSettings()) -> CoralFeatures:
    """The pair's eq. 1 features over the points that count, less the lowest-entropy share."""
    hj, ho, ov = points.h_joint, points.h_own, points.counts
    share = float(ov.mean()) if len(ov) else 0.0
    keep = np.flatnonzero(ov)
    if len(keep) and settings.reject_share > 0:
        keep = keep[np.argsort(hj[keep], kind="stable")[int(np.floor(settings.reject_share * len(keep))) :]]
    enough = share >= settings.min_overlap_share and len(keep) >= 10
    if not len(keep):
        return CoralFeatures(float("nan"), float("nan"), share, 0, False)
    return CoralFeatures(float(hj[keep].mean()), float(ho[keep].mean()), share, int(len(keep)), enough)


def coral_features(
    target_pts: np.ndarray,
    source_pts: np.ndarray,
    T_target_source: np.ndarray,
    sensor: SensorModel,
    settings: CoralSettings = CoralSettings(),
) -> CoralFeatures:
    """CorAl's two features of a pair at the estimate T_target_source (both clouds in their sensor frames)."""
    return aggregate(point_entropies(target_pts, source_pts, T_target_source, sensor, settings), settings)


# Points per cloud whose neighbourhoods are measured where many pairs are (the evaluation, the repair curve's
# queue): half the default's 6000, for time.
MANY_PAIRS_MAX_POINTS = 3000

# The settings CorAl is tuned over (`tune`): its radius bounds, and the share of lowest entropies rejected.
RADIUS_BOUNDS_M = ((0.2, 1.0), (0.3, 2.0), (0.5, 3.0))
REJECT_SHARES = (0.0, 0.1, 0.2, 0.3)


def setting_name(s: CoralSettings) -> str:
    """A grid setting's key in measurement rows, e.g. "r0.3-2.0_q0.1"."""
    return f"r{s.r_min_m:g}-{s.r_max_m:g}_q{s.reject_share:g}"


def grid_features(
    target_pts: np.ndarray, source_pts: np.ndarray, T_target_source: np.ndarray, sensor: SensorModel,
    radius_bounds=RADIUS_BOUNDS_M, reject_shares=REJECT_SHARES, max_points: int = CoralSettings.max_points,
) -> dict[str, CoralFeatures]:  # fmt: skip
    """CorAl's features at every setting of the grid (the neighbourhoods measured once per radius bound)."""
    out = {}
    for r_min, r_max in radius_bounds:
        base = CoralSettings(r_min_m=r_min, r_max_m=r_max, max_points=max_points)
        points = point_entropies(target_pts, source_pts, T_target_source, sensor, base)
        for q in reject_shares:
            s = CoralSettings(r_min_m=r_min, r_max_m=r_max, reject_share=q, max_points=max_points)
            out[setting_name(s)] = aggregate(points, s)
    return out


def finite_features(rows: list[CoralFeatures]) -> np.ndarray:
    """(n, 2) (H_joint, H_sep); a pair too thin to measure (NaN) takes the side of misalignment."""
    return np.c_[worst_where_missing([r.h_joint for r in rows]), worst_where_missing([r.h_sep for r in rows])]


def tune(per_setting: dict[str, list[CoralFeatures]], labels: np.ndarray, n_classes: int, folds: int = 2,
         seed: int = 0) -> tuple[str, dict[str, float]]:  # fmt: skip
    """The grid setting whose classifier classifies the validation pairs best, cross-validated over ``folds``
    (each fold by a classifier fitted on the others); returns it and every setting's accuracy. Ties: the first."""
    y = np.asarray(labels, np.int64)
    fold = np.random.default_rng(seed).permutation(len(y)) % folds
    scores = {}
    for name, rows in per_setting.items():
        X, hits = finite_features(rows), 0
        for k in range(folds):
            model = CoralClassifier(n_classes).fit(X[fold != k], y[fold != k])
            hits += int((model.predict(X[fold == k]) == y[fold == k]).sum())
        scores[name] = hits / len(y)
    best = max(scores, key=lambda k: scores[k])  # dicts keep the grid's order: the first of equals wins
    return best, scores


class CoralClassifier:
    """Logistic regression on (H_joint, H_sep): binary (aligned or not), or ordinal over n classes (one
    regression per boundary, P(class >= k); the class is the number of boundaries passed at 0.5)."""

    def __init__(self, n_classes: int = 2, C: float = 10.0):
        if n_classes < 2:
            raise FactError("CorAl classifies into 2 or more classes")
        self.n_classes, self.C = n_classes, C
        self._models: list = []

    def fit(self, X: np.ndarray, y: np.ndarray) -> CoralClassifier:
        from sklearn.linear_model import LogisticRegression
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        X, y = np.asarray(X, np.float64), np.asarray(y, np.int64)
        if len(X) != len(y) or not np.isfinite(X).all():
            raise FactError("CorAl is fitted on finite features, one row per label")
        self._models = []
        for k in range(1, self.n_classes):
            above = (y >= k).astype(int)
            if above.min() == above.max():  # one side empty: a constant answer
                self._models.append(float(above[0]))
                continue
            # balanced: each boundary's P = 0.5 sits between its two sides, however many pairs each holds
            model = make_pipeline(StandardScaler(), LogisticRegression(C=self.C, class_weight="balanced"))
            self._models.append(model.fit(X, above))
        return self

    def p_at_least(self, X: np.ndarray) -> np.ndarray:
        """(n, n_classes - 1) P(class >= k) for k = 1 .. n_classes - 1, made non-increasing in k."""
        if not self._models:
            raise FactError("CorAl classifier used before it was fitted")
        X = np.asarray(X, np.float64)
        cols = [np.full(len(X), m) if isinstance(m, float) else m.predict_proba(X)[:, 1] for m in self._models]
        return np.minimum.accumulate(np.stack(cols, axis=1), axis=1)

    def predict(self, X: np.ndarray) -> np.ndarray:
        return (self.p_at_least(X) >= 0.5).sum(axis=1)
