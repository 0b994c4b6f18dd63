"""The viewer at sequence scale: scripts/bench_viewer.py --scale on the 4,500-scan scene (scenes/scale/sequence.yaml;
simulated and registered into the cache on the first run, about 35 minutes on 2 cores, then reused). Every
measure is produced from the run; the point budget and the server's memory are held; the timings go to
tests/artifacts/viewer_sequence.json and the table (measured, not asserted: docs/SCALING.md quotes them)."""

from __future__ import annotations

import json

import pytest
from viewer_harness import CHROMIUM, REPO, script

pytestmark = [pytest.mark.slow, pytest.mark.browser]


def test_sequence_benchmark():
    if not CHROMIUM.exists():
        pytest.skip("needs Debian's chromium: apt-get install -y chromium chromium-driver")
    pytest.importorskip("playwright.sync_api")
    out = REPO / "tests" / "artifacts" / "viewer_sequence.json"
    out.parent.mkdir(exist_ok=True)
    bench = script("bench_viewer")
    bench.main(["--scale", "--json", str(out)])
    result = json.loads(out.read_text())
    targets = result["targets"]
    startup, select, snap, filt = (result[k] for k in ("startup", "select", "snap", "filter"))
    assert startup["launch_to_map_drawn_s"] > 0 and startup["server_startup_to_map_sent_s"] > 0
    assert len(select["server_s"]) == select["edges"] and len(select["browser_drawn_s"]) == select["edges"]
    assert len(snap["server_s"]) == snap["nudges"] and len(filt["server_s"]) == filt["toggles"]
    points = result["browser_points"]
    assert points["map_level"] and points["detail_max"], points  # the map level and the fine scans were drawn
    assert points["map_level"] + points["detail_max"] <= targets["browser_points"], points
    assert result["server_memory_gb"] <= targets["server_memory_gb"], result["server_memory_gb"]
