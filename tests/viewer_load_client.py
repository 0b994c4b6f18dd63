"""One client of the viewer's load test (scripts/load_viewer.py): a chromium of its own (viewer_harness) in a thread
of its own, doing random select / snap / re-register / apply / cancel / undo / redo with a seeded random stream.

Each action is timed from the client's action until its tab shows the result (undo and redo: until this tab's
journal entry is written and a frame drawn) and ends ok, conflict (another tab changed the edge under a proposal:
expected, not an error), noop (nothing left to undo) or error (it failed or timed out). Page errors, console errors
and notifications other than the expected ones are errors too.
"""

from __future__ import annotations

import json
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from viewer_harness import close_notifications, edge_of, fill_numbers, launch_chromium, next_frame, open_page

ACTIONS = ("select", "snap", "reregister", "apply", "cancel", "undo", "redo")
WEIGHTS = {"select": 2.0, "snap": 4.0, "reregister": 2.0, "undo": 1.5, "redo": 1.0}  # apply / cancel follow a proposal
P_APPLY = 0.6
P_REDO = 0.5  # of a redo right after an undo
TIMEOUT_S = {"select": 30, "snap": 120, "reregister": 180, "apply": 60, "cancel": 30, "undo": 60, "redo": 60}
NUDGES = (("x (m)", 0.3), ("y (m)", 0.3), ("yaw (°)", 3.0))
BENIGN = ("Software WebGL rendering detected", "Edge changed in another tab", "Changed in another tab",
          "Your edit was undone in another tab", "Your edit was redone in another tab", "Nothing to undo",
          "Nothing to redo")  # fmt: skip
POLL_MS = 200
VIEWPORT = (1024, 700)  # smaller than the browser test's: software WebGL in four browsers is most of the load
# every notification a tab shows, as it appears (they close by themselves, so polling could miss one)
WATCH_NOTES = """() => { window.__notes = []; const sel = '.mantine-Notification-root';
  new MutationObserver(ms => { for (const m of ms) for (const n of m.addedNodes) {
    if (!(n instanceof Element)) continue;
    for (const r of n.matches(sel) ? [n] : n.querySelectorAll(sel)) window.__notes.push(r.innerText); }
  }).observe(document.body, {childList: true, subtree: true}); }"""
REVISION = re.compile(r"Edge (\d+)→(\d+) · .*revision (\d+)")


@dataclass
class Record:
    """One action of one client."""

    client: int
    kind: str
    t: float  # seconds since the load began
    seconds: float | None  # action until the tab shows its result (None unless ok)
    outcome: str  # ok, conflict (another tab changed the edge), noop (nothing to undo), error
    note: str = ""


class JournalTail:
    """The scene's journal as it grows, shared by the client threads."""

    def __init__(self, path: Path):
        self.path, self.entries, self._offset, self._lock = path, [], 0, threading.Lock()

    def read(self) -> list[dict]:
        with self._lock:
            if self.path.exists():
                with open(self.path, "rb") as f:
                    f.seek(self._offset)
                    data = f.read()
                end = data.rfind(b"\n") + 1
                self.entries += [json.loads(line) for line in data[:end].splitlines() if line.strip()]
                self._offset += end
            return list(self.entries)

    def last_seq(self) -> int:
        return max((e["seq"] for e in self.read()), default=0)

    def find(self, cid: str, actions: tuple[str, ...], after: int) -> dict | None:
        return next((e for e in self.read() if e["seq"] > after and e["action"] in actions
                     and e["client"].startswith(cid)), None)  # fmt: skip


class Client(threading.Thread):
    """One chromium with one tab on the viewer, doing random actions until the deadline."""

    def __init__(self, n: int, url: str, seed: int, journal: JournalTail, plan: dict):
        super().__init__(name=f"client-{n}", daemon=True)
        self.n, self.url, self.journal, self.plan = n, url, journal, plan
        self.rng = np.random.default_rng([seed, n])
        self.cid = f"tab-{n}@"  # viser numbers tabs in the order they connect: the clients open in turn
        self.records: list[Record] = []
        self.errors: list[str] = []
        self.notes: list[str] = []
        self.page: Any = None

    # ---- the thread --------------------------------------------------------------------------------
    def run(self) -> None:
        from playwright.sync_api import sync_playwright

        try:
            with sync_playwright() as pw:
                browser = launch_chromium(pw)
                try:
                    self._open(browser)
                    self.plan["go"].wait()
                    while time.monotonic() < self.plan["deadline"]:
                        self.step()
                        self.page.wait_for_timeout(int(1000 * self.rng.uniform(0, self.plan["think_s"])))
                    self._cancel_proposal()
                    self._collect_notes()
                finally:
                    browser.close()
        except Exception as exc:  # the client itself broke: an error of the run
            self.errors.append(f"client {self.n} stopped: {type(exc).__name__}: {str(exc)[:300]}")
        finally:
            self.plan["opened"][self.n].set()

    def _open(self, browser: Any) -> None:
        if self.n > 0:
            self.plan["opened"][self.n - 1].wait()
        try:
            self.page = open_page(browser, self.url, size=VIEWPORT)
            self.page.on("pageerror", lambda exc: self.errors.append(f"client {self.n} page error: {exc}"))
            self.page.on("console", self._console)
            self.page.evaluate(WATCH_NOTES)
        finally:
            self.plan["opened"][self.n].set()

    def _console(self, msg) -> None:
        if msg.type == "error":
            self.errors.append(f"client {self.n} console error: {msg.text[:300]}")

    # ---- reading the tab ---------------------------------------------------------------------------
    def _visible(self, text: str) -> bool:
        return self.page.get_by_text(text).first.is_visible()

    def _header(self) -> tuple[tuple[int, int], int] | None:
        """The open edge and its revision, from the pair panel's header (None: no pair open)."""
        loc = self.page.get_by_text(re.compile(r"Edge \d+→\d+ · ")).first
        if not loc.is_visible():
            return None
        m = REVISION.search(loc.inner_text())
        return None if m is None else ((int(m.group(1)), int(m.group(2))), int(m.group(3)))

    def _collect_notes(self) -> list[str]:
        new = self.page.evaluate("() => window.__notes.splice(0)")
        self.notes += new
        for text in new:
            if not any(text.startswith(b) for b in BENIGN):
                self.errors.append(f"client {self.n} notification: {' '.join(text.split())[:300]}")
        return new

    def _until(self, conds: dict, timeout: float) -> str | None:
        """The name of the first condition that holds, polling; None after timeout seconds."""
        deadline = time.monotonic() + timeout
        while True:
            for name, cond in conds.items():
                if cond():
                    return name
            if time.monotonic() > deadline:
                return None
            self.page.wait_for_timeout(POLL_MS)

    def _record(self, kind: str, t: float, outcome: str | None, note: str = "") -> None:
        seconds = time.perf_counter() - t if outcome == "ok" else None
        if outcome is None:
            outcome, note = "error", note or f"timed out after {TIMEOUT_S[kind]} s"
            self.errors.append(f"client {self.n} {kind}: {note}")
        self.records.append(Record(self.n, kind, time.monotonic() - self.plan["t0"], seconds, outcome, note))

    # ---- actions -----------------------------------------------------------------------------------
    def step(self) -> None:
        """One random action (select while no pair is open); a proposal is applied or cancelled at once, an undo
        sometimes redone at once."""
        close_notifications(self.page)
        self._collect_notes()
        if self._header() is None:
            self._do("select")
            return
        kinds = [k for k in WEIGHTS if k not in ("undo", "redo") or self._history_enabled(k)]
        w = np.array([WEIGHTS[k] for k in kinds])
        kind = kinds[int(self.rng.choice(len(kinds), p=w / w.sum()))]
        done = self._do(kind)
        if done == "ok" and kind in ("snap", "reregister"):
            self._do("apply" if self.rng.random() < P_APPLY else "cancel")
        elif done == "ok" and kind == "undo" and self.rng.random() < P_REDO:  # before another tab's edit clears it
            self._do("redo")

    def _do(self, kind: str) -> str | None:
        """Run one action; one that raises (a click that timed out) is a failed action. Its outcome."""
        n = len(self.records)
        try:
            getattr(self, kind)()
        except Exception as exc:
            self._record(kind, time.perf_counter(), None, f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}")
        return self.records[-1].outcome if len(self.records) > n else None

    def _history_enabled(self, what: str) -> bool:
        return self.page.get_by_role("button", name=what.capitalize(), exact=True).is_enabled()

    def select(self) -> None:
        """A random other edge from the queue dropdown, until its pair is shown and drawn."""
        header = self._header()
        current = None if header is None else header[0]
        for attempt in range(5):  # a repaint of the queue (another tab's edit) can close or reorder the list
            self.page.get_by_label("Edge", exact=True).click()
            labels = [x for x in self.page.get_by_role("option").all_inner_texts() if re.search(r"\d+→\d+", x)]
            labels = [x for x in labels if edge_of(x) != current]
            if not labels:
                continue
            label = labels[int(self.rng.integers(len(labels)))]
            a, b = edge_of(label)
            t = time.perf_counter()
            try:  # by its edge: its rank and scores may change under the click
                self.page.get_by_role("option", name=re.compile(rf"^\d+\. {a}→{b} ")).click(timeout=5_000)
            except Exception:  # playwright's TimeoutError: the list closed under the click
                if attempt == 4:
                    return self._record("select", t, None, f"no option {label!r} to click")
                continue
            shown = lambda edge=(a, b): (h := self._header()) is not None and h[0] == edge  # noqa: E731
            got = self._until({"ok": shown}, TIMEOUT_S["select"])
            if got:
                next_frame(self.page)
            return self._record("select", t, got)
        return None

    def snap(self) -> None:
        """Nudge one snap field of the open edge until FACT's score of it is shown as the proposal."""
        rev = self._header()[1]
        label, size = NUDGES[int(self.rng.integers(len(NUDGES)))]
        value = float(self.page.get_by_label(label).input_value()) + float(self.rng.uniform(-size, size))
        t = fill_numbers(self.page, {label: value})
        self._proposal("snap", t, rev)

    def reregister(self) -> None:
        rev = self._header()[1]
        t = time.perf_counter()
        self.page.get_by_role("button", name="Re-register").click()
        self._proposal("reregister", t, rev)

    def _proposal(self, kind: str, t: float, rev: int) -> None:
        """Wait for the proposal; another tab changing the edge meanwhile drops it (a conflict)."""
        got = self._until({"ok": lambda: self._visible(f"Proposal: {kind}"),
                           "conflict": lambda: self._changed(rev)}, TIMEOUT_S[kind])  # fmt: skip
        self._record(kind, t, got)

    def _changed(self, rev: int) -> bool:
        """The open edge has a newer revision than rev, and no proposal is shown."""
        h = self._header()
        return h is not None and h[1] != rev and self._visible("No proposal")

    def _press(self, button: Any) -> bool:
        """Click a button; False when it is (or turns) disabled (another tab's change dropped the proposal, or
        took the last step of the history)."""
        try:
            button.click(timeout=5_000)  # playwright waits for an enabled button
            return True
        except Exception:
            if button.is_enabled():
                raise
            return False

    def apply(self) -> None:
        """Apply (or 'Apply anyway') until the tab shows the edge's new revision; it must be this tab's entry."""
        (edge, rev) = self._header()
        seq = self.journal.last_seq()
        t = time.perf_counter()
        if not self._press(self.page.get_by_role("button", name=re.compile(r"^Apply( anyway)?$"))):
            return self._record("apply", t, "conflict", "proposal dropped")
        got = self._until({"done": lambda: self._changed(rev)}, TIMEOUT_S["apply"])
        if got is None:
            return self._record("apply", t, None)
        # the journal entry is written before the state changes, so before the tab can show it
        mine = self.journal.find(self.cid, ("snap", "reregister"), seq)
        if mine is not None and [tuple(e) for e in mine["edges"]] != [edge]:
            return self._record("apply", t, None, f"journal entry {mine['seq']} names {mine['edges']}, not {edge}")
        return self._record("apply", t, "ok" if mine is not None else "conflict")

    def cancel(self) -> None:
        t = time.perf_counter()
        if not self._press(self.page.get_by_role("button", name="Cancel")):
            return self._record("cancel", t, "conflict", "proposal dropped")
        return self._record("cancel", t, self._until({"ok": lambda: self._visible("No proposal")}, TIMEOUT_S["cancel"]))

    def undo(self) -> None:
        self._history("undo")

    def redo(self) -> None:
        self._history("redo")

    def _history(self, what: str) -> None:
        """Undo or Redo by button, until this tab's entry is in the journal and the next frame is drawn."""
        seq = self.journal.last_seq()
        t = time.perf_counter()
        if not self._press(self.page.get_by_role("button", name=what.capitalize(), exact=True)):
            return self._record(what, t, "noop", "disabled by another tab's step")
        got = self._until({"ok": lambda: self.journal.find(self.cid, (what,), seq) is not None,
                           "noop": lambda: any(n.startswith(f"Nothing to {what}") for n in self._collect_notes())},
                          TIMEOUT_S[what])  # fmt: skip
        if got == "ok":
            next_frame(self.page)
        self._record(what, t, got)

    def _cancel_proposal(self) -> None:
        cancel = self.page.get_by_role("button", name="Cancel")
        if self._header() is not None and cancel.is_enabled():
            self.cancel()
