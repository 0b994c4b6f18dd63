"""Errors of every class injected into one pair the user trusts: the model's figures on their own sensor and scans.

A mapping team that has a well registered pair of its own scans (checked by hand, or from a survey) learns how
far to trust FACT on that sensor and place: the pair is scored at its transform, then with perturbations drawn
as the errors evaluation set draws them (a class drawn in turn, an epsilon uniform in it, a random rotation
axis and translation direction), and the predictions are scored against the injected epsilon. Beside them,
the classical baseline on the same pairs (fact.baselines.classical: the mean entropy gain, its thresholds
cross-validated over two folds): what the learned model must beat on the user's scans.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from fact.baselines.classical import cross_validated, entropy_gain
from fact.baselines.measures import baseline_predictions, pair_measures
from fact.errors import FactError
from fact.eval.calibration import expected_calibration_error, rows_probabilities
from fact.eval.metrics import pcr_metrics
from fact.geometry import BAD_CLASS, N_CLASSES, pcr_class
from fact.learn.metrics import class_figures
from fact.mapping.injected import errors_around, scan_returns
from fact.predict import Predictor
from fact.sensors import SensorModel
from fact.verdicts import summarise


def probe_pair(
    target: np.ndarray,
    source: np.ndarray,
    T: np.ndarray,
    sensor: SensorModel,
    predictor: Predictor,
    *,
    per_class: int = 10,
    seed: int = 0,
    baselines: bool = False,
    measure_options: dict | None = None,
    progress: bool = True,
) -> dict:
    """Score the pair at T and with ``per_class`` injected errors of each class; a JSON-ready report.

    Epsilon is measured over the source's returns (points at the sensor origin, no-return markers some
    drivers write, are left out); the trusted T itself counts as error-free. With ``baselines``, every
    baseline of fact.baselines measures the same pairs and is cross-validated into the classes ("baselines").
    """
    if per_class < 1:
        raise FactError(f"per_class must be positive, got {per_class}")
    src = scan_returns(source)
    if len(src) == 0:
        raise FactError("the source scan has no returns")
    rng = np.random.default_rng(seed)
    at_T, _ = predictor.score_pair(target, source, T, sensor)
    rows, measures = [], []
    for T_est, eps in tqdm(errors_around(T, src, per_class, rng), desc="probe", unit="pair", disable=not progress):
        probs, f = predictor.score_pair(target, source, T_est, sensor)
        p = summarise(probs, 0, 1, "probe")
        rows.append({"epsilon_m": eps, "true_class": int(pcr_class(eps)), "predicted_class": p.predicted_class,
                     "expected_error_m": p.expected_error_m, "probabilities": p.probabilities,
                     "entropy_gain": entropy_gain(f.features), "T_target_source": T_est.tolist()})  # fmt: skip
        if baselines:
            measures.append(pair_measures(target, source, T_est, sensor, **(measure_options or {})))
            rows[-1].update({k: v if np.isfinite(v) else None for k, v in measures[-1].items()})  # JSON-safe
    true = np.array([r["true_class"] for r in rows])
    pred = np.array([r["predicted_class"] for r in rows])
    p_bad = np.array([sum(r["probabilities"][BAD_CLASS:]) for r in rows])
    ref = summarise(at_T, 0, 1, "reference")
    classical = cross_validated(np.array([r["entropy_gain"] for r in rows]), true, N_CLASSES, folds=2, seed=seed)
    baseline = {k: v for k, v in class_figures(true, classical, N_CLASSES).items() if k != "score"}
    others = {}
    if baselines:
        for name, pred_k in baseline_predictions(measures, true, N_CLASSES, seed=seed).items():
            others[name] = {k: v for k, v in class_figures(true, pred_k, N_CLASSES).items() if k != "score"}
    return {"model": predictor.name, "model_id": predictor.model_id, "sensor": sensor.name, "seed": seed,
            "per_class": per_class, "at_transform": {"predicted_class": ref.predicted_class,
            "expected_error_m": ref.expected_error_m, "probabilities": ref.probabilities},
            "metrics": {**pcr_metrics(true, pred, p_bad), "ece": expected_calibration_error(*rows_probabilities(rows))},
            "classical": baseline, **({"baselines": others} if baselines else {}),
            "pairs": rows}  # fmt: skip
