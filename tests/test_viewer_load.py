"""Load: four headless chromium clients at once on one viewer, doing random select / snap / re-register / apply /
undo / redo for two minutes (scripts/load_viewer.py; `make load-viewer` runs it for five). No errors (page, console,
server, failed actions), the server's memory after the warm-up grows less than 20 %, and the journal replays to the
state the server had. The latencies go to tests/artifacts/load_viewer.json (measured, not asserted)."""

from __future__ import annotations

import json

import pytest
from viewer_harness import CHROMIUM, REPO, script

pytestmark = [pytest.mark.slow, pytest.mark.browser]


def test_four_clients_for_two_minutes(tmp_path):
    if not CHROMIUM.exists():
        pytest.skip("needs Debian's chromium: apt-get install -y chromium chromium-driver")
    pytest.importorskip("playwright.sync_api")
    from fact.sim.cache import cached_scene

    scene = cached_scene(REPO / "scenes" / "tiny.yaml", tmp_path / "cache")
    out = REPO / "tests" / "artifacts" / "load_viewer.json"
    out.parent.mkdir(exist_ok=True)
    run = script("load_viewer")
    run.main([str(scene), "--duration", "120", "--seed", "1", "--json", str(out), "--log", str(tmp_path / "log")])
    result = json.loads(out.read_text())
    assert result["n_errors"] == 0, result["errors"]
    edits = result["actions"]["apply"]["ok"] + result["actions"]["undo"]["ok"] + result["actions"]["redo"]["ok"]
    assert result["actions"]["select"]["ok"] >= 4 and edits >= 1  # the load did something
    mem = result["memory"]["with_children"]
    assert mem is not None and mem["growth"] < 0.2, mem
    assert result["replay"]["equal"], result["replay"]
