"""The review's export: the corrected map, poses and graph, and the review report (report.csv, report.json).

The export folder is written as a whole: everything goes into a temporary sibling folder that replaces
the previous export only once all of it is written, so a failed export leaves the last one intact.
Because the folder is replaced whole, only a new folder or one holding nothing but an earlier export is
accepted. The graph holds the active edges (rejected loops left out) with their current measurement; the
report lists every edge, rejected ones included. "Before" is the review as the scene was opened, "after"
its current state; true epsilon and ATE/RPE need ground truth.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import get_args

import numpy as np

from fact.errors import INSUFFICIENT, FactError
from fact.geometry import CLASS_BOUNDS_M, N_CLASSES, invert, pcr_class, rotation_angle
from fact.io.export import EXPORT_FILES, export_scene
from fact.io.scene import atomic_dir
from fact.mapping.trajectory import ate, rpe
from factviz.review import Review, Status

REPORT_FILES = {"csv": "report.csv", "json": "report.json"}
STATUSES: tuple[str, ...] = get_args(Status)


def _number(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _scores(when: str, state) -> dict:
    p = state.prediction
    return {
        f"class_{when}": None if p is None else p.predicted_class,
        f"unscorable_{when}": state.unscorable,  # why FACT cannot judge it (insufficient overlap), else ""
        f"probabilities_{when}": None if p is None else list(p.probabilities),
        f"expected_error_{when}_m": None if p is None else _number(p.expected_error_m),
    }


def edge_rows(review: Review) -> list[dict]:
    """One row per edge, rejected ones too: status, change of T, scores and true epsilon before and after."""
    scene, rows = review.scene, []
    for k, (now, was) in enumerate(zip(review.states, review.original, strict=True)):
        e = now.edge
        D = invert(was.edge.T) @ e.T
        row = {
            "edge": k,
            "target": e.target,
            "source": e.source,
            "kind": e.kind,
            "status": now.status,
            "action": now.action,
            "change_m": float(np.linalg.norm(D[:3, 3])),
            "change_deg": math.degrees(rotation_angle(D)),
            **_scores("before", was),
            **_scores("after", now),
        }
        if scene.gt_poses is not None:
            for when, T in (("before", was.edge.T), ("after", e.T)):
                eps = scene.true_epsilon(e, T)
                row[f"true_epsilon_{when}_m"], row[f"true_class_{when}"] = eps, int(pcr_class(eps))
        rows.append(row)
    return rows


def _class_counts(labels) -> dict[str, int]:
    """Edges per verdict label ("I<class>", unscored, insufficient overlap: EdgeState.verdict_label)."""
    counts = {f"I{c}": 0 for c in range(N_CLASSES)} | {"unscored": 0, INSUFFICIENT: 0}
    for label in labels:
        counts[label] += 1
    return counts


def summary(review: Review, *, rows: list[dict] | None = None) -> dict:
    """Counts per class (before: all edges; after: active edges) and per status, model, ATE/RPE with ground truth."""
    rows = edge_rows(review) if rows is None else rows
    active = [r for r in rows if r["status"] != "rejected"]
    out = {
        "scene": review.scene.name,
        "model": review.model_name or None,
        "edges": len(rows),
        "status": {s: sum(r["status"] == s for r in rows) for s in STATUSES},
        "classes_before": _class_counts(s.verdict_label for s in review.original),
        "classes_after": _class_counts(s.verdict_label for s in review.states if s.active),
    }
    gt = review.scene.gt_poses
    if gt is not None:
        out["true_classes_before"] = _class_counts(f"I{r['true_class_before']}" for r in rows)
        out["true_classes_after"] = _class_counts(f"I{r['true_class_after']}" for r in active)
        if len(gt) >= 2:
            for when, poses in (("before", review.scene.poses), ("after", review.poses)):
                out[f"ate_{when}"] = ate(poses, gt)
                out[f"rpe_{when}"] = rpe(poses, gt)
    return out


def headline(s: dict) -> list[str]:
    """The summary's main numbers as short lines (classes before/after, status, ATE before/after)."""

    def counts(d: dict[str, int]) -> str:
        return ", ".join(f"{k} {v}" for k, v in d.items() if v or k not in ("unscored", INSUFFICIENT))

    lines = [f"classes before: {counts(s['classes_before'])}", f"classes after:  {counts(s['classes_after'])}",
             "status: " + ", ".join(f"{k} {v}" for k, v in s["status"].items())]  # fmt: skip
    if "ate_before" in s:
        lines.append(f"ATE rmse before {s['ate_before']['rmse']:.3f} m, after {s['ate_after']['rmse']:.3f} m")
    return lines


def _csv_row(row: dict, n_classes: int) -> dict:
    flat = {}
    for key, value in row.items():
        if key.startswith("probabilities_"):
            when = key.removeprefix("probabilities_")
            flat |= {f"p{c}_{when}": "" if value is None else value[c] for c in range(n_classes)}
        else:
            flat[key] = "" if value is None else value
    return flat


def _write_csv(path: Path, rows: list[dict]) -> None:
    n_classes = max((len(r[k]) for r in rows for k in ("probabilities_before", "probabilities_after") if r[k]),
                    default=N_CLASSES)  # fmt: skip
    flat = [_csv_row(r, n_classes) for r in rows]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(flat[0]) if flat else ["edge", "target", "source", "status"])
        writer.writeheader()
        writer.writerows(flat)


def _write_json(path: Path, doc: dict) -> None:
    path.write_text(json.dumps(doc, indent=1))


def _check_out(out: Path, root: Path | None) -> None:
    """Refuse a folder that replacing whole would lose something in."""
    if root is not None and (out.resolve() == root.resolve() or out.resolve() in root.resolve().parents):
        raise FactError("the export folder cannot be the scene folder or hold it", out)
    if out.exists() and not out.is_dir():
        raise FactError("export folder is a file", out)
    if out.is_dir():
        ours = set(EXPORT_FILES.values()) | set(REPORT_FILES.values())
        strangers = sorted(p.name for p in out.iterdir() if p.name not in ours)
        if strangers:
            raise FactError(f"not an export folder (it holds {strangers[0]!r}); give a new or empty one", out)


def export_review(review: Review, out_dir: str | Path | None = None, *, voxel_m: float = 0.2) -> dict[str, Path]:
    """Write the corrected map, poses, graph and the review report into out_dir (default SCENE/export), as a whole."""
    if out_dir is None and review.root is None:
        raise FactError("the review has no scene folder: name the export folder")
    out = Path(out_dir) if out_dir is not None else review.root / "export"
    _check_out(out, review.root)
    with review.lock:  # one consistent state, even while other tabs edit
        poses = review.poses.copy()
        scene = replace(review.scene, edges=[replace(s.edge) for s in review.states if s.active], poses=poses)
        rows = edge_rows(review)
        doc = {"summary": summary(review, rows=rows), "class_bounds_m": list(CLASS_BOUNDS_M), "voxel_m": voxel_m,
               "edges": rows}  # fmt: skip
    with atomic_dir(out) as tmp:
        written = export_scene(scene, tmp, voxel_m, poses=poses)
        _write_csv(tmp / REPORT_FILES["csv"], rows)
        _write_json(tmp / REPORT_FILES["json"], doc)
    return {name: out / p.name for name, p in written.items()} | {k: out / v for k, v in REPORT_FILES.items()}
