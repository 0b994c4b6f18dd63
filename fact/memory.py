"""Peak memory of this process and its worker processes together, sampled in the background (Linux /proc).

Each process counts its proportional set size (Pss: pages shared with the forked parent are split between
them, so the sum is the memory the machine really gives the job); where smaps_rollup is unreadable its
resident set size.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def _children(pid: int) -> list[int]:
    """Direct children of pid (every thread's children file; empty where /proc cannot tell)."""
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except (OSError, ValueError):
            pass
    return out


def process_memory(pid: int) -> int:
    """Bytes of one process: Pss, else RSS, else 0 (it has gone)."""
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * _PAGE
    except (OSError, ValueError, IndexError):
        return 0


def tree_memory(pid: int | None = None) -> int:
    """Bytes of a process and all its descendants now."""
    todo, seen, total = [pid or os.getpid()], set(), 0
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        total += process_memory(p)
        todo += _children(p)
    return total


class PeakMemory:
    """``with PeakMemory() as m: ...``; then m.peak_bytes, the largest tree_memory seen (every ``every_s``)."""

    def __init__(self, every_s: float = 0.25):
        self.every_s = every_s
        self.peak_bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="peak-memory", daemon=True)

    def _run(self) -> None:
        while True:
            self.peak_bytes = max(self.peak_bytes, tree_memory())
            if self._stop.wait(self.every_s):
                return

    def __enter__(self) -> PeakMemory:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.peak_bytes = max(self.peak_bytes, tree_memory())

    @property
    def peak_gb(self) -> float:
        return self.peak_bytes / 2**30
