"""What the product's repair does to a map, measured against ground truth (`factviz eval-repair`).

Three measurements on one scene with ground truth, each from the untouched review (no journal is read or written):
- fix every flagged edge: ATE before, after ``Review.fix_flagged("repair")`` (the product) and after
  ``fix_flagged("gt")`` on the same edges (the paper's comparison), undone between them;
- detection: recall and precision of the queue's flag (FACT or the graph's evidence) and of FACT's class alone
  for edges whose true error is >= 0.25 m;
- the review-budget curve: ATE against the number of edges reviewed one at a time by the product
  (``propose_repair``, applied when it is better, Review._improves), in six orders: the queue's (FACT and the graph's
  evidence), FACT alone (P(>= I3), then expected error), the classical baselines' (CorAl's entropy gain, highest
  first; ICP fitness, lowest first; both measured once on the edges as the map has them), random (seeded) and the
  oracle's (true error).

Ground truth only scores (DESIGN.md): the review, its queue and its repairs never see it; the oracle order and
the ground-truth replacement read it as the references they are. A repair's result is reused where its inputs
are the same (``RepairCache``): the edge's T and score, the motion model's guess from its trusted neighbours,
and the pose the map implies (through loops) to a micrometre.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from fact.errors import FactError
from fact.geometry import BAD_CLASS, CLASS_BOUNDS_M, invert
from fact.io.scene import Scene
from fact.mapping.trajectory import ate
from factviz.review import Proposal, Review, solve_map

Order = Literal["queue", "fact", "coral", "fitness", "random", "oracle"]
ORDERS: tuple[Order, ...] = ("queue", "fact", "coral", "fitness", "random", "oracle")
BASELINE_ORDERS = ("coral", "fitness")  # the classical scores' queues: the highest entropy gain, the lowest fitness
BAD_M = CLASS_BOUNDS_M[BAD_CLASS - 1]  # 0.25 m: a bad edge
ATE_FLOOR_M = 1e-3  # an ATE below this is no error: no ratio is formed over it
IMPLIED_KEY_M = 1e-6  # the map-implied pose enters the repair key rounded to this (metres; rotation entries alike)
COLOURS = {"queue": (31, 119, 180), "fact": (255, 127, 14), "coral": (214, 39, 40), "fitness": (148, 103, 189),
           "random": (140, 140, 140), "oracle": (44, 160, 44)}  # fmt: skip

Log = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


def ate_of(review: Review) -> dict[str, float]:
    """ATE RMSE and max (metres, SE(3)-aligned) of the review's current map against ground truth."""
    s = ate(review.poses, review.scene.gt_poses)
    return {"rmse": s["rmse"], "max": s["max"]}


def solved_unchanged(scene: Scene) -> np.ndarray:
    """The map the review solves from the scene's own edges, unchanged (what any first change re-solves from)."""
    return solve_map(scene.poses, scene.edges, set())


# ---- repairs, reused where the inputs are the same ------------------------------------------------------
def repair_key(review: Review, k: int) -> tuple:
    """What ``Review.propose_repair(k)`` depends on (Review.repair_inputs): the edge's T and score, the motion
    model's guess and, with loops, the pose the map implies (relative to T, rounded to IMPLIED_KEY_M)."""
    edge, before, motion, implied = review.repair_inputs(k)
    if implied is not None:
        implied = np.round((invert(edge.T) @ implied)[:3] / IMPLIED_KEY_M).astype(np.int64).tobytes()
    probs = None if before is None else tuple(before.probabilities)
    return (k, edge.T.tobytes(), probs, None if motion is None else motion.tobytes(), implied)


@dataclass
class RepairCache:
    """Proposals of ``propose_repair`` by their inputs (``repair_key``), shared by the orders of one scene."""

    store: dict = field(default_factory=dict)
    hits: int = 0
    misses: int = 0
    seconds: float = 0.0  # spent in the repairs that ran

    def propose(self, review: Review, k: int) -> Proposal:
        key = repair_key(review, k)
        p = self.store.get(key)
        if p is None:
            t = time.perf_counter()
            p = self.store[key] = review.propose_repair(k)
            self.seconds += time.perf_counter() - t
            self.misses += 1
        else:
            self.hits += 1
        return replace(p, revision=review.states[k].revision)

    def figures(self) -> dict:
        return {"repairs_run": self.misses, "reused": self.hits, "repair_seconds": round(self.seconds, 1)}


# ---- 1. fix every flagged edge ------------------------------------------------------------------------
def _note_counts(note: str) -> dict[str, int | None]:
    m = re.search(r"(\d+) improved, (\d+) unchanged, (\d+) refused", note or "")
    keys = ("improved", "unchanged", "refused")
    return dict(zip(keys, map(int, m.groups()))) if m else dict.fromkeys(keys)


def _ratio(a: float, b: float) -> float | None:
    """a / b, None when b is below ATE_FLOOR_M (the ground-truth replacement of every bad edge leaves ~0)."""
    return a / b if b >= ATE_FLOOR_M else None


def fix_all(review: Review, log: Log = _quiet) -> dict:
    """ATE before, after fix_flagged("repair") and after fix_flagged("gt") (undone between them), the repair's
    counts, and of the edges it changed the true errors before and after."""
    before = ate_of(review)
    t = time.perf_counter()
    entry = review.fix_flagged("repair", progress=lambda n, total: log(f"fix flagged by repair: {n}/{total}"))
    repair_s = time.perf_counter() - t
    repaired, changed = ate_of(review), []
    if entry is not None:
        for key in entry.edges:
            k = review.index[tuple(key)]
            changed.append({"edge": list(key), "eps_before": review.true_epsilon(k, review.original[k].edge.T),
                            "eps_after": review.true_epsilon(k),
                            "eps_map_after": review.true_epsilon(k, review.implied(k))})  # fmt: skip
        review.undo()
    counts = _note_counts(entry.note) if entry is not None else {"improved": 0, "unchanged": None, "refused": None}
    log(f"fix flagged by repair: {len(changed)} changed, ATE {before['rmse']:.3f} -> {repaired['rmse']:.3f} m "
        f"({repair_s:.0f} s)")  # fmt: skip
    t = time.perf_counter()
    gt_entry = review.fix_flagged("gt")
    gt_s = time.perf_counter() - t
    gt, n_flagged = ate_of(review), 0
    if gt_entry is not None:
        n_flagged = len(gt_entry.edges)
        review.undo()
    # worse: the pair as the repaired map places it (along a released weak axis the graph, not the measurement,
    # decides) further off than the measurement was
    worse = sum(c["eps_map_after"] > c["eps_before"] for c in changed)
    return {
        "n_flagged": n_flagged,  # suspects (FACT or the graph's evidence), unsettled: the edges both variants work on
        "before": before,
        "repair": {
            **repaired,
            "seconds": round(repair_s, 1),
            **counts,
            "changed": len(changed),
            "worse": worse,
            "worse_share": worse / len(changed) if changed else None,
            "still_bad": sum(c["eps_map_after"] >= BAD_M for c in changed),
            "edges": changed,
        },  # fmt: skip
        "gt": {**gt, "seconds": round(gt_s, 1)},
        "repair_over_gt": _ratio(repaired["rmse"], gt["rmse"]),
        "repair_over_before": _ratio(repaired["rmse"], before["rmse"]),
        "gt_over_before": _ratio(gt["rmse"], before["rmse"]),
    }


# ---- 2. detection ---------------------------------------------------------------------------------
def _detection(bad: np.ndarray, hit: np.ndarray) -> dict:
    tp = int((bad & hit).sum())
    return {"recall": tp / int(bad.sum()) if bad.any() else None,
            "precision": tp / int(hit.sum()) if hit.any() else None,
            "flagged": int(hit.sum()), "tp": tp, "fp": int((~bad & hit).sum()), "fn": int((bad & ~hit).sum())}  # fmt: skip


def detection(review: Review, true_eps: list[float]) -> dict:
    """Recall and precision, over all edges, for true error >= BAD_M of the queue's flag (FACT or the graph's
    evidence: Review.flags non-empty) and of FACT's class alone."""
    bad = np.asarray(true_eps) >= BAD_M
    fl = [review.flags(k) for k in range(len(review))]
    sources = {src: int(sum(src in f for f in fl)) for src in ("fact", "registration", "map", "kinematics", "cycles")}
    return {"threshold_m": BAD_M, "n_edges": len(bad), "n_bad": int(bad.sum()), "flagged_by": sources,
            "any": _detection(bad, np.array([bool(f) for f in fl])),
            "fact": _detection(bad, np.array(["fact" in f for f in fl]))}  # fmt: skip


# ---- 3. the review-budget curve --------------------------------------------------------------------
def baseline_scores(scene: Scene, log: Log = _quiet) -> dict[str, list[float]]:
    """Per edge at its estimate, the scores the classical orders sort by, each growing with the misalignment:
    CorAl's entropy gain and the negative ICP fitness (a pair too thin to measure: the worst)."""
    from fact.baselines.classical import worst_where_missing
    from fact.baselines.coral import MANY_PAIRS_MAX_POINTS, CoralSettings, coral_features
    from fact.baselines.residuals import residuals
    from fact.mapping.registration import crop_range

    gain, fitness = [], []
    for k, e in enumerate(scene.edges):
        tgt, src = scene.scans[e.target].points, scene.scans[e.source].points
        try:
            gain.append(
                coral_features(tgt, src, e.T, scene.sensor, CoralSettings(max_points=MANY_PAIRS_MAX_POINTS)).gain
            )
        except FactError:
            gain.append(float("nan"))
        fitness.append(
            residuals(crop_range(tgt[:, :3], scene.sensor), crop_range(src[:, :3], scene.sensor), e.T).fitness
        )
        if k % 50 == 49:
            log(f"baseline scores: {k + 1}/{len(scene.edges)} edges")
    return {"coral": worst_where_missing(gain).tolist(), "fitness": (-np.asarray(fitness)).tolist()}


def _ordered(review: Review, order: Order, true_eps: list[float], perm: list[int], scores: dict) -> list[int]:
    """Every edge in the order's sequence, now (the queue recomputed after each change)."""
    if order in BASELINE_ORDERS:
        return sorted(range(len(review)), key=lambda k: scores[order][k], reverse=True)
    if order == "queue":
        return review.queue(reviewed=False)
    if order == "fact":

        def key(k: int) -> tuple[float, float]:
            p = review.states[k].prediction
            return (-1.0, -1.0) if p is None else (p.p_bad, p.expected_error_m)

        return sorted(range(len(review)), key=key, reverse=True)
    if order == "random":
        return perm
    return sorted(range(len(review)), key=lambda k: true_eps[k], reverse=True)  # an unreviewed edge keeps its T


def budget_curve(review: Review, order: Order, budget: int, cache: RepairCache, true_eps: list[float], *,
                 seed: int = 0, scores: dict | None = None, log: Log = _quiet) -> dict:  # fmt: skip
    """ATE after each of ``budget`` edges reviewed in ``order`` (budget + 1 points; flat once none is left)."""
    perm = [int(k) for k in np.random.default_rng(seed).permutation(len(review))]
    done: set[int] = set()
    rmse, mx, steps = [ate_of(review)["rmse"]], [ate_of(review)["max"]], []
    t = time.perf_counter()
    for n in range(budget):
        k = next((k for k in _ordered(review, order, true_eps, perm, scores or {}) if k not in done), None)
        if k is None:
            break
        done.add(k)
        p = cache.propose(review, k)
        if p.improves:
            review.apply(p)
        a = ate_of(review)
        rmse.append(a["rmse"])
        mx.append(a["max"])
        steps.append({"edge": list(review.states[k].edge.key), "applied": p.improves,
                      "eps_before": true_eps[k], "eps_after": review.true_epsilon(k)})  # fmt: skip
        log(f"{order:>6} {n + 1:>3}/{budget}: edge {review.states[k].edge.key} "
            f"{'applied' if p.improves else 'unchanged'}, ATE {a['rmse']:.3f} m")  # fmt: skip
    while len(rmse) < budget + 1:
        rmse.append(rmse[-1])
        mx.append(mx[-1])
    return {"ate_rmse": rmse, "ate_max": mx, "steps": steps, "seconds": round(time.perf_counter() - t, 1)}


def _shape(rmse: list[float], before: float, gt: float) -> dict:
    """Where a curve gets: its final ATE, and the edges it needs to close half and 90 % of the gap before -> gt."""

    def reach(share: float) -> int | None:
        goal = before - share * (before - gt)
        return next((n for n, v in enumerate(rmse) if v <= goal), None) if before > gt else None

    return {"final": rmse[-1], "best": min(rmse), "edges_to_half_gap": reach(0.5), "edges_to_90pct_gap": reach(0.9)}


# ---- the whole evaluation of one scene --------------------------------------------------------------
def evaluate(review_of: Callable[[], Review], *, budget: int = 20, seed: int = 0, orders=ORDERS,
             log: Log = _quiet) -> dict:  # fmt: skip
    """All figures of one scene; ``review_of`` makes a fresh, unchanged review (with a predictor) each time."""
    t0 = time.perf_counter()
    review = review_of()
    scene = review.scene
    if scene.gt_poses is None:
        raise FactError(f"scene {scene.name!r} has no ground truth to score the repair with")
    if budget < 0:
        raise FactError(f"the budget must be 0 or more edges, got {budget}")
    true_eps = [float(review.true_epsilon(k)) for k in range(len(review))]
    det = detection(review, true_eps)
    fixes = fix_all(review, log)
    cache, curves = RepairCache(), {}
    scores = baseline_scores(scene, log) if set(orders) & set(BASELINE_ORDERS) else {}
    for order in orders:
        curves[order] = budget_curve(review_of(), order, budget, cache, true_eps, seed=seed, scores=scores, log=log)
    before, gt = fixes["before"]["rmse"], fixes["gt"]["rmse"]
    for c in curves.values():
        c["shape"] = _shape(c["ate_rmse"], before, gt)
    resolved = ate(solved_unchanged(scene), scene.gt_poses)
    return {
        "scene": scene.name,
        "model": review.model_name,
        "n_scans": len(scene),
        "n_edges": len(scene.edges),
        "n_loops": sum(e.kind == "loop" for e in scene.edges),
        "ate_solved_unchanged": {"rmse": resolved["rmse"], "max": resolved["max"]},
        "fix_all": fixes,
        "detection": det,
        "curve": {
            "budget": budget,
            "seed": seed,
            "before": before,
            "gt": gt,
            "orders": curves,
            "cache": cache.figures(),
        },  # fmt: skip
        "seconds": round(time.perf_counter() - t0, 1),
    }


def load_for_eval(root: str | Path) -> tuple[Scene, list, str]:
    """A scene folder with ground truth, its predictions (predictions.json) and the model_id that made them."""
    from fact.io.scene import load_scene
    from factviz.review import read_predictions

    root = Path(root)
    scene = load_scene(root)
    if scene.gt_poses is None:
        raise FactError("the scene has no ground truth to score the repair with", root)
    preds, _, made_by = read_predictions(root / "predictions.json", scene)
    if preds is None:
        raise FactError(f"no predictions.json for this scene's edges: run `fact predict {root}` first", root)
    return scene, preds, made_by


def review_factory(scene: Scene, preds: list, predictor, made_by: str = "") -> Callable[[], Review]:
    """Fresh reviews of a scene (no journal: nothing is read or written), judged by ``predictor``."""
    if made_by not in ("", predictor.model_id):
        raise FactError(f"the predictions of scene {scene.name!r} were made by another model ({made_by}, loaded "
                        f"{predictor.model_id}): re-run `fact predict` with it")  # fmt: skip
    return lambda: Review(scene, list(preds), predictor=predictor)


# ---- outputs ------------------------------------------------------------------------------------------
def _f(x: float | None, fmt: str = ".3f") -> str:
    return "-" if x is None else format(x, fmt)


def summary_lines(doc: dict) -> list[str]:
    """One screen: the fix-all figures, detection, and the curve's shape per order."""
    fx, det, cv = doc["fix_all"], doc["detection"], doc["curve"]
    rp = fx["repair"]
    lines = [
        f"{doc['scene']}: {doc['n_scans']} scans, {doc['n_edges']} edges ({doc['n_loops']} loops), model "
        f"{doc['model']}, {doc['seconds']:.0f} s",
        f"  fix every flagged edge ({fx['n_flagged']}):   ATE RMSE / max (m)",
        f"    before            {_f(fx['before']['rmse']):>8} {_f(fx['before']['max']):>8}",
        f"    repair            {_f(rp['rmse']):>8} {_f(rp['max']):>8}   {rp['improved']} improved, "
        f"{_f(rp['unchanged'], '')} unchanged, {_f(rp['refused'], '')} refused, {rp['seconds']:.0f} s",
        f"    ground truth      {_f(fx['gt']['rmse']):>8} {_f(fx['gt']['max']):>8}",
        f"    repair/gt {_f(fx['repair_over_gt'], '.2f')}, repair/before {_f(fx['repair_over_before'], '.2f')}; "
        f"changed {rp['changed']}, true error worse {rp['worse']} ({_f(rp['worse_share'], '.0%')}), "
        f"still >= {BAD_M} m {rp['still_bad']}",
        f"    solved from the unchanged edges: {_f(doc['ate_solved_unchanged']['rmse'])} m",
        f"  detection of true error >= {det['threshold_m']} m ({det['n_bad']} of {det['n_edges']} edges):",
        f"    FACT or graph evidence     recall {_f(det['any']['recall'], '.2f')}  precision "
        f"{_f(det['any']['precision'], '.2f')}  ({det['any']['flagged']} flagged)",
        f"    FACT's class alone         recall {_f(det['fact']['recall'], '.2f')}  precision "
        f"{_f(det['fact']['precision'], '.2f')}  ({det['fact']['flagged']} flagged)",
        f"  budget curve ({cv['budget']} edges; ATE RMSE m)  start     half-gap   90%-gap    final   seconds",
    ]
    for name, c in cv["orders"].items():
        sh = c["shape"]
        lines.append(f"    {name:<28} {c['ate_rmse'][0]:>7.3f} {_f(sh['edges_to_half_gap'], ''):>9} "
                     f"{_f(sh['edges_to_90pct_gap'], ''):>9} {sh['final']:>9.3f} {c['seconds']:>8.0f}")  # fmt: skip
    ch = cv["cache"]
    lines.append(f"    repairs run {ch['repairs_run']}, reused {ch['reused']}, {ch['repair_seconds']:.0f} s in repairs")
    return lines


def _nice_step(raw: float) -> float:
    """The 1, 2 or 5 times a power of ten at or above raw: an axis step."""
    mag = 10.0 ** np.floor(np.log10(raw))
    return float(next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw))


def curve_png(doc: dict, path: str | Path) -> Path:
    """ATE RMSE against edges reviewed, one line per order, the ATE before and the ground-truth replacement's as
    horizontal references (PIL: the project has no matplotlib)."""
    from PIL import Image, ImageDraw, ImageFont

    cv = doc["curve"]
    try:
        font = ImageFont.load_default(size=14)
    except TypeError:  # Pillow without FreeType sizes
        font = ImageFont.load_default()
    W, H, left, right, top, bottom = 900, 560, 80, 170, 50, 60
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    series = [c["ate_rmse"] for c in cv["orders"].values()]
    top_v = max([cv["before"], cv["gt"], *(v for s in series for v in s)]) or 1.0
    step = _nice_step(top_v / 6)
    hi = step * np.ceil(top_v * 1.05 / step)
    n = max(cv["budget"], 1)

    def xy(i: float, v: float) -> tuple[float, float]:
        return left + (W - left - right) * i / n, H - bottom - (H - top - bottom) * v / hi

    d.rectangle([left, top, W - right, H - bottom], outline="black")
    for v in np.arange(0, hi + step / 2, step):
        x, y = xy(0, v)
        d.line([x - 4, y, x, y], fill="black")
        d.text((x - 8, y), f"{v:g}", fill="black", font=font, anchor="rm")
    for i in range(0, n + 1, max(1, n // 10)):
        x, y = xy(i, 0)
        d.line([x, y, x, y + 4], fill="black")
        d.text((x, y + 8), str(i), fill="black", font=font, anchor="mt")
    for v, label, colour in ((cv["before"], "before", (200, 0, 0)), (cv["gt"], "gt replaced", (120, 0, 160))):
        y = xy(0, v)[1]
        for x in range(left, W - right, 12):
            d.line([x, y, min(x + 6, W - right), y], fill=colour, width=2)
        d.text((W - right + 6, y), f"{label} {v:.3f}", fill=colour, font=font, anchor="lm")
    for k, (name, c) in enumerate(cv["orders"].items()):
        pts = [xy(i, v) for i, v in enumerate(c["ate_rmse"])]
        colour, width = COLOURS.get(name, (0, 0, 0)), 2 * (len(cv["orders"]) - k) + 1  # the first widest:
        d.line(pts, fill=colour, width=width)  # where the lines coincide, each still shows
        for x, y in pts:
            d.ellipse([x - width // 2 - 1, y - width // 2 - 1, x + width // 2 + 1, y + width // 2 + 1], fill=colour)
        ly = top + 20 * k + 150
        d.line([W - right + 8, ly, W - right + 30, ly], fill=colour, width=width)
        d.text((W - right + 36, ly), name, fill="black", font=font, anchor="lm")
    d.text((W / 2, 18), f"{doc['scene']}: ATE RMSE (m) after each edge reviewed by the product's repair",
           fill="black", font=font, anchor="mm")  # fmt: skip
    d.text(((left + W - right) / 2, H - 18), "edges reviewed", fill="black", font=font, anchor="mm")
    img.save(path)
    return Path(path)


def write_report(doc: dict, out: str | Path) -> tuple[Path, Path]:
    """OUT/SCENE.json (all figures) and OUT/SCENE.png (the curve)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{doc['scene']}.json"
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path, curve_png(doc, out / f"{doc['scene']}.png")
