"""`fact bench` in reduced form (slow): every figure is produced from a run; no time is asserted."""

import json

import pytest
from typer.testing import CliRunner

from fact.cli import app
from fact.eval.bench import scaling_exponent


def test_scaling_exponent_of_known_curves():
    rows = [{"points": n, "per_pair_s": {"median": 2e-5 * n}} for n in (1e4, 3e4, 1e5)]
    assert scaling_exponent(rows) == pytest.approx(1.0)
    rows = [{"points": n, "per_pair_s": {"median": 1e-9 * n * n}} for n in (1e4, 3e4, 1e5)]
    assert scaling_exponent(rows) == pytest.approx(2.0)


@pytest.mark.slow
def test_bench_produces_every_figure(tmp_path):
    out, png = tmp_path / "bench.json", tmp_path / "sweep.png"
    res = CliRunner().invoke(app, ["bench", "--pairs", "2", "--reference-pairs", "1", "--sweep", "2000,6000",
                                   "--sweep-pairs", "1", "--throughput-scans", "3", "--json", str(out), "--png", str(png)])  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert doc["n_pairs"] == 2 and doc["points_per_scan"] > 1000
    for st in [doc["per_pair_s"], *doc["stages_s"].values()]:
        assert 0 <= st["min"] <= st["median"] <= st["max"]
    assert {"covisibility", "fps", "neighbours", "entropy", "sinkhorn"} <= set(doc["stages_s"])
    ref = doc["reference"]
    assert ref["n_pairs"] == 1 and ref["ratio"] > 1 and ref["ratio_exact"] > 1
    rows = doc["sweep"]["rows"]
    assert [r["points"] for r in rows] == [2000, 6000] and rows[0]["per_pair_s"]["median"] > 0
    assert doc["sweep"]["exponent"] == pytest.approx(scaling_exponent(rows))
    t = doc["throughput"]
    assert t["edges"] == 2 and t["edges_per_s"] > 0 and t["peak_memory_gb"] > 0.1
    assert png.stat().st_size > 10_000
    for line in ("per pair", "reference pipeline", "points per scan", "edges/s", "peak memory"):
        assert line in res.output
