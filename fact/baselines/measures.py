"""Every baseline's measurement of one pair, and each turned into the five classes on a set of pairs with known
errors the fair way: cross-validated (CorAl's ordinal regression; four thresholds on each scalar score,
fact.baselines.classical), never fitted and scored on the same pairs."""

from __future__ import annotations

import numpy as np

from fact.baselines.classical import cross_validated, worst_where_missing
from fact.baselines.cloud_metrics import SINKHORN_POINTS, cloud_distances
from fact.baselines.coral import CoralClassifier, CoralSettings, coral_features
from fact.baselines.residuals import residuals
from fact.sensors import SensorModel

# Scalar scores that grow with the misalignment (fitness falls: its negative), each a threshold baseline, and
# their names in reports.
SCORES = {"coral_gain": "CorAl entropy gain", "neg_fitness": "ICP fitness", "point_rmse": "inlier RMSE (point)",
          "plane_rmse": "inlier RMSE (plane)", "gicp_rmse": "GICP residual", "chamfer_m": "Chamfer",
          "hausdorff_m": "Hausdorff", "sinkhorn": "Sinkhorn divergence"}  # fmt: skip


def pair_measures(target: np.ndarray, source: np.ndarray, T: np.ndarray, sensor: SensorModel, *,
                  coral_points: int = CoralSettings.max_points, sinkhorn_points: int = SINKHORN_POINTS) -> dict[str, float]:  # fmt: skip
    """CorAl's features, the registration residuals and the whole-cloud distances of one pair at T (CorAl's
    neighbourhoods and the Sinkhorn divergence on at most that many points a cloud)."""
    from fact.mapping.registration import crop_range

    c = coral_features(target, source, T, sensor, CoralSettings(max_points=coral_points))
    tgt, src = crop_range(target[:, :3], sensor), crop_range(source[:, :3], sensor)
    r = residuals(tgt, src, T)
    d = cloud_distances(tgt, src, T, sinkhorn_points=sinkhorn_points)
    return {"coral_h_joint": c.h_joint, "coral_h_sep": c.h_sep, "coral_gain": c.gain,
            "coral_overlap": c.overlap_share, "neg_fitness": -r.fitness, "point_rmse": r.point_rmse,
            "plane_rmse": r.plane_rmse, "gicp_rmse": r.gicp_rmse, "chamfer_m": d.chamfer_m,
            "hausdorff_m": d.hausdorff_m, "sinkhorn": d.sinkhorn}  # fmt: skip


def cross_validated_coral(rows: list[dict], true: np.ndarray, n_classes: int, folds: int = 2, seed: int = 0):
    """Each pair's class from CorAl's ordinal regression fitted on the other folds."""
    X = np.c_[
        worst_where_missing([r["coral_h_joint"] for r in rows]), worst_where_missing([r["coral_h_sep"] for r in rows])
    ]
    fold = np.random.default_rng(seed).permutation(len(rows)) % folds
    pred = np.zeros(len(rows), np.int64)
    for k in range(folds):
        model = CoralClassifier(n_classes).fit(X[fold != k], true[fold != k])
        pred[fold == k] = model.predict(X[fold == k])
    return pred


def baseline_predictions(rows: list[dict], true: np.ndarray, n_classes: int, seed: int = 0) -> dict[str, np.ndarray]:
    """method -> each pair's class: CorAl's regression and a threshold baseline per score in SCORES."""
    out = {"coral": cross_validated_coral(rows, true, n_classes, seed=seed)}
    for name in SCORES:
        out[name] = cross_validated(worst_where_missing([r[name] for r in rows]), true, n_classes, folds=2, seed=seed)
    return out
