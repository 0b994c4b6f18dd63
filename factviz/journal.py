"""SCENE/corrections.jsonl: every review action, appended and flushed at once, replayed on reopening.

One JSON object per line::

    {"seq": 3, "time": "2026-12-15T16:02:11.5+00:00", "action": "snap", "edges": [[41, 42]],
     "T_before": [[...4x4...]], "T_after": [[...]], "scores_before": [[p0..p4]], "scores_after": [[...]],
     "client": "tab-1", "note": ""}

``action`` is one of ``snap``, ``reregister``, ``repair``, ``accept``, ``reject``, ``fix_flagged``,
``undo``, ``redo``; ``edges`` lists the edges the action touched (several for ``fix_flagged``), and the
per-edge lists run parallel to it. Undo and redo name the entry they take back or re-apply (``reverts``) and
its edges.
A line cut short by a crash (the last one only) is moved aside to ``corrections.jsonl.torn`` with a
warning when the journal is opened; any other unreadable line is an error naming the file and line, so
nothing is replayed wrongly.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from fact.errors import FactError, FactWarning
from fact.geometry import N_CLASSES

JOURNAL_NAME = "corrections.jsonl"
ACTIONS = ("snap", "reregister", "repair", "accept", "reject", "fix_flagged", "undo", "redo")


@dataclass
class Entry:
    """One journal line."""

    seq: int
    action: str
    edges: list[tuple[int, int]] = field(default_factory=list)
    T_before: list[list[list[float]] | None] = field(default_factory=list)
    T_after: list[list[list[float]] | None] = field(default_factory=list)
    scores_before: list[list[float] | None] = field(default_factory=list)
    scores_after: list[list[float] | None] = field(default_factory=list)
    time: str = ""
    client: str = ""
    note: str = ""
    # per edge (parallel to edges, or empty): the weak axis (target frame) whose translation a repair took from the
    # motion model; the graph then has no information from the edge along it
    weak_axes: list[list[float] | None] = field(default_factory=list)
    reverts: int = 0  # an undo or redo: the seq of the entry whose change it takes back or re-applies
    # per edge (parallel to edges, or empty): why FACT cannot judge the applied measurement (insufficient overlap)
    unscorable: list[str] = field(default_factory=list)

    def to_json(self) -> str:
        return json.dumps(asdict(self), separators=(",", ":"))

    @property
    def edges_text(self) -> str:
        """Its edges for a person: "3-4, 7-8, 9-10 and 2 more"."""
        more = f" and {len(self.edges) - 3} more" if len(self.edges) > 3 else ""
        return ", ".join(f"{a}-{b}" for a, b in self.edges[:3]) + more


def matrix(T: np.ndarray | None) -> list[list[float]] | None:
    """A 4x4 pose as nested lists (full float precision through JSON)."""
    return None if T is None else np.asarray(T, dtype=np.float64).tolist()


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


class Journal:
    """Append-only log of one scene's review; each append is flushed and fsynced before it returns."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def read(self) -> list[Entry]:
        """All complete entries, in order; a cut last line is moved aside first."""
        if not self.path.is_file():
            return []
        data = self.path.read_bytes()
        lines = data.split(b"\n")
        entries, offset = [], 0
        for n, line in enumerate(lines, 1):
            last = n == len(lines) or (n == len(lines) - 1 and not lines[-1])
            if line.strip():
                try:
                    entries.append(_entry(json.loads(line)))
                except (ValueError, TypeError, UnicodeDecodeError, RecursionError) as exc:
                    if not last:
                        raise FactError(f"unreadable journal entry: {exc}", self.path, n) from None
                    self._set_aside(data, offset, n, exc)
                    break
            offset += len(line) + 1
        return entries

    def _set_aside(self, data: bytes, offset: int, n: int, exc: Exception) -> None:
        torn = self.path.with_name(self.path.name + ".torn")
        with open(torn, "ab") as f:
            f.write(data[offset:].rstrip(b"\n") + b"\n")
        with open(self.path, "r+b") as f:
            f.truncate(offset)
            f.flush()
            os.fsync(f.fileno())
        warnings.warn(f"{self.path}:{n}: a line cut short ({exc}) was moved to {torn.name}", FactWarning, stacklevel=3)

    def append(self, entry: Entry) -> None:
        """Write one entry; it is on disk when this returns."""
        if not entry.time:
            entry.time = now()
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(entry.to_json() + "\n")
            f.flush()
            os.fsync(f.fileno())


def _entry(d: dict) -> Entry:
    if not isinstance(d, dict) or d.get("action") not in ACTIONS:
        raise ValueError(f"unknown action {d.get('action') if isinstance(d, dict) else d!r}")
    d["edges"] = [tuple(e) for e in d.get("edges", [])]
    entry = Entry(**d)
    _check(entry)
    return entry


PER_EDGE = {"T_before": (4, 4), "T_after": (4, 4), "scores_before": (N_CLASSES,), "scores_after": (N_CLASSES,),
            "weak_axes": (3,)}  # fmt: skip


def _check(en: Entry) -> None:
    """ValueError unless the entry holds what the replay takes: integers, strings, finite arrays per edge."""
    if not (_integer(en.seq) and _integer(en.reverts)):
        raise ValueError("seq and reverts must be integers")
    if not all(isinstance(x, str) for x in (en.time, en.client, en.note)):
        raise ValueError("time, client and note must be strings")
    if not all(len(e) == 2 and all(_integer(i) for i in e) for e in en.edges):
        raise ValueError("edges must be [target, source] pairs of scan indices")
    for name, shape in PER_EDGE.items():
        v = getattr(en, name)
        parallel = isinstance(v, list) and len(v) in (0, len(en.edges))
        if not parallel or any(x is not None and not finite(x, shape) for x in v):
            raise ValueError(f"{name} must be empty or hold a {'x'.join(map(str, shape))} array of finite numbers "
                             "(or null) per edge")  # fmt: skip
    u = en.unscorable
    if not (isinstance(u, list) and len(u) in (0, len(en.edges)) and all(isinstance(x, str) for x in u)):
        raise ValueError("unscorable must be empty or hold a string per edge")


def _integer(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def finite(value, shape: tuple[int, ...]) -> bool:
    """Whether a JSON value is an array of finite numbers of this shape."""
    try:
        a = np.asarray(value)
    except ValueError:  # ragged
        return False
    return a.shape == shape and a.dtype.kind in "iuf" and bool(np.isfinite(a).all())
