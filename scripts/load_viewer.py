"""Load test of the viewer: several headless chromium clients at once doing random select / snap / re-register /
apply / cancel / undo / redo on one `factviz` server for a bounded time, then checks.

Each client is its own chromium in its own thread with its own seeded random stream (tests/viewer_load_client.py,
on tests/viewer_harness.py), all on a copy of the scene (the journal starts empty). Measured: per action kind, the seconds from the client's
action until its tab shows the result (for undo and redo: until the tab's journal entry is written and a frame
drawn), with the server's `factviz: time NAME S s` lines where it logs one; errors (page errors, console errors,
server tracebacks, error notifications, actions that fail or time out); the server's memory (VmRSS of it and its
children) after a warm-up; and at the end whether the journal replays (factviz.review.Review) to the state the
server last had (its export: report.json and poses_kitti.txt) and holds exactly the edits the clients made.
Conflicts between tabs (an edge changed by another tab under a proposal) are expected: counted, not errors.

    .venv/bin/python scripts/load_viewer.py [SCENE] [--duration S] [--clients N] [--seed N] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))
from viewer_harness import Server, launch_chromium, open_page, scene_copy  # noqa: E402
from viewer_load_client import ACTIONS, Client, JournalTail, Record  # noqa: E402

TINY_RECIPE = REPO / "scenes" / "tiny.yaml"
SERVER_TIMES = {"select": "select_to_pair_sent", "snap": "snap_release_to_score_shown", "reregister": "reregister"}
SERVER_ERRORS = re.compile(r"Traceback|redraw failed|Internal error|Exception")
MEMORY_WINDOW_S = 10.0  # the RSS at the end: the median over this long


def tree_rss_kb(pid: int) -> tuple[int, int]:
    """VmRSS in kB of the process and of it with all its descendants (0 for one that is gone)."""

    def rss(p: int) -> int:
        try:
            text = Path(f"/proc/{p}/status").read_text()
        except OSError:
            return 0
        m = re.search(r"VmRSS:\s+(\d+) kB", text)
        return int(m.group(1)) if m else 0

    def children(p: int) -> list[int]:
        out = []
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                out += [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                pass
        return out

    todo, total = children(pid), rss(pid)
    own = total
    while todo:
        p = todo.pop()
        total += rss(p)
        todo += children(p)
    return own, total


class Sampler(threading.Thread):
    """VmRSS of the server (and with its children) once a second: (time.monotonic(), own kB, total kB)."""

    def __init__(self, pid: int):
        super().__init__(name="rss-sampler", daemon=True)
        self.pid, self.samples, self.stop = pid, [], threading.Event()

    def run(self) -> None:
        while not self.stop.wait(1.0):
            self.samples.append((time.monotonic(), *tree_rss_kb(self.pid)))


# ---- the run ---------------------------------------------------------------------------------------------
def final_state(url: str) -> dict:
    """A new tab after the load: its Undo / Redo buttons, and the server's state exported to SCENE/export."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = launch_chromium(pw)
        try:
            page = open_page(browser, url)
            ui = {w: page.get_by_role("button", name=w, exact=True).is_enabled() for w in ("Undo", "Redo")}
            page.get_by_text("Export", exact=True).first.click()
            page.get_by_role("button", name="Export corrected map").click()
            written = page.get_by_text("Export written")
            failed = page.locator(".mantine-Notification-root").filter(has_text=re.compile("Could not|Internal error"))
            written.or_(failed).first.wait_for(timeout=120_000)
            if not written.first.is_visible():
                ui["export_error"] = " ".join(failed.first.inner_text().split())
        finally:
            browser.close()
    return ui


def replay(root: Path, ui: dict, records: list[Record]) -> dict:
    """The journal replayed in a fresh Review against the server's export (its edges and poses, and the same export
    written from the replay), and the journal's edits against the clients'."""
    from collections import Counter

    from factviz.journal import JOURNAL_NAME, Journal
    from factviz.report import edge_rows, export_review
    from factviz.review import Review

    again = Review.open(root)
    rows = json.loads(json.dumps(edge_rows(again)))
    served = json.loads((root / "export" / "report.json").read_text())["edges"]
    files = export_review(again, root.parent / "replayed")  # the same files, byte for byte
    files_differ = sorted(p.name for p in files.values() if p.read_bytes() != (root / "export" / p.name).read_bytes())
    poses = np.loadtxt(root / "export" / "poses_kitti.txt").reshape(-1, 3, 4)
    pose_diff = float(np.abs(again.poses[:, :3] - poses).max())
    differ = [r["edge"] for r, s in zip(rows, served, strict=True) if r != s]
    entries = Journal(root / JOURNAL_NAME).read()
    made = Counter(r.kind for r in records if r.outcome == "ok" and r.kind in ("apply", "undo", "redo"))
    logged = Counter("apply" if e.action in ("snap", "reregister") else e.action for e in entries)
    history = (again.can_undo, again.can_redo) == (ui["Undo"], ui["Redo"])
    out = {"entries": len(entries), "edges_differ": differ, "files_differ": files_differ, "max_pose_diff": pose_diff,
           "undo_redo_as_served": history, "edits_made": dict(made), "edits_logged": dict(logged),
           "statuses": dict(Counter(r["status"] for r in rows))}  # fmt: skip
    out["equal"] = not differ and not files_differ and pose_diff <= 1e-9 and history and made == logged
    return out


def quantiles(values: list[float]) -> dict:
    if not values:
        return {"n": 0, "p50_s": None, "p95_s": None}
    return {"n": len(values), "p50_s": float(np.percentile(values, 50)), "p95_s": float(np.percentile(values, 95))}


def action_stats(records: list[Record], warm_s: float, server_times: dict, warm_counts: dict) -> dict:
    """Per action kind: outcomes over the whole load, latencies after the warm-up (the tab's and the server's)."""
    out = {}
    for kind in ACTIONS:
        mine = [r for r in records if r.kind == kind]
        row = {o: sum(r.outcome == o for r in mine) for o in ("ok", "conflict", "noop", "error")}
        row["browser"] = quantiles([r.seconds for r in mine if r.outcome == "ok" and r.t >= warm_s])
        if kind in SERVER_TIMES:
            name = SERVER_TIMES[kind]
            row["server"] = quantiles(server_times.get(name, [])[warm_counts.get(name, 0) :]) | {"name": name}
        out[kind] = row
    return out


def memory(samples: list[tuple], t0: float, warm_s: float, end_s: float) -> dict:
    """VmRSS: the most during the warm-up (the working set once every client has had a proposal scored), the
    median over the last MEMORY_WINDOW_S of the load, the growth between and the peak after the warm-up."""
    t = np.array([s[0] - t0 for s in samples])
    out = {}
    for col, name in ((1, "server"), (2, "with_children")):
        kb = np.array([s[col] for s in samples], np.float64)
        base = kb[(t >= 0) & (t <= warm_s)]
        last = kb[(t >= end_s - MEMORY_WINDOW_S) & (t <= end_s)]
        after = kb[t >= warm_s]
        if not len(base) or not len(last) or not len(after):
            out[name] = None
            continue
        b, e = float(base.max()), float(np.median(last))
        out[name] = {"warm_mb": b / 1024, "end_mb": e / 1024, "peak_after_warmup_mb": float(after.max()) / 1024,
                     "growth": e / b - 1.0, "peak_growth": float(after.max()) / b - 1.0}  # fmt: skip
    return out


def server_errors(text: str) -> list[str]:
    """Tracebacks and failed repaints in the server's log, each with the lines after it."""
    lines = text.splitlines()
    return ["\n".join(lines[n : n + 12]) for n, line in enumerate(lines) if SERVER_ERRORS.search(line)]


def run_load(scene: Path, *, duration: float, clients: int = 4, seed: int = 0, warmup: float | None = None,
             think_s: float = 0.5, port: int | None = None, log: Path | None = None) -> dict:  # fmt: skip
    """The load on a copy of the scene; every figure in a dict (the --json document)."""
    warmup = max(15.0, 0.2 * duration) if warmup is None else warmup
    t_run = time.perf_counter()
    result: dict[str, Any] = {"scene": str(scene), "duration_s": duration, "clients": clients, "seed": seed,
                              "warmup_s": warmup, "think_s": think_s, "cpus": os.cpu_count(),
                              "load_avg_at_start": os.getloadavg()}  # fmt: skip
    errors: list[str] = []
    with tempfile.TemporaryDirectory(prefix="load_viewer_") as tmp:
        from factviz.journal import JOURNAL_NAME

        root = scene_copy(scene, Path(tmp) / scene.name)
        predicted = (root / "predictions.json").exists()
        server = Server(root, Path(tmp) / "factviz.log", port)
        sampler = Sampler(server.proc.pid)
        sampler.start()
        plan = {"go": threading.Event(), "opened": [threading.Event() for _ in range(clients)],
                "deadline": float("inf"), "t0": 0.0, "think_s": think_s}  # fmt: skip
        journal = JournalTail(root / JOURNAL_NAME)
        threads = [Client(n, server.url, seed, journal, plan) for n in range(clients)]
        try:
            for c in threads:
                c.start()
            for e in plan["opened"]:
                e.wait(600)
            if not predicted:  # a first open scores the scene: part of the start, not of the load
                server.wait_time("predict_scene", timeout=3600)
            result["startup_s"] = time.perf_counter() - t_run
            plan["t0"] = t0 = time.monotonic()
            plan["deadline"] = t0 + duration
            plan["go"].set()
            warm_counts, warm_s = None, float("inf")
            while any(c.is_alive() for c in threads):
                if server.proc.poll() is not None:
                    errors.append(f"the server exited ({server.proc.returncode})")
                    plan["deadline"] = 0.0
                    break
                scored = all(any(r.kind in ("snap", "reregister") and r.outcome == "ok" for r in c.records)
                             for c in threads)  # fmt: skip
                if warm_counts is None and time.monotonic() - t0 >= warmup and scored:
                    warm_counts = {k: len(v) for k, v in server.times().items()}
                    warm_s = time.monotonic() - t0
                if time.monotonic() > t0 + duration + 600:
                    errors.append("clients still running 10 minutes after the deadline")
                    break
                time.sleep(0.5)
            end_s = time.monotonic() - t0
            ui = final_state(server.url)
            result["server_times"] = server.times()
        finally:
            sampler.stop.set()
            log_text = server.text()
            server.stop()
            if log is not None:
                log.write_text(log_text)
        records = [r for c in threads for r in c.records]
        errors += [e for c in threads for e in c.errors] + server_errors(log_text)
        if warm_counts is None:
            errors.append("no warm-up: a client had no proposal scored in the whole load")
        result["actions"] = action_stats(records, warm_s, result["server_times"], warm_counts or {})
        result["memory"] = memory(sampler.samples, t0, warm_s, end_s)
        result["warm_s"] = warm_s if warm_counts is not None else None
        if "export_error" in ui:
            errors.append(f"export failed: {ui['export_error']}")
        result["replay"] = replay(root, ui, records) if "export_error" not in ui else {"equal": False}
        result["notifications"] = sorted({" ".join(n.split())[:80] for c in threads for n in c.notes})
    result |= {"load_s": end_s, "runtime_s": time.perf_counter() - t_run, "errors": errors, "n_errors": len(errors),
               "records": [asdict(r) for r in records],
               "rss_samples": [(round(s[0] - t0, 1), s[1], s[2]) for s in sampler.samples]}  # fmt: skip
    return result


def passed(result: dict) -> bool:
    mem = result["memory"]["with_children"]
    return result["n_errors"] == 0 and mem is not None and mem["growth"] < 0.2 and result["replay"]["equal"]


def table(result: dict) -> str:
    """Per action: outcomes and p50/p95 seconds (the tab's, and the server's log line where there is one)."""
    lines = [f"{'action':<11} {'ok':>4} {'confl':>5} {'noop':>4} {'err':>3}  {'p50 s':>6} {'p95 s':>6}  "
             f"{'server p50':>10} {'p95':>6}  server line", "-" * 90]  # fmt: skip
    fmt = lambda v: f"{v:6.2f}" if v is not None else "     -"  # noqa: E731
    for kind, row in result["actions"].items():
        b, s = row["browser"], row.get("server", {})
        lines.append(f"{kind:<11} {row['ok']:4d} {row['conflict']:5d} {row['noop']:4d} {row['error']:3d}  "
                     f"{fmt(b['p50_s'])} {fmt(b['p95_s'])}  {fmt(s.get('p50_s')):>10} {fmt(s.get('p95_s'))}  "
                     f"{s.get('name', '')}")  # fmt: skip
    lines.append("-" * 90)
    for name, m in result["memory"].items():
        if m is not None:
            lines.append(f"memory ({name}): {m['warm_mb']:.0f} MB after warm-up, {m['end_mb']:.0f} MB at the end "
                         f"({100 * m['growth']:+.1f} %), peak {m['peak_after_warmup_mb']:.0f} MB")  # fmt: skip
    r = result["replay"]
    if "entries" not in r:
        lines.append("replay: not checked (no export of the server's state)")
    else:
        lines.append(f"replay: {'equal' if r['equal'] else 'DIFFERENT'} ({r['entries']} journal entries; edges "
                     f"differing {r['edges_differ']}, export files differing {r['files_differ']}, max pose diff "
                     f"{r['max_pose_diff']:.1e}, undo/redo as served {r['undo_redo_as_served']}; edits made "
                     f"{r['edits_made']}, logged {r['edits_logged']})")  # fmt: skip
    lines.append(f"errors: {result['n_errors']}" + "".join(f"\n  {e.splitlines()[0]}" for e in result["errors"][:20]))
    lines.append(f"load {result['load_s']:.0f} s with {result['clients']} clients (warm-up {result['warm_s'] or 0:.0f} "
                 f"s) after a start of {result['startup_s']:.0f} s (server, tabs, scoring), {result['runtime_s']:.0f} s "
                 f"in all: {'PASS' if passed(result) else 'FAIL'}")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", type=Path, help="scene folder (default: the tiny test scene, simulated once)")
    ap.add_argument("--duration", type=float, default=300.0, help="seconds of load (default 300)")
    ap.add_argument("--clients", type=int, default=4, help="browsers at once (default 4)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the clients' random actions")
    ap.add_argument(
        "--warmup",
        type=float,
        help="least seconds before memory and latencies count (default 20 %%, "
        ">= 15); the warm-up also lasts until every client has had a proposal scored",
    )
    ap.add_argument("--think", type=float, default=0.5, help="longest pause between a client's actions (s)")
    ap.add_argument("--json", type=Path, help="write every figure here")
    ap.add_argument("--port", type=int, help="port for factviz (default: a free one)")
    ap.add_argument("--log", type=Path, help="keep the server's log here")
    args = ap.parse_args(argv)
    if args.scene is None:
        from fact.sim.cache import cached_scene

        args.scene = cached_scene(TINY_RECIPE)
    result = run_load(args.scene.resolve(), duration=args.duration, clients=args.clients, seed=args.seed,
                      warmup=args.warmup, think_s=args.think, port=args.port, log=args.log)  # fmt: skip
    print(table(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0 if passed(result) else 1


if __name__ == "__main__":
    sys.exit(main())
