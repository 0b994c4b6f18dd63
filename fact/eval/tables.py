"""The tables of `fact eval`'s report, computed from measurement rows (fact.eval.experiments): every baseline tuned
or fitted on the validation rows only, then applied to the test rows as they are."""

from __future__ import annotations

import numpy as np

from fact.baselines.classical import classify, fit_thresholds, worst_where_missing
from fact.baselines.coral import CoralClassifier, CoralFeatures, finite_features, tune
from fact.baselines.measures import SCORES
from fact.geometry import BAD_CLASS, N_CLASSES, pcr_class
from fact.learn.metrics import class_figures

PAPER = {"table1": {1: {"coral": 0.753, "fact": 0.974}, 3: {"coral": 0.956, "fact": 1.0}},
         "xi": {"classification": [0.1824, 0.0088, 0.0005, 0.0], "regression": [0.2357, 0.0107, 0.0005, 0.0]},
         "correlation": {"fact": 0.87, "fitness": -0.15, "rmse": 0.065}}  # fmt: skip


def _coral(rows: list[dict], setting: str) -> list[CoralFeatures]:
    """CorAl's features of the rows at one setting (a row without them: NaN, taken as misaligned)."""
    out = []
    for r in rows:
        v = (r.get("coral") or {}).get(setting)
        out.append(CoralFeatures(float("nan"), float("nan"), 0.0, 0, False) if v is None else
                   CoralFeatures(np.nan if v[0] is None else v[0], np.nan if v[1] is None else v[1], v[2], 0, v[3]))  # fmt: skip
    return out


def _score(rows: list[dict], name: str) -> np.ndarray:
    v = [(-r["fitness"] if r.get("fitness") is not None else None) if name == "neg_fitness" else r.get(name)
         for r in rows]  # fmt: skip
    return worst_where_missing([np.nan if x is None else x for x in v])


def fact_class(rows: list[dict], model: str = "pcr") -> np.ndarray:
    """The 5-class prediction of each row: the classifier's argmax, or the regressed epsilon's class (an unscored
    row: -1, counted wrong)."""
    out = []
    for r in rows:
        v = r.get(model)
        out.append(-1 if v is None else int(np.argmax(v)) if model != "regression" else int(pcr_class(v)))
    return np.array(out, np.int64)


def xi(true: np.ndarray, pred: np.ndarray, ks=(1, 2, 3, 4)) -> list[float]:
    """The paper's xi_k: the share of pairs whose predicted class is at least k from the truth (unscored: wrong
    by every k)."""
    gap = np.where(pred < 0, 99, np.abs(np.asarray(pred) - np.asarray(true)))
    return [float((gap >= k).mean()) for k in ks]


# ---- Table 1: binary accuracy of CorAl and mapped FACT on CorAl's levels ----------------------------------
def _synthetic(rows: list[dict], k: int) -> list[dict]:
    return [r for r in rows if r["kind"] == "synthetic" and r["level"] in (0, k)]


def _settings(rows: list[dict]) -> list[str]:
    """The CorAl settings every row was measured at, in the grid's order."""
    names = [list((r.get("coral") or {}).keys()) for r in rows if r.get("coral")]
    return [s for s in names[0] if all(s in n for n in names)] if names else []


def tuned_settings(val: list[dict], levels=(1, 3)) -> dict:
    """CorAl's setting for each task, tuned on the validation rows (fact.baselines.coral.tune): the binary one
    of each level k (aligned against k) and the five classes; with every setting's validation accuracy."""
    out = {}
    tasks = [(f"level{k}", _synthetic(val, k), 2, lambda r, k=k: int(r["level"] == k)) for k in levels]
    tasks.append(("five_class", [r for r in val if r["kind"] == "edge"], N_CLASSES, lambda r: r["true_class"]))
    for name, rows, n_classes, label in tasks:
        if rows and _settings(rows):
            best, scores = tune({s: _coral(rows, s) for s in _settings(rows)}, [label(r) for r in rows], n_classes)
            out[name] = {"setting": best, "validation_accuracy": scores}
    return out


def table1(val: list[dict], test: list[dict], tuned: dict, levels=(1, 3)) -> dict:
    """Per level k: aligned (level 0) against level k. FACT's ten-level prediction mapped to the nearer of 0 and
    k; CorAl's logistic regression at its tuned setting, fitted on the validation rows."""
    out = {}
    for k in levels:
        v, t = _synthetic(val, k), _synthetic(test, k)
        if not v or not t or f"level{k}" not in tuned:
            continue
        yv, yt = np.array([r["level"] == k for r in v], int), np.array([r["level"] == k for r in t], int)
        best, scores = tuned[f"level{k}"]["setting"], tuned[f"level{k}"]["validation_accuracy"]
        coral = CoralClassifier(2).fit(finite_features(_coral(v, best)), yv)
        coral_pred = coral.predict(finite_features(_coral(t, best)))
        entry = {"n": len(t), "n_validation": len(v), "coral_setting": best, "coral_validation": scores,
                 "coral": float((coral_pred == yt).mean()), "paper": PAPER["table1"].get(k)}  # fmt: skip
        if all(r.get("synthetic") is not None for r in t):
            level = np.array([int(np.argmax(r["synthetic"])) for r in t])
            mapped = (np.abs(level - k) < np.abs(level - 0)).astype(int)  # nearer k than 0
            entry["fact"] = float((mapped == yt).mean())
            entry["fact_exact_levels"] = float((level == np.array([r["level"] for r in t])).mean())
        out[k] = entry
    return out


# ---- five classes: every method on the test rows, fitted on the validation rows ---------------------------
def five_class_predictions(val: list[dict], test: list[dict], tuned: dict) -> tuple[dict[str, np.ndarray], dict]:
    """method -> each test edge row's class, and what each classical method chose on the validation edges."""
    v = [r for r in val if r["kind"] == "edge"]
    t = [r for r in test if r["kind"] == "edge"]
    yv = np.array([r["true_class"] for r in v])
    preds, chosen = {"fact": fact_class(t)}, {}
    if all(r.get("regression") is not None for r in t) and any("regression" in r for r in t):
        preds["fact_regression"] = fact_class(t, "regression")
    if v and "five_class" in tuned:
        best = tuned["five_class"]["setting"]
        model = CoralClassifier(N_CLASSES).fit(finite_features(_coral(v, best)), yv)
        preds["coral"] = model.predict(finite_features(_coral(t, best)))
        gain = lambda rows: np.array([c.gain for c in _coral(rows, best)])  # noqa: E731
        th = fit_thresholds(worst_where_missing(gain(v)), yv, N_CLASSES)
        preds["coral_gain"] = classify(worst_where_missing(gain(t)), th)
        chosen["coral"] = tuned["five_class"]
    for name in SCORES:
        if name == "coral_gain":  # at CorAl's tuned setting, above
            continue
        if v and all(name in r or (name == "neg_fitness" and "fitness" in r) for r in v):
            th = fit_thresholds(_score(v, name), yv, N_CLASSES)
            preds[name] = classify(_score(t, name), th)
            chosen[name] = {"thresholds": [float(x) for x in th]}
    return preds, chosen


def method_figures(true: np.ndarray, pred: np.ndarray) -> dict:
    """Exact, within one, per-class recall, xi_k and the detection of epsilon >= 0.25 m of one method."""
    ok = pred >= 0
    f = class_figures(true[ok], pred[ok], N_CLASSES) if ok.any() else {}
    bad, flagged = true >= BAD_CLASS, pred >= BAD_CLASS
    return {"n": int(len(true)), "exact": float((pred == true).mean()),
            "within_one": float((ok & (np.abs(pred - true) <= 1)).mean()),
            "per_class_recall": [float((pred[true == c] == c).mean()) if (true == c).any() else None
                                 for c in range(N_CLASSES)],
            "xi": xi(true, pred), "confusion": f.get("confusion"),
            "bad_recall": float((bad & flagged).sum() / bad.sum()) if bad.any() else None,
            "bad_precision": float((bad & flagged).sum() / flagged.sum()) if flagged.any() else None}  # fmt: skip


def _column(rows: list[dict], key: str) -> np.ndarray:
    """One measurement of every row, NaN where a row has none."""
    return np.array([np.nan if r.get(key) is None else r[key] for r in rows], np.float64)


def correlations(rows: list[dict], coral_setting: str | None = None) -> dict:
    """Pearson and Spearman correlation of each method's output with the true class over the edge rows."""
    from scipy.stats import pearsonr, spearmanr

    t = [r for r in rows if r["kind"] == "edge"]
    true = np.array([r["true_class"] for r in t], float)
    series = {"fact_class": fact_class(t).astype(float),
              "fact_expected_class": np.array([np.dot(r["pcr"], np.arange(N_CLASSES)) if r.get("pcr") else np.nan
                                               for r in t]),
              "fitness": _column(t, "fitness"), "point_rmse": _column(t, "point_rmse")}  # fmt: skip
    if any(r.get("regression") is not None for r in t):
        series["fact_regression_epsilon"] = _column(t, "regression")
    if coral_setting is not None:
        series["coral_gain"] = np.array([c.gain for c in _coral(t, coral_setting)])
    out = {}
    for name, x in series.items():
        ok = np.isfinite(x)
        if ok.sum() < 3 or np.ptp(x[ok]) == 0 or np.ptp(true[ok]) == 0:
            out[name] = {"pearson": None, "spearman": None, "n": int(ok.sum())}
            continue
        out[name] = {"pearson": float(pearsonr(x[ok], true[ok])[0]), "spearman": float(spearmanr(x[ok], true[ok])[0]),
                     "n": int(ok.sum())}  # fmt: skip
    return out


def collapsed(rows: list[dict], sensor: str = "hdl64") -> dict:
    """The paper's Table 3 setting: the sensor's edge rows with classes I0 and I1 merged after prediction (four
    classes), for the five-class network, its regression variant and the network fine-tuned for the sensor."""
    t = [r for r in rows if r["kind"] == "edge" and r["sensor"] == sensor and r.get("pcr")]
    if not t:
        return {}
    true = np.maximum(np.array([r["true_class"] for r in t]) - 1, 0)

    def figures(pred: np.ndarray) -> dict:
        return {"exact": float((pred == true).mean()), "within_one": float((np.abs(pred - true) <= 1).mean()),
                "confusion": class_figures(true, pred, N_CLASSES - 1)["confusion"]}  # fmt: skip

    def merged(name: str) -> np.ndarray:  # I0 + I1 summed, the most probable of the four
        p = np.array([r[name] for r in t])
        return np.c_[p[:, 0] + p[:, 1], p[:, 2:]].argmax(1)

    out = {"n": len(t), "sensor": sensor, "fact": figures(merged("pcr"))}
    if all(r.get("regression") is not None for r in t):
        out["fact_regression"] = figures(np.maximum(fact_class(t, "regression") - 1, 0))
    if all(r.get("finetuned") for r in t):
        out["fact_finetuned"] = figures(merged("finetuned"))
    return out


# An order "reaches" an ATE when it is within this share of the improvement (before - best) of the order it is
# measured against: millimetre drifts of a flat curve late in the budget do not count as reaching it later.
SAVING_TOLERANCE = 0.05
SAVING_MIN_GAIN_M = 0.05  # an order that improves the ATE by less has nothing to be compared on (a clean map)


def budget_saving(curves: dict, fast: str = "queue", slow: str = "coral") -> dict | None:
    """Edges ``slow``'s order needs to make 95 % of its improvement within the budget (its best ATE, less
    SAVING_TOLERANCE of the gap it closes), and ``fast``'s to reach that same ATE; the saving (negative: more; None
    where ``slow``'s order improves the map by less than SAVING_MIN_GAIN_M, or ``fast``'s never reaches it)."""
    if fast not in curves or slow not in curves:
        return None
    a, b = np.asarray(curves[fast]["ate_rmse"]), np.asarray(curves[slow]["ate_rmse"])
    goal = float(b.min() + SAVING_TOLERANCE * (b[0] - b.min()))
    n_slow = int(np.argmax(b <= goal + 1e-9))
    reach = np.flatnonzero(a <= goal + 1e-9)
    n_fast = int(reach[0]) if len(reach) else None
    small = b[0] - b.min() < SAVING_MIN_GAIN_M
    saving = None if small or n_fast is None or n_slow == 0 else 1.0 - n_fast / n_slow
    return {"goal_ate_m": goal, "edges_" + slow: n_slow, "edges_" + fast: n_fast, "saving": saving, "compared": not small,
            f"{fast}_ate_at_budget_m": float(a[-1]), f"{slow}_ate_at_budget_m": float(b[-1])}  # fmt: skip
