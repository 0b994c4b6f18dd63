"""An edge's verdict (a model's prediction, insufficient overlap, or not scored) and predictions.json, the file
that holds a scene's verdicts. No model is needed to read or write them (fact.predict scores)."""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from fact.errors import INSUFFICIENT
from fact.geometry import BAD_CLASS, CLASS_BOUNDS_M, CLASS_EPS_M, SYNTHETIC_LEVELS, pcr_class
from fact.io.scene import Edge, Scene
from fact.mapping.degeneracy import scan_constraint

PREDICTIONS_FORMAT = 2  # of predictions.json: 2 has each edge's registration drift (drift_m)


@dataclass
class EdgePrediction:
    """A model's verdict on one edge."""

    target: int
    source: int
    kind: str
    probabilities: list[float]
    predicted_class: int
    expected_error_m: float
    entropy: float
    # m that GICP re-registration from this T moves it (fact.mapping.evidence.registration_drift): evidence of
    # the registration, measured by `fact predict` on the scene's own edges; None where not measured
    drift_m: float | None = None

    @property
    def p_bad(self) -> float:
        """Probability that epsilon >= 0.25 m (classes BAD_CLASS and up)."""
        return float(sum(self.probabilities[BAD_CLASS:]))

    @property
    def error_text(self) -> str:
        """The expected error for a person to read: "0.5 m or more" in the open class, whose midpoint is no
        measurement of how far off the edge is."""
        if self.predicted_class >= len(CLASS_BOUNDS_M):
            return f"{CLASS_BOUNDS_M[-1]:g} m or more"
        return f"{self.expected_error_m:.3f} m"


def summarise(probs: np.ndarray, target: int, source: int, kind: str) -> EdgePrediction:
    """EdgePrediction from class probabilities."""
    p = np.asarray(probs, np.float64)
    ent = float(-(p * np.log(np.clip(p, 1e-12, None))).sum())
    exp = float(p @ np.asarray(CLASS_EPS_M[: len(p)])) if len(p) == len(CLASS_EPS_M) else float("nan")
    return EdgePrediction(target, source, kind, [float(x) for x in p], int(p.argmax()), exp, ent)


@dataclass
class Unscorable:
    """An edge FACT cannot judge (fact.errors.InsufficientOverlap), and why: no class is guessed for it."""

    target: int
    source: int
    kind: str
    reason: str

    @classmethod
    def of(cls, edge: Edge, reason: str) -> Unscorable:
        return cls(edge.target, edge.source, edge.kind, reason)


Scored = EdgePrediction | Unscorable | None  # an edge's verdict: a prediction, insufficient overlap, or not scored


def predictions_json(
    model_name: str,
    preds: list[Scored],
    scene: Scene | None = None,
    task: str = "pcr",
    model_id: str = "",
) -> dict:
    """The predictions.json document; with the scene, each edge also gets how well its target scan constrains
    translation (constraint_share, weak_axis, weakly_constrained), and with ground truth its true epsilon
    (and PCR class).

    A ``synthetic`` model's ten classes are CorAl levels, not epsilon intervals: the document then names the
    levels (theta rad, e_d m) instead of class bounds and has no expected error or true class.
    """
    rows = []
    for k, p in enumerate(preds):
        if isinstance(p, Unscorable):
            rows.append(
                {"target": p.target, "source": p.source, "kind": p.kind, "error": INSUFFICIENT, "reason": p.reason}
            )
            continue
        if p is None:
            e = scene.edges[k] if scene is not None else None
            rows.append({"target": e.target if e else None, "source": e.source if e else None, "error": "unscored"})
            continue
        row = asdict(p)
        if task != "pcr" or not math.isfinite(row["expected_error_m"]):
            row["expected_error_m"] = None
        if scene is not None:  # what the target scan's geometry cannot confirm (fact.mapping.degeneracy)
            c = scan_constraint(scene, p.target)
            row.update(constraint_share=c.share, weak_axis=list(c.axis), weakly_constrained=c.weak)
        if scene is not None and scene.gt_poses is not None:
            eps = scene.true_epsilon(scene.edges[k])
            row["true_epsilon_m"] = eps
            if task == "pcr":
                row["true_class"] = int(pcr_class(eps))
        rows.append(row)
    head = (
        {"class_bounds_m": list(CLASS_BOUNDS_M)} if task == "pcr" else {"levels": [list(x) for x in SYNTHETIC_LEVELS]}
    )
    return {"model": model_name, "model_id": model_id, "format": PREDICTIONS_FORMAT, "task": task, **head,
            "edges": rows}  # fmt: skip


def predictions_stamp(path: str | Path) -> tuple[str, int] | None:
    """The model_id and format a predictions file was made with ("" and 1 for files older than the fields; None:
    unreadable)."""
    try:
        doc = json.loads(Path(path).read_text())
        return (str(doc.get("model_id", "")), int(doc.get("format", 1))) if isinstance(doc, dict) else None
    except (OSError, ValueError, TypeError, OverflowError, RecursionError):
        return None


def write_predictions(path: str | Path, doc: dict) -> Path:
    """Write predictions JSON atomically."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, path)
    return path
