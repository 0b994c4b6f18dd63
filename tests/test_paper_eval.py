"""`fact eval --quick` end to end (slow: ~6-10 minutes on 2 cores): every table and figure of the report is
produced from measured data, and the review-budget curve with the baselines' orders is added from `factviz
eval-repair` on a short errors drive."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fact.learn.modelfile import MODELS_DIR

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent


def _run(*args: str, timeout: int = 900) -> str:
    out = subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True, timeout=timeout,
                         env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("paper")
    _run("fact", "eval", "--quick", "--out", str(tmp / "report"), "--work", str(tmp / "work"))
    recipe = next((tmp / "work" / "recipes").glob("carpark_h-first*.yaml"))  # the quick plan's first errors drive
    scene = _run("fact", "simulate", str(recipe)).strip().splitlines()[-1]
    _run("fact", "predict", scene)
    _run("factviz", "eval-repair", scene, "--budget", "2", "--out", str(tmp / "repair"))
    repair = next((tmp / "repair").glob("*.json"))
    _run("fact", "eval", "--quick", "--out", str(tmp / "report"), "--work", str(tmp / "work"), "--repair", str(repair))
    return tmp / "report"


def test_every_table_is_filled_from_data(report):
    doc = json.loads((report / "evaluation" / "evaluation.json").read_text())
    assert set(doc["table1"]) == {"1", "3"}
    for t in doc["table1"].values():
        assert (
            t["n"] > 0 and 0 <= t["coral"] <= 1 and 0 <= t["fact"] <= 1 and t["coral_setting"] in t["coral_validation"]
        )
    for set_name in ("registered", "errors", "all"):
        methods = doc["five_class"][set_name]
        assert {"fact", "coral", "coral_gain", "neg_fitness", "point_rmse", "chamfer_m", "sinkhorn"} <= set(methods)
        for f in methods.values():
            assert f["n"] > 0 and 0 <= f["exact"] <= 1 and len(f["xi"]) == 4 and np.sum(f["confusion"]) == f["n"]
    corr = doc["correlation"]["all"]
    assert {"fact_class", "fitness", "point_rmse", "coral_gain"} <= set(corr)
    assert all(abs(v["pearson"]) <= 1 for v in corr.values() if v["pearson"] is not None)
    assert doc["collapsed_hdl64"]["n"] > 0
    shipped = {m.stem for m in MODELS_DIR.glob("*.pt")}  # the optional models are measured where they are shipped
    assert ("pcr_regression" in shipped) == ("fact_regression" in doc["five_class"]["all"])
    assert ("pcr_hdl64" in shipped) == ("fact_finetuned" in doc["collapsed_hdl64"])
    assert len(doc["cloud_metrics"]) == doc["sizes"]["registered"]["edges"] + doc["sizes"]["errors"]["edges"]
    for pair in doc["real"].values():
        assert pair["metrics"]["n"] == 10 and {"coral", "neg_fitness"} <= set(pair["baselines"])


def doc_targets(report) -> list[dict]:
    return json.loads((report / "evaluation" / "evaluation.json").read_text())["targets"]


def test_the_report_and_its_pictures(report):
    text = (report / "EVALUATION.md").read_text()
    for heading in ("Table 1", "Five classes", "Table 3", "Correlation", "Whole-cloud metrics", "Real pairs",
                    "Review-budget curve"):  # fmt: skip
        assert f"## {heading}" in text, heading
    # the curve's comparison with CorAl's order: the saving, or that CorAl's order changes the map too little
    assert "CorAl's order makes 95 % of its improvement" in text or "nothing to compare on" in text
    assert "## Targets" in text
    assert "fact eval --quick" in text
    assert len(doc_targets(report)) >= 7
    for png in ("cloud_metrics.png", "confusion_fact_registered.png", "confusion_fact_errors.png"):
        with Image.open(report / "evaluation" / png) as im:
            lo, hi = im.convert("L").getextrema()
            assert im.size[0] > 300 and hi - lo > 100  # drawn, not blank
