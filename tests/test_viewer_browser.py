"""End to end in a real browser: `factviz SCENE` on a small simulated scene, driven by Debian's chromium.

The scene has no predictions, so the app scores it first (the progress path). The test picks an edge
from the review queue, colours it by co-visibility and by evidence, nudges it with the snap fields,
re-registers and applies (or, when FACT sees no improvement, applies anyway), undoes by hotkey and redoes
by button, has a second tab accept the edge (the first tab's proposal is dropped), types a gross error in
(applied anyway, still flagged) and repairs it by the candidate search (FACT's class improves), selects an edge by clicking it in 3-D, exports, downloads, and checks
the files and the journal. A second test opens a copy of the demo scene (180 scans; simulated and
scored into the scene cache first when it is not there, as `make demo` does), inspects its worst edge,
snaps it to the ground truth in the fields and runs the paper's fix-every-flagged-edge demo.
Screenshots go to tests/artifacts/, the docs' three (viewer_map, viewer_pair_covisibility,
viewer_snap_gizmo) to docs/ from the demo; the times the server and the browser measure go to
tests/artifacts/timings_*.json (benchmark numbers, not asserted). Needs Debian's chromium and chromium-driver (apt-get) and playwright (pip), never a
downloaded browser.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from viewer_harness import (
    CHROMIUM,
    REPO,
    Server,
    choose,
    close_notifications,
    fill_numbers,
    launch_chromium,
    open_page,
    scene_copy,
    wait_until,
)

pytestmark = pytest.mark.browser

ARTIFACTS = REPO / "tests" / "artifacts"
DOCS = REPO / "docs"


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.exists():
        pytest.skip("needs Debian's chromium: apt-get install -y chromium chromium-driver")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        b = launch_chromium(pw)
        yield b
        b.close()


@pytest.fixture(scope="module")
def tiny_scene(tmp_path_factory) -> Path:
    from fact.sim.cache import cached_scene

    root = cached_scene(REPO / "scenes" / "tiny.yaml", tmp_path_factory.mktemp("cache"))
    assert not (root / "predictions.json").exists()
    return root


def _shot(page, name: str, docs_name: str | None = None) -> Path:
    """A screenshot in tests/artifacts/ (and a copy as docs/docs_name)."""
    close_notifications(page)
    page.wait_for_timeout(1500)  # let swiftshader finish the frame
    path = ARTIFACTS / name
    page.screenshot(path=str(path))
    if docs_name is not None:
        shutil.copy(path, DOCS / docs_name)
    return path


@pytest.fixture(scope="module")
def demo_scene() -> Path:
    """The demo scene with its predictions, from the scene cache (FACT_CACHE), prepared as `make demo` does."""
    from factviz.demo import prepare_demo

    return prepare_demo()


def _journal(root: Path) -> list[dict]:
    path = root / "corrections.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def _check_export(root: Path, n_scans: int, n_edges: int) -> None:
    out = root / "export"
    ply = (out / "map.ply").read_bytes()
    assert ply.startswith(b"ply") and b"element vertex" in ply[:400]
    n_vertex = int(re.search(rb"element vertex (\d+)", ply[:400]).group(1))
    assert n_vertex > 1000
    pcd = (out / "map.pcd").read_bytes()
    assert b"POINTS" in pcd[:400] and int(re.search(rb"POINTS (\d+)", pcd[:400]).group(1)) == n_vertex
    kitti = np.loadtxt(out / "poses_kitti.txt")
    assert kitti.shape == (n_scans, 12) and np.isfinite(kitti).all()
    tum = np.loadtxt(out / "poses_tum.txt")
    assert tum.shape == (n_scans, 8)
    g2o = (out / "graph.g2o").read_text().splitlines()
    assert sum(line.startswith("VERTEX_SE3:QUAT") for line in g2o) == n_scans
    assert sum(line.startswith("EDGE_SE3:QUAT") for line in g2o) >= n_edges - 1  # a rejected loop is left out
    rows = list(csv.DictReader(open(out / "report.csv")))
    assert len(rows) == n_edges and {"edge", "status", "class_before", "class_after"} <= set(rows[0])
    assert any(r["status"] in ("fixed", "accepted") and float(r["change_m"]) > 0 for r in rows)
    doc = json.loads((out / "report.json").read_text())
    assert len(doc["edges"]) == n_edges and "ate_before" in doc["summary"]


def _inspect(page, tag: str, docs: bool = False, snap_to=None) -> tuple[tuple[int, int], float, float]:
    """Select the worst edge through the queue, colour it by co-visibility and by evidence, snap it in the fields.

    The snap nudges y by 0.4 m, or types in all six fields of ``snap_to(edge) -> T`` (the ground truth).
    Returns the edge, the seconds from the click to the pair's panel and from the last field to its score.
    """
    t = time.perf_counter()
    page.get_by_role("button", name="Next edge").click()
    page.get_by_text(re.compile(r"Edge \d+→\d+ · ")).wait_for(timeout=10_000)
    t_select = time.perf_counter() - t
    header = page.get_by_text(re.compile(r"Edge \d+→\d+ · ")).inner_text()
    edge = tuple(int(x) for x in re.search(r"Edge (\d+)→(\d+)", header).groups())
    _shot(page, f"viewer_pair_{tag}.png")

    page.get_by_text("Colour by co-visibility", exact=True).first.click()  # computed on demand
    page.get_by_text(re.compile(r"Co-visible: target \d+ of \d+")).wait_for(timeout=60_000)
    _shot(page, f"viewer_pair_covisibility_{tag}.png", "viewer_pair_covisibility.png" if docs else None)
    page.get_by_text("Colour by co-visibility", exact=True).first.click()
    page.get_by_text("Misalignment evidence", exact=True).first.click()
    page.get_by_text("Misalignment evidence: Sinkhorn divergence").wait_for(timeout=30_000)
    _shot(page, f"viewer_pair_evidence_{tag}.png")
    page.get_by_text("Misalignment evidence", exact=True).first.click()

    page.get_by_text("Snap gizmo", exact=True).first.click()
    if snap_to is None:
        values = {"y (m)": float(page.get_by_label("y (m)").input_value()) + 0.4}
    else:
        from fact.geometry import to_xyz_rpy

        x, y, z, roll, pitch, yaw = to_xyz_rpy(snap_to(edge))
        values = {"x (m)": x, "y (m)": y, "z (m)": z} | {
            f"{a} (°)": float(np.degrees(v)) for a, v in (("roll", roll), ("pitch", pitch), ("yaw", yaw))
        }
    t = fill_numbers(page, values)
    page.get_by_text("Proposal: snap").wait_for(timeout=60_000)
    t_snap = time.perf_counter() - t
    _shot(page, f"viewer_snap_gizmo_{tag}.png", "viewer_snap_gizmo.png" if docs else None)
    page.get_by_role("button", name="Cancel").click()
    page.get_by_text("No proposal").wait_for(timeout=10_000)
    return edge, t_select, t_snap


def test_review_a_scene_in_the_browser(browser, tiny_scene):
    from fact.io.scene import load_scene

    scene = load_scene(tiny_scene)
    ARTIFACTS.mkdir(exist_ok=True)
    server = Server(tiny_scene, ARTIFACTS / "factviz_tiny.log")
    try:
        page = open_page(browser, server.url, downloads=True)
        t_page = time.perf_counter() - server.t0
        # first open of a scene without predictions: scored in the background, with a progress bar
        page.get_by_text("Scoring edges").wait_for(timeout=60_000)
        _shot(page, "viewer_scoring_progress.png")
        wait_until(lambda: (tiny_scene / "predictions.json").exists(), 300, "the whole-scene prediction")
        page.get_by_text("Scoring edges").wait_for(state="hidden", timeout=30_000)
        _shot(page, "viewer_map_tiny.png")

        (target, source), t_select, t_snap = _inspect(page, "tiny")
        page.get_by_text("Snap gizmo", exact=True).first.click()

        # re-register from the current estimate; FACT's verdict decides the button: Apply, or Apply anyway
        page.get_by_role("button", name="Re-register").click()
        page.get_by_text("Proposal: reregister").wait_for(timeout=120_000)
        _shot(page, "viewer_reregister.png")
        better = page.get_by_text("FACT: better").count() > 0
        page.get_by_role("button", name="Apply" if better else "Apply anyway", exact=True).click()
        entries = wait_until(
            lambda: [e for e in _journal(tiny_scene) if e["action"] == "reregister"], 30, "the journal"
        )
        assert entries[0]["edges"] == [[target, source]] and entries[0]["note"] == "gicp"
        assert np.asarray(entries[0]["T_after"][0]).shape == (4, 4) and entries[0]["client"].startswith("tab-")
        status = "fixed" if better else "changed"
        page.get_by_text(f"· {status} ·").first.wait_for(timeout=30_000)

        # undo by hotkey, redo by button: both journalled, the edge back as it was applied
        page.mouse.click(40, 300)  # focus the page, not an input: hotkeys are ignored while typing
        page.keyboard.press("Control+z")
        wait_until(lambda: _journal(tiny_scene)[-1]["action"] == "undo", 20, "undo by hotkey")
        page.get_by_role("button", name="Redo").click()
        wait_until(lambda: _journal(tiny_scene)[-1]["action"] == "redo", 20, "redo by button")
        page.get_by_text(f"· {status} ·").first.wait_for(timeout=30_000)

        # a second tab sees the same review; its accept of this edge drops this tab's proposal on it
        page.get_by_label("y (m)").fill(f"{float(page.get_by_label('y (m)').input_value()) + 0.2:.3f}")
        page.get_by_label("y (m)").press("Enter")
        page.get_by_text("Proposal: snap").wait_for(timeout=60_000)
        other = open_page(browser, server.url)
        other.get_by_label("Edge", exact=True).click()
        other.get_by_role("option", name=re.compile(f" {target}→{source} .*{status}")).click()
        other.get_by_text(f"Edge {target}→{source} · ").wait_for(timeout=20_000)
        other.get_by_role("button", name="Accept edge").click()
        wait_until(lambda: _journal(tiny_scene)[-1]["action"] == "accept", 20, "accept in the other tab")
        page.get_by_text("Edge changed in another tab").wait_for(timeout=20_000)
        page.get_by_text("No proposal").wait_for(timeout=10_000)
        page.get_by_text("· accepted ·").first.wait_for(timeout=10_000)
        assert _journal(tiny_scene)[-1]["client"] != entries[0]["client"]
        # a tab opened after edits shows Undo enabled; this tab undoing the other's accept tells the other tab
        assert other.get_by_role("button", name="Undo").is_enabled()
        page.get_by_role("button", name="Undo").click()
        other.get_by_text("Your edit was undone in another tab").wait_for(timeout=20_000)
        undo = wait_until(lambda: _journal(tiny_scene)[-1]["action"] == "undo" and _journal(tiny_scene)[-1], 20, "undo")
        assert undo["note"].startswith("undo of accept") and undo["edges"] == [[target, source]]
        page.get_by_role("button", name="Redo").click()
        wait_until(lambda: _journal(tiny_scene)[-1]["action"] == "redo", 20, "redo of the accept")
        page.get_by_text("· accepted ·").first.wait_for(timeout=10_000)
        other.close()

        # a gross error (about 8 m and 30 deg) typed in: FACT calls it worse, so it takes 'Apply anyway', and the
        # edge stays queued as still flagged; the candidate search then repairs it and FACT calls the repair better
        shift = {"x (m)": 6.0, "y (m)": 5.0, "yaw (°)": 30.0}
        fill_numbers(page, {k: float(page.get_by_label(k).input_value()) + v for k, v in shift.items()})
        page.get_by_text("Proposal: snap").wait_for(timeout=60_000)
        page.get_by_text("no improvement").first.wait_for(timeout=10_000)
        page.get_by_role("button", name="Apply anyway", exact=True).click()
        page.get_by_text("· changed · still flagged ·").first.wait_for(timeout=30_000)
        page.get_by_role("button", name="Repair (candidate search)").click()
        page.get_by_text("Proposal: repair").wait_for(timeout=120_000)
        page.get_by_text("Candidates considered").wait_for(timeout=10_000)
        _shot(page, "viewer_repair_candidates.png", "viewer_repair_candidates.png")
        page.get_by_role("button", name="Apply", exact=True).click()
        repair = wait_until(lambda: [e for e in _journal(tiny_scene) if e["action"] == "repair"], 30, "the journal")[0]
        assert int(np.argmax(repair["scores_after"][0])) < int(np.argmax(repair["scores_before"][0])) == 4
        page.get_by_text("· fixed ·").first.wait_for(timeout=30_000)

        # a click on a 3-D edge selects it: choosing the edge again frames the camera on it as the map now
        # places it (the applied fix may have moved it), so after closing the pair its edge is at the centre
        page.get_by_label("Edge", exact=True).click()
        page.get_by_role("option", name=re.compile(f" {target}→{source} ")).click()
        page.wait_for_timeout(1000)
        page.get_by_role("button", name="Close pair").click()
        page.get_by_text(re.compile(r"Edge \d+→\d+ · ")).wait_for(state="hidden", timeout=10_000)
        page.wait_for_timeout(1500)
        box = page.locator("canvas[data-engine]").bounding_box()
        page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        # a loop closure can lie along the odometry edges it spans: the click selects one of the edges there
        page.get_by_text(re.compile(r"Edge \d+→\d+ · ")).wait_for(timeout=20_000)
        _shot(page, "viewer_clicked_edge.png")

        # the paper's demo button (the tiny scene may have nothing flagged)
        page.get_by_role("button", name="Close pair").click()
        page.get_by_text(re.compile(r"Edge \d+→\d+ · ")).wait_for(state="hidden", timeout=10_000)
        page.get_by_text("Export", exact=True).first.click()
        page.get_by_role("button", name="Fix every flagged edge").click()
        page.get_by_text(re.compile("Nothing fixed|Flagged edges fixed")).first.wait_for(timeout=300_000)

        # export, offered as a download
        page.get_by_role("button", name="Export corrected map").click()
        page.get_by_text("Export written").wait_for(timeout=120_000)
        _check_export(tiny_scene, len(scene), len(scene.edges))
        with page.expect_download(timeout=60_000) as info:
            page.get_by_role("button", name="Download file").click()
        got = Path(info.value.path())
        assert got.read_bytes() == (tiny_scene / "export" / info.value.suggested_filename).read_bytes()
        page.get_by_text("ATE rmse").wait_for(timeout=30_000)
        _shot(page, "viewer_export.png")
        page.close()
    finally:
        server.stop()
    times = server.times() | {"browser_page_ready_s": [t_page], "browser_select_to_pair_s": [t_select],
                              "browser_snap_to_score_s": [t_snap]}  # fmt: skip
    (ARTIFACTS / "timings_tiny.json").write_text(json.dumps(times, indent=1))  # measured, not asserted


def test_a_tab_reconnects_after_a_restart_and_scoring_resumes(browser, tiny_scene, tmp_path):
    """Stopped (SIGTERM) while it scores the scene, the server has written the chunks it finished; restarted on
    the same port, it scores only the rest, and the tab left open reconnects by itself and shows the scores."""
    root = tmp_path / "tiny"
    scene_copy(tiny_scene, root, fresh=True)
    first = Server(root, tmp_path / "first.log")
    page = open_page(browser, first.url)
    log = []
    page.on("console", lambda m: log.append(m.text))
    try:
        wait_until(lambda: (root / "predictions.json").exists(), 300, "the first chunk of scores")
        t = time.perf_counter()
        first.stop()
        assert time.perf_counter() - t < 5 and first.proc.returncode == 0
        log.clear()
    finally:
        first.stop()
    rows = json.loads((root / "predictions.json").read_text())["edges"]
    left = sum(r.get("error") == "unscored" for r in rows)
    assert 0 < left < len(rows)
    second = Server(root, tmp_path / "second.log", port=first.port)
    try:
        assert f"{left} unscored" in second.text()
        second.wait_time("predict_scene", timeout=300)
        # playwright hands the page's events over only while it is called: wait in the page
        wait_until(lambda: page.wait_for_timeout(200) or any(m.startswith("Connected!") for m in log), 60,
                   "the open tab to reconnect")  # fmt: skip
        page.get_by_text("Scoring edges").wait_for(state="hidden", timeout=60_000)
        wait_until(lambda: page.locator("td", has_text=re.compile("^unscored$")).count() == 0, 30, "every row scored")
        assert not any(r.get("error") for r in json.loads((root / "predictions.json").read_text())["edges"])
        _shot(page, "viewer_after_restart.png")
    finally:
        second.stop()
        page.close()


def test_demo_scene_screenshots_and_times(browser, demo_scene, tmp_path):
    """The docs' screenshots and the times on the demo scene (180 scans, predictions)."""
    ARTIFACTS.mkdir(exist_ok=True)
    root = tmp_path / "demo"  # a copy: the fix below must not touch the user's cached scene
    scene_copy(demo_scene, root)
    server = Server(root, ARTIFACTS / "factviz_demo.log")
    try:
        page = open_page(browser, server.url)
        wait_until(lambda: "startup_to_map_sent" in server.times(), 60, "the map")
        t_ready = time.perf_counter() - server.t0
        _shot(page, "viewer_map_demo.png", "viewer_map.png")
        from fact.io.scene import load_scene

        scene = load_scene(demo_scene)
        gt = {e.key: scene.gt_relative(e) for e in scene.edges}
        _, t_select, t_snap = _inspect(page, "demo", docs=True, snap_to=gt.get)

        # an edge on a weakly constrained scan (fact.mapping.degeneracy) warns in its panel; chosen through the queue
        weak = [r for r in json.loads((root / "predictions.json").read_text())["edges"] if r.get("weakly_constrained")]
        assert weak, "the demo's corridor scans are weakly constrained"
        page.get_by_label("Edge", exact=True).click()
        page.get_by_role("option", name=re.compile(rf"^\d+\. {weak[0]['target']}→{weak[0]['source']} ")).click()
        page.get_by_text(re.compile(rf"Edge {weak[0]['target']}→{weak[0]['source']} · ")).wait_for(timeout=10_000)
        page.get_by_text("Weakly constrained").wait_for(timeout=10_000)
        _shot(page, "viewer_pair_weak_demo.png")

        # the paper's demo: every flagged edge replaced by its ground truth, the map before and after
        page.get_by_role("button", name="Close pair").click()
        page.get_by_text("Export", exact=True).first.click()
        choose(page, "Variant", "gt")
        page.get_by_role("button", name="Fix every flagged edge").click()
        page.get_by_text("ATE rmse").wait_for(timeout=120_000)
        entry = wait_until(lambda: [e for e in _journal(root) if e["action"] == "fix_flagged"], 30, "the journal")[0]
        assert entry["note"] == "gt" and len(entry["edges"]) >= 1
        _shot(page, "viewer_fixed_summary.png")
        page.get_by_text("Export", exact=True).first.click()
        page.get_by_text("Map and filters", exact=True).first.click()
        page.get_by_role("button", name="View whole map").click()
        page.wait_for_timeout(4000)  # 180 scans move: software WebGL takes a few frames
        _shot(page, "viewer_fixed_after.png")
        page.get_by_text("Map as opened (before)", exact=True).first.click()
        page.wait_for_timeout(4000)
        _shot(page, "viewer_fixed_before.png")
        page.close()
    finally:
        server.stop()
    times = server.times() | {"browser_map_ready_s": [t_ready], "browser_select_to_pair_s": [t_select],
                              "browser_snap_to_score_s": [t_snap]}  # fmt: skip
    (ARTIFACTS / "timings_demo.json").write_text(json.dumps(times, indent=1))
