"""`fact eval`'s report: EVALUATION.md with its tables, the confusion matrices and the whole-cloud metrics' scatter
plots (PIL: the project has no matplotlib), from the dict of fact.eval.experiments.run_experiments."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fact.baselines.measures import SCORES
from fact.eval.metrics import confusion_png
from fact.eval.tables import PAPER, SAVING_MIN_GAIN_M, budget_saving
from fact.geometry import N_CLASSES, SYNTHETIC_LEVELS, class_label

METHODS = {"fact": "FACT (classifier, shipped `pcr`)", "fact_regression": "FACT regression variant",
           "coral": "CorAl (ordinal logistic regression)", **SCORES}  # fmt: skip
MERGED_LABELS = ["I0+I1 [0.00, 0.10) m"] + [class_label(i) for i in range(2, N_CLASSES)]  # Table 3's four classes
SET_COLOURS = {"registered": (31, 119, 180), "errors": (255, 127, 14)}


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _f(x: float | None, fmt: str = ".3f") -> str:
    return "-" if x is None else format(x, fmt)


def _decades(lo: float, hi: float) -> list[float]:
    """The powers of ten in [lo, hi] (log10 values), or the two ends when there is none."""
    inner = [float(v) for v in range(int(np.ceil(lo)), int(np.floor(hi)) + 1)]
    return inner if inner else [lo, hi]


def _mapping(box: tuple, lims: tuple):
    """(u, v) in the limits (ua, va, ub, vb) -> pixels in the box (x0, y0, x1, y1), v upwards."""
    (x0, y0, x1, y1), (ua, va, ub, vb) = box, lims
    return lambda u, v: (x0 + (u - ua) / (ub - ua) * (x1 - x0), y1 - (v - va) / (vb - va) * (y1 - y0))


def scatter_png(rows: list[dict], keys: list[str], path: str | Path) -> Path:
    """One log-log panel per key: the key against the true epsilon, a point per edge coloured by its set."""
    from PIL import Image, ImageDraw

    W, H, left, bottom, top, right = 380, 340, 60, 45, 25, 15
    img = Image.new("RGB", (W * len(keys), H + 25), "white")
    d = ImageDraw.Draw(img)
    eps = np.array([r["epsilon_m"] for r in rows], float)
    sets = [r.get("set", "") for r in rows]
    for p, key in enumerate(keys):
        y = np.array([np.nan if r.get(key) is None else r[key] for r in rows], float)
        ok = np.isfinite(y) & (y > 0) & np.isfinite(eps) & (eps > 0)
        x0, x1, y0, y1 = p * W + left, (p + 1) * W - right, top, H - bottom  # the panel's box
        d.rectangle([x0, y0, x1, y1], outline="black")
        d.text(((x0 + x1) / 2, 12), SCORES.get(key, key), fill="black", anchor="mm")
        d.text(((x0 + x1) / 2, H - 12), "true epsilon (m)", fill="black", anchor="mm")
        if not ok.any():
            continue
        lx, ly = np.log10(eps[ok]), np.log10(y[ok])
        xa, xb = lx.min() - 0.05, lx.max() + 0.05
        ya, yb = ly.min() - 0.05, ly.max() + 0.05
        at = _mapping((x0, y0, x1, y1), (xa, ya, xb, yb))
        for u in _decades(xa, xb):
            x, _ = at(u, ya)
            d.line([x, y1, x, y1 + 4], fill="black")
            d.text((x, y1 + 6), f"{10**u:.3g}", fill="black", anchor="mt")
        for v in _decades(ya, yb):
            _, yy = at(xa, v)
            d.line([x0 - 4, yy, x0, yy], fill="black")
            d.text((x0 - 6, yy), f"{10**v:.3g}", fill="black", anchor="rm")
        for u, v, s in zip(lx, ly, [s for s, k in zip(sets, ok) if k]):
            x, yy = at(u, v)
            d.ellipse([x - 2, yy - 2, x + 2, yy + 2], fill=SET_COLOURS.get(s, (0, 0, 0)))
    d.text((8, H + 12), "log-log; blue: registered drives, orange: errors drives", fill="black", anchor="lm")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    img.save(out)
    return out


def _method_table(figs: dict) -> list[str]:
    head = "| method | pairs | exact | within one | " + " | ".join(f"{class_label(c)} recall" for c in range(N_CLASSES))
    lines = [head + " | xi_1 | xi_2 | xi_3 | xi_4 | recall >= 25 cm | precision |",
             "|---" * (9 + N_CLASSES) + "|"]  # fmt: skip
    for m, f in figs.items():
        cls = " | ".join(_f(v, ".2f") for v in f["per_class_recall"])
        lines.append(f"| {METHODS.get(m, m)} | {f['n']} | {_f(f['exact'])} | {_f(f['within_one'])} | {cls} | "
                     + " | ".join(_pct(v) for v in f["xi"])
                     + f" | {_f(f['bad_recall'], '.2f')} | {_f(f['bad_precision'], '.2f')} |")  # fmt: skip
    return lines


def _real_table(real: dict) -> list[str]:
    lines = ["| pair | method | pairs | exact | within one | " + " | ".join(class_label(c) for c in range(N_CLASSES)) + " |",
             "|---" * (5 + N_CLASSES) + "|"]  # fmt: skip
    for name, d in real.items():
        methods = {"fact": d["metrics"], **{k: v for k, v in (d.get("baselines") or {}).items()}}
        for m, f in methods.items():
            cm = np.array(f["confusion"])
            recall = [cm[c, c] / cm[c].sum() if cm[c].sum() else None for c in range(N_CLASSES)]
            lines.append(f"| {name} ({d['sensor']}) | {METHODS.get(m, m)} | {f['n']} | {_f(f['accuracy'])} | "
                         f"{_f(f['within_one'])} | " + " | ".join(_f(v, ".2f") for v in recall) + " |")  # fmt: skip
    return lines


def targets(doc: dict, repair: list[dict] = ()) -> list[dict]:
    """The issue's targets on the simulated held-out sets: each with its figure, the goal and whether it is met."""
    rows = []
    t1 = doc["table1"]

    def add(name: str, value: float | None, goal: str, met: bool | None) -> None:
        rows.append({"target": name, "value": value, "goal": goal, "met": met})

    for k, goal in (("1", 0.97), ("3", 0.995)):
        v = (t1.get(k) or t1.get(int(k)) or {}).get("fact")
        add(f"mapped FACT, level {k}", v, f">= {_pct(goal)}", None if v is None else v >= goal)
    a = t1.get("1") or t1.get(1) or {}
    if a.get("fact") is not None:
        gap = a["fact"] - a["coral"]
        add("mapped FACT over tuned CorAl, level 1", gap, ">= 15 points", gap >= 0.15)
    f = doc["five_class"]["all"].get("fact")
    if f:
        for k, goal, ok in ((0, "<= 18 %", f["xi"][0] <= 0.18), (1, "<= 1 %", f["xi"][1] <= 0.01),
                            (2, "= 0", f["xi"][2] == 0.0)):  # fmt: skip
            add(f"xi_{k + 1} (all test edges)", f["xi"][k], goal, ok)
    c = doc["correlation"]["all"].get("fact_class", {}).get("pearson")
    add("Pearson correlation of FACT's class with the true class", c, ">= 0.87", None if c is None else c >= 0.87)
    for r in repair:
        sv = budget_saving(r["curve"]["orders"], "queue", "coral")
        if sv and sv["compared"]:
            add(f"fewer edges than CorAl's order to 95 % of its improvement ({r['scene']})", sv["saving"], ">= 30 %",
                None if sv["saving"] is None else sv["saving"] >= 0.30)  # fmt: skip
    return rows


def write_report(doc: dict, out: str | Path, *, command: str = "", repair: list[dict] = (), notes: str = "",
                 repair_pngs: list[str] = ()) -> Path:  # fmt: skip
    """OUT/EVALUATION.md, and OUT/evaluation/ with evaluation.json and the PNGs; ``repair``: factviz eval-repair
    documents (their review-budget curves with CorAl's and fitness's orders); ``notes``: markdown appended (why a
    target is missed, as the people who ran it read the figures)."""
    out = Path(out)
    figs = out / "evaluation"
    figs.mkdir(parents=True, exist_ok=True)
    (figs / "evaluation.json").write_text(json.dumps({**doc, "targets": targets(doc, repair)}, indent=1))
    five = doc["five_class"]
    for set_name in ("registered", "errors"):
        for m in ("fact", "fact_regression", "coral"):
            f = five.get(set_name, {}).get(m)
            if f and f["confusion"]:
                confusion_png(np.array(f["confusion"]), figs / f"confusion_{m}_{set_name}.png",
                              f"{METHODS[m]}: {set_name} drives, {f['n']} edges")  # fmt: skip
    scatter_png(doc["cloud_metrics"], ["chamfer_m", "hausdorff_m", "sinkhorn"], figs / "cloud_metrics.png")
    p, s = doc["plan"], doc["sizes"]
    L = ["# FACT beside its baselines", "",
         "Every number below is computed by `fact eval` from the data of this run; nothing is tuned on the test sets "
         "(CorAl's radius bounds and rejected share, and every classical method's thresholds, are fitted on the "
         "validation drives of `scenes/val`).", "",
         f"Command: `{command}`" if command else "", "",
         "| set | scenes | edges | synthetic pairs |", "|---|---|---|---|"]  # fmt: skip
    L += [f"| {k} | {v['scenes']} | {v['edges']} | {v['synthetic']} |" for k, v in s.items()]
    L += ["", "Models: " + ", ".join(f"{k} `{v['name']}` ({v['model_id']})" for k, v in doc["models"].items() if v),
          f"Plan: {p['edges_per_scene']} edges and {p['synthetic_per_scene']} synthetic pairs a scene, "
          f"{'recipes truncated to ' + str(p['n_scans']) + ' scans, ' if p['n_scans'] else ''}seed {p['seed']}; "
          f"CorAl measured on {doc['coral_points']} points a cloud. Wall time of this run (measurements kept from an "
          f"earlier run are read, not redone): "
          + ", ".join(f"{k} {v:.0f} s" for k, v in doc["seconds"].items()) + ".", ""]  # fmt: skip
    L += ["## Table 1: aligned against misaligned, CorAl and mapped FACT", "",
          "Pairs of the held-out drives at their true transform and perturbed by CorAl's level (yaw theta rad, planar "
          "offset e_d m, random sign and direction), half each; FACT's ten-level prediction mapped to the nearer of "
          "the two, CorAl's logistic regression on (H_joint, H_sep) fitted on the validation drives' pairs.", "",
          "| (theta, e_d) | pairs | CorAl | mapped FACT (`synthetic`) | paper CorAl | paper FACT | CorAl setting |",
          "|---|---|---|---|---|---|---|"]  # fmt: skip
    for k, t in doc["table1"].items():
        th, ed = SYNTHETIC_LEVELS[int(k)]
        paper = t.get("paper") or {}
        L.append(f"| ({th:g}, {ed:g}) | {t['n']} | {_pct(t['coral'])} | {_pct(t.get('fact'))} | "
                 f"{_pct(paper.get('coral'))} | {_pct(paper.get('fact'))} | {t['coral_setting']} |")  # fmt: skip
    L += [
        "",
        "## Five classes: every method on the same edges",
        "",
        "Each edge at its estimate (registered drives: GICP or ICP odometry and loops; errors drives: an error of a "
        "uniformly drawn class). CorAl: its ordinal logistic regression; the other classical scores: four "
        "thresholds each, all fitted on the validation drives. xi_k: the share of edges k or more classes off.",
        "",
    ]
    for set_name in ("registered", "errors", "all"):
        if five.get(set_name):
            L += [f"### {set_name} drives", "", *_method_table(five[set_name]), ""]
    if "fact_regression" not in five.get("all", {}):
        L += ["The regression variant is not in this run (no `pcr_regression` weights; `--regression`).", ""]
    L += ["Confusion matrices (rows true): " + ", ".join(
        f"[{q.stem}](evaluation/{q.name})" for q in sorted(figs.glob("confusion_*.png"))), "",
        f"Paper's Table 2 (xi_k, k = 1..4): classifier {', '.join(_pct(v) for v in PAPER['xi']['classification'])}; "
        f"regression {', '.join(_pct(v) for v in PAPER['xi']['regression'])}.", ""]  # fmt: skip
    c = doc.get("collapsed_hdl64") or {}
    if c:
        ft = (doc["models"].get("finetuned") or {}).get("model_id")
        L += ["## Table 3 setting: HDL-64E edges, I0 and I1 merged after prediction (four classes)", "",
              f"{c['n']} edges of the HDL-64E drives, registered here by GICP (the paper: GeoTransformer on KITTI). "
              "The paper fine-tunes its HDL-32E model on the KITTI pairs; here the shipped model (trained on "
              "HDL-64E, HDL-32E and OS1-128 scans) is given as it is and, where there are weights, fine-tuned on "
              "HDL-64E registration pairs only (`pcr_hdl64`, configs/pcr_hdl64.yaml).", "",
              "| model | exact | within one | picture |", "|---|---|---|---|"]  # fmt: skip
        for key, label in (("fact", "FACT (shipped)"), ("fact_regression", "FACT regression"),
                           ("fact_finetuned", f"FACT fine-tuned on HDL-64E ({ft})")):  # fmt: skip
            if key in c:
                png = figs / f"confusion_table3_{key}.png"
                confusion_png(np.array(c[key]["confusion"]), png, f"{label}: {c['n']} HDL-64E edges", MERGED_LABELS)
                L.append(f"| {label} | {_f(c[key]['exact'])} | {_f(c[key]['within_one'])} | "
                         f"[confusion](evaluation/{png.name}) |")  # fmt: skip
        L.append("")
    L += ["## Correlation with the true class", "", "| output | edges (errors drives) | Pearson | Spearman | edges (all) | "
          "Pearson | Spearman |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    ce, ca = doc["correlation"]["errors"], doc["correlation"]["all"]
    for k in ca:
        e = ce.get(k, {})
        L.append(f"| {k} | {e.get('n', '-')} | {_f(e.get('pearson'))} | {_f(e.get('spearman'))} | {ca[k]['n']} | "
                 f"{_f(ca[k]['pearson'])} | {_f(ca[k]['spearman'])} |")  # fmt: skip
    pc = PAPER["correlation"]
    L += ["", f"Paper: FACT {pc['fact']}, ICP fitness {pc['fitness']}, inlier RMSE {pc['rmse']}.", "",
          "## Whole-cloud metrics against epsilon (paper Fig. 5)", "", "![cloud metrics](evaluation/cloud_metrics.png)", "",
          "## Real pairs with injected errors (classical thresholds cross-validated over two folds)", "",
          *_real_table(doc["real"]), ""]  # fmt: skip
    if repair:
        L += ["## Review-budget curve: the queue's order against CorAl's and ICP fitness's", ""]
        for r in repair:
            cv = r["curve"]
            L.append(f"- `{r['scene']}` (budget {cv['budget']}): ATE before {cv['before']:.3f} m, ground truth "
                     f"replaced {cv['gt']:.3f} m; " + ", ".join(
                         f"{o} best {min(c['ate_rmse']):.3f} m" for o, c in cv["orders"].items()))  # fmt: skip
            sv = budget_saving(cv["orders"], "queue", "coral")
            if sv and not sv["compared"]:
                L.append("  - nothing to compare on: CorAl's order changes the ATE by less than "
                         f"{100 * SAVING_MIN_GAIN_M:.0f} cm")  # fmt: skip
            elif sv:
                more = "" if sv["saving"] is None else (f" ({_pct(sv['saving'])} fewer)" if sv["saving"] >= 0
                                                         else f" ({_pct(-sv['saving'])} more)")  # fmt: skip
                n_queue = "no" if sv["edges_queue"] is None else sv["edges_queue"]
                L.append(f"  - CorAl's order makes 95 % of its improvement ({sv['goal_ate_m']:.3f} m) after "
                         f"{sv['edges_coral']} edges, the queue reaches it after {n_queue}{more}; "
                         f"after {cv['budget']} edges the queue's ATE is {sv['queue_ate_at_budget_m']:.3f} m, "
                         f"CorAl's {sv['coral_ate_at_budget_m']:.3f} m")  # fmt: skip
        L += ["", *(f"![review-budget curve]({png})" for png in repair_pngs), ""]
    L += ["## Targets", "", "| target | figure | goal | met |", "|---|---|---|---|"]
    for t in targets(doc, repair):
        v = t["value"]
        shown = ("-" if v is None else f"{v:.3f}" if "correlation" in t["target"]
                 else f"{100 * v:+.1f} points" if "over" in t["target"] else f"{100 * v:.2f} %")  # fmt: skip
        L.append(
            f"| {t['target']} | {shown} | {t['goal']} | {'-' if t['met'] is None else 'yes' if t['met'] else 'no'} |"
        )
    if notes:
        L += ["", notes.strip()]
    path = out / "EVALUATION.md"
    path.write_text("\n".join(L) + "\n")
    return path
