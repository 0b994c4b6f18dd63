"""`fact eval`: every edge of held-out scenes scored against their ground truth, over all, per scene, and on
the edges whose target scan pins down translation (fact.mapping.degeneracy)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fact.errors import FactError
from fact.eval.calibration import expected_calibration_error, rows_probabilities
from fact.eval.metrics import pcr_metrics
from fact.geometry import BAD_CLASS
from fact.io.scene import load_scene
from fact.predict import Predictor, predict_inputs, scene_inputs
from fact.verdicts import predictions_json, write_predictions


def edge_metrics(rows: list[dict]) -> dict:
    """pcr_metrics of predictions.json rows with ground truth, plus the bad edges on weakly constrained scans
    (where a slide along the weak axis leaves no trace in the clouds) and how many of them were missed."""

    def col(key):
        return np.array([r[key] for r in rows])

    true, pred, weak = col("true_class"), col("predicted_class"), col("weakly_constrained").astype(bool)
    m = pcr_metrics(true, pred, np.array([sum(r["probabilities"][BAD_CLASS:]) for r in rows]))
    bad = true >= BAD_CLASS
    return {**m, "ece": expected_calibration_error(*rows_probabilities(rows)),
            "n_bad_weakly_constrained": int((bad & weak).sum()),
            "missed_weakly_constrained": int((bad & weak & (pred < BAD_CLASS)).sum())}  # fmt: skip


def evaluate_scenes(
    roots: list[Path], predictor: Predictor, *, features: Path | None = None, save: bool = False
) -> dict:
    """The report: model, model_id, figures over all edges ("all"), on well-constrained scans ("constrained",
    None when there are none) and per scene with its rows. ``features`` caches the network inputs; ``save``
    also writes each scene's predictions.json."""
    all_rows, per_scene = [], {}
    for root in roots:
        scene = load_scene(root)
        if scene.gt_poses is None:
            raise FactError("scene has no ground truth to evaluate against", root)
        preds = predict_inputs(scene, predictor, *scene_inputs(scene, predictor, features))
        doc = predictions_json(predictor.name, preds, scene, model_id=predictor.model_id)
        if save:
            write_predictions(Path(root) / "predictions.json", doc)
        rows = [r for r in doc["edges"] if "probabilities" in r]  # the scored edges
        per_scene[str(root)] = {**edge_metrics(rows), "edges": rows}
        all_rows += rows
    if not all_rows:
        raise FactError("no edge of the scenes could be scored")
    constrained = [r for r in all_rows if not r["weakly_constrained"]]
    return {"model": predictor.name, "model_id": predictor.model_id, "all": edge_metrics(all_rows),
            "constrained": edge_metrics(constrained) if constrained else None, "scenes": per_scene}  # fmt: skip


def summary_line(m: dict, what: str) -> str:
    """One line of the headline figures of a metrics dict (pcr_metrics)."""
    f = {k: "-" if v is None else f"{v:.3f}" for k, v in m.items() if not isinstance(v, list)}
    return (f"{m['n']} {what}: accuracy {f['accuracy']}, within one {f['within_one']}, eps>=0.25 recall "
            f"{f['bad_recall']} precision {f['bad_precision']}, recall at precision>=0.9 "
            f"{f.get('recall_at_precision_0.9', '-')}, ECE {f.get('ece', '-')}")  # fmt: skip


def calibration_rows(report: dict) -> tuple[np.ndarray, np.ndarray]:
    """The probabilities (n, C) and true classes (n,) of a report's scored edges."""
    return rows_probabilities([r for sc in report["scenes"].values() for r in sc["edges"]])
