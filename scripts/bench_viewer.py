"""Benchmark of the viewer's speed targets, in Debian's headless chromium.

1. startup: from launching `factviz SCENE` to the map and edges drawn (target 10 s, predictions cached);
2. select: a queue entry chosen until its pair is shown (target 1 s; median over --selects edges);
3. snap: a nudge in the snap number fields until the new score is shown (target 2 s; median over --snaps);
4. whole-scene prediction on a copy of the scene without predictions (target 150 s for 150 edges;
   --skip-predict leaves it out: it takes minutes).
Each is measured by the server (its `factviz: time NAME S s` log lines) and by the browser (wall clock
here, software WebGL). Writes a table to stdout and everything to --json.

--scale opens the whole-sequence scene (scenes/scale/sequence.yaml, 4,500 scans, simulated into the cache the
first time: about an hour) against the sequence targets (map drawn in 15 s, a pair in 1 s, the server under
8 GB, the browser under 2 M points). It measures the viewer, not the model: where the scene has no predictions
it is given the ground truth's classes as predictions (scoring 4,500 scans takes over an hour on 2 cores).

    .venv/bin/python scripts/bench_viewer.py [SCENE] [--scale] [--json FILE] [--skip-predict] [--port P]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))
from viewer_harness import Server, edge_of, fill_numbers, launch_chromium, next_frame, open_page, scene_copy  # noqa: E402

from factviz.demo import DEMO_RECIPE  # noqa: E402

TARGETS = {"startup_s": 10.0, "select_s": 1.0, "snap_s": 2.0, "predict_150_edges_s": 150.0}
SCALE_RECIPE = REPO / "scenes" / "scale" / "sequence.yaml"
SCALE_TARGETS = {**TARGETS, "startup_s": 15.0, "server_memory_gb": 8.0, "browser_points": 2_000_000}


def ground_truth_predictions(scene: Path) -> None:
    """predictions.json whose classes are the ground truth's (0.9 on the true class): the viewer measured alone."""
    from fact.geometry import N_CLASSES, pcr_class
    from fact.io.scene import load_scene
    from fact.verdicts import predictions_json, summarise, write_predictions

    s = load_scene(scene)
    preds = []
    for e in s.edges:
        p = np.full(N_CLASSES, 0.1 / (N_CLASSES - 1))
        p[int(pcr_class(s.true_epsilon(e)))] = 0.9
        preds.append(summarise(p, e.target, e.source, e.kind))
    write_predictions(scene / "predictions.json", predictions_json("ground truth (viewer benchmark)", preds, s))


def server_memory_gb(server: Server) -> float:
    """The factviz process's peak resident memory (VmHWM)."""
    status = Path(f"/proc/{server.proc.pid}/status").read_text()
    return int(re.search(r"VmHWM:\s+(\d+) kB", status).group(1)) / 2**20


def points_sent(server: Server) -> dict[str, int]:
    """Points of the map level and of the fine scans near the focus, from the server's log."""
    m = re.findall(r"map level [0-9.]+ m voxels \((\d+) points\)", server.text())
    d = re.findall(r"factviz: detail (\d+) points", server.text())
    return {"map_level": int(m[-1]) if m else None, "detail_max": max(map(int, d)) if d else None}


def median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def frame_time(page: Any, t0: float) -> float:
    """Seconds from t0 until the page has drawn what it has received."""
    next_frame(page)
    return time.perf_counter() - t0


def bench_startup(server: Server, page: Any, predicted: bool) -> dict[str, Any]:
    """Launch to listening, to the GUI with the queue, to the map drawn; waits for a first prediction."""
    t_gui = time.perf_counter() - server.t0
    page.get_by_text("edges through the filters").wait_for(timeout=60_000)
    t_queue = time.perf_counter() - server.t0
    map_sent = server.wait_time("startup_to_map_sent")[0]
    out = {
        "predictions_cached": predicted,
        "launch_to_listening_s": server.t_listening - server.t0,
        "launch_to_gui_s": t_gui,
        "launch_to_queue_s": t_queue,
        "launch_to_map_drawn_s": frame_time(page, server.t0),  # the map went out before the queue showed
        "server_startup_to_map_sent_s": map_sent,
        "server_client_map_sent_s": server.wait_time("client_map_sent")[0],
    }
    if not predicted:  # a first open scores the scene first: wait for it, with the progress bar
        server.wait_time("predict_scene", timeout=3600)
        page.get_by_text("Scoring edges").wait_for(state="hidden", timeout=60_000)
        out["server_predict_scene_s"] = server.times()["predict_scene"][0]
    return out


def bench_select(server: Server, page: Any, n: int) -> dict[str, Any]:
    """Choose the n worst queue entries one after the other (the last one stays open)."""
    text, frame = [], []
    for rank in range(1, n + 1):
        page.get_by_label("Edge", exact=True).click()
        option = page.get_by_role("option").nth(rank)  # option 0 is "(choose an edge)"
        edge = edge_of(option.inner_text())
        t = time.perf_counter()
        option.click()
        page.get_by_text(f"Edge {edge[0]}→{edge[1]} · ").wait_for(timeout=30_000)
        text.append(time.perf_counter() - t)
        frame.append(frame_time(page, t))
        page.wait_for_timeout(500)
    server_s = server.wait_time("select_to_pair_sent", n)[-n:]
    return {"edges": n, "server_s": server_s, "browser_text_s": text, "browser_drawn_s": frame,
            "server_median_s": median(server_s), "browser_median_s": median(frame)}  # fmt: skip


def bench_filter(server: Server, page: Any, n: int) -> dict[str, Any]:
    """Toggle the I0 class filter n times: the click until the queue's count has changed."""
    from fact.geometry import class_label

    page.get_by_text("Map and filters", exact=True).first.click()
    box = page.get_by_label(class_label(0), exact=True)
    browser_s = []
    for _ in range(n):
        before = page.get_by_text("edges through the filters").first.inner_text()
        t = time.perf_counter()
        box.click()
        page.wait_for_function("(t) => !document.body.innerText.includes(t)", arg=before.split(",")[0],
                               timeout=30_000)  # fmt: skip
        browser_s.append(time.perf_counter() - t)
        page.wait_for_timeout(300)
    if n % 2:
        box.click()  # the filter as it was
    page.get_by_text("Map and filters", exact=True).first.click()
    server_s = server.wait_time("refresh_sent", n)[-n:]
    return {"toggles": n, "server_s": server_s, "browser_s": browser_s,
            "server_median_s": median(server_s), "browser_median_s": median(browser_s)}  # fmt: skip


def bench_snap(server: Server, page: Any, n: int) -> dict[str, Any]:
    """Nudge y of the open pair by 0.1 m n times (cancelled in between): field to the proposal's score."""
    page.get_by_text("Snap gizmo", exact=True).first.click()
    browser_s = []
    for _ in range(n):
        y = float(page.get_by_label("y (m)").input_value())
        t = fill_numbers(page, {"y (m)": y + 0.1})
        page.get_by_text("Proposal: snap").wait_for(timeout=120_000)
        browser_s.append(time.perf_counter() - t)
        page.get_by_role("button", name="Cancel").click()
        page.get_by_text("No proposal").wait_for(timeout=10_000)
    page.get_by_text("Snap gizmo", exact=True).first.click()
    server_s = server.wait_time("snap_release_to_score_shown", n)[-n:]
    return {"nudges": n, "server_s": server_s, "browser_s": browser_s,
            "server_median_s": median(server_s), "browser_median_s": median(browser_s)}  # fmt: skip


def bench_predict(browser: Any, scene: Path, tmp: Path, port: int | None) -> dict[str, Any]:
    """Open an unpredicted copy: launch until the progress bar is gone, edges/s, projected time for 150."""
    from fact.io.scene import load_scene

    root = scene_copy(scene, tmp / "unpredicted" / scene.name, fresh=True)
    n_edges = len(load_scene(root).edges)
    server = Server(root, tmp / "factviz_predict.log", port)
    try:
        page = open_page(browser, server.url)
        progress = page.get_by_text("Scoring edges")
        progress.first.wait_for(timeout=60_000)
        seen = progress.first.inner_text()
        seconds = server.wait_time("predict_scene", timeout=3600)[0]
        progress.first.wait_for(state="hidden", timeout=60_000)
        t_done = time.perf_counter() - server.t0
        page.close()
    finally:
        server.stop()
    rate = n_edges / seconds
    return {"edges": n_edges, "server_predict_scene_s": seconds, "launch_to_progress_gone_s": t_done,
            "progress_seen": seen, "edges_per_s": rate, "projected_150_edges_s": 150 / rate}  # fmt: skip


def table(result: dict[str, Any], targets: dict[str, float] = TARGETS) -> str:
    """The headline numbers against the targets, one row each."""
    st, se, sn, fi, pr = (result.get(k) or {} for k in ("startup", "select", "snap", "filter", "predict"))
    rows = [
        ("startup: launch → map drawn (browser)", st.get("launch_to_map_drawn_s"), targets["startup_s"]),
        ("startup: startup_to_map_sent (server)", st.get("server_startup_to_map_sent_s"), targets["startup_s"]),
        ("select → pair drawn, median (browser)", se.get("browser_median_s"), targets["select_s"]),
        ("select_to_pair_sent, median (server)", se.get("server_median_s"), targets["select_s"]),
        ("snap nudge → score, median (browser)", sn.get("browser_median_s"), targets["snap_s"]),
        ("snap_release_to_score_shown, median (server)", sn.get("server_median_s"), targets["snap_s"]),
        ("filter toggle → queue shown, median (browser)", fi.get("browser_median_s"), targets["select_s"]),
        ("refresh_sent, median (server)", fi.get("server_median_s"), targets["select_s"]),
        ("predict: projected for 150 edges", pr.get("projected_150_edges_s"), targets["predict_150_edges_s"]),
    ]
    lines = [f"{'measure':<46} {'seconds':>8} {'target':>7}  ok", "-" * 67]
    for name, value, target in rows:
        if value is None:
            continue
        lines.append(f"{name:<46} {value:8.2f} {target:7.1f}  {'yes' if value <= target else 'NO'}")
    if "server_memory_gb" in result:
        gb, pts = result["server_memory_gb"], result["browser_points"]
        lines.append(f"{'server peak memory (GB)':<46} {gb:8.2f} {targets['server_memory_gb']:7.1f}  "
                     f"{'yes' if gb <= targets['server_memory_gb'] else 'NO'}")  # fmt: skip
        total = sum(v or 0 for v in pts.values())
        lines.append(f"{'points in the browser (map + fine near focus)':<46} {total:8d} {targets['browser_points']:7d}  "
                     f"{'yes' if total <= targets['browser_points'] else 'NO'}")  # fmt: skip
    if pr:
        lines.append(f"(predict: {pr['edges']} edges in {pr['server_predict_scene_s']:.1f} s, "
                     f"{pr['edges_per_s']:.2f} edges/s)")  # fmt: skip
    if not st.get("predictions_cached", True):
        lines.append("(startup measured on a scene without predictions: not the cached case of the target)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", type=Path, help="scene folder (default: the cached demo scene)")
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--skip-predict", action="store_true", help="leave out the whole-scene prediction (minutes)")
    ap.add_argument("--port", type=int, help="port for factviz (default: a free one)")
    ap.add_argument("--selects", type=int, default=5, help="edges to select (median)")
    ap.add_argument("--snaps", type=int, default=3, help="snap nudges (median)")
    ap.add_argument("--scale", action="store_true", help="the whole-sequence scene and its targets (see above)")
    ap.add_argument("--points", type=int, help="the viewer's --points (default its own)")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    if args.scene is None:
        from fact.sim.cache import cached_scene

        args.scene = cached_scene(SCALE_RECIPE if args.scale else DEMO_RECIPE)
    scene = args.scene.resolve()
    targets = SCALE_TARGETS if args.scale else TARGETS
    if args.scale:
        args.skip_predict = True  # over an hour
        if not (scene / "predictions.json").exists():
            ground_truth_predictions(scene)
    result: dict[str, Any] = {"scene": str(scene), "cpus": os.cpu_count(), "load_avg_at_start": os.getloadavg(),
                              "overview_cached": (scene / ".factviz_cache").is_dir(), "targets": targets,
                              "viewer_points": args.points}  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="bench_viewer_") as tmp, sync_playwright() as pw:
        browser = launch_chromium(pw)
        predicted = (scene / "predictions.json").exists()
        options = () if args.points is None else ("--points", str(args.points))
        server = Server(scene, Path(tmp) / "factviz.log", args.port, options=options, until="listening")
        try:
            page = open_page(browser, server.url)
            result["startup"] = bench_startup(server, page, predicted)
            result["select"] = bench_select(server, page, args.selects)
            result["snap"] = bench_snap(server, page, args.snaps)
            result["filter"] = bench_filter(server, page, 4)
            if args.scale:
                result["server_memory_gb"] = server_memory_gb(server)
                result["browser_points"] = points_sent(server)
            page.close()
            result["server_times"] = server.times()
        except BaseException:
            print(server.text()[-4000:], file=sys.stderr)
            raise
        finally:
            server.stop()
        if not args.skip_predict:
            result["predict"] = bench_predict(browser, scene, Path(tmp), args.port)
        browser.close()
    print(table(result, targets))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
