"""One server per scene: an advisory lock in the scene folder, held for the server's life.

``SCENE/.factviz.lock`` carries a POSIX record lock (lockf) while a server has the scene open. The operating
system releases it when the process ends, a crash or ``kill -9`` included, so a lock is never stale; and unlike
flock it is not inherited by forked children (the feature workers), which could outlive the server by a moment.
POSIX locks belong to a process, so a second open of the scene within one process is refused by ``_HELD``. The
file's content (pid, address, start time) only says who holds it. A second server is refused in one line.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path

from fact.errors import FactError

LOCK_NAME = ".factviz.lock"
_HELD: set[Path] = set()  # the scenes this process holds


class SceneLock:
    """The scene's lock, taken on construction (FactError when another process holds it)."""

    def __init__(self, root: str | Path, url: str = ""):
        self.path = (Path(root) / LOCK_NAME).resolve()
        if self.path in _HELD:  # checked before opening: closing a second descriptor would drop the held lock
            raise FactError(f"the scene is already open in this process (pid {os.getpid()})", self.path.parent)
        self._file = open(self.path, "a+")  # noqa: SIM115 (held open: the lock lives as long as the file)
        try:
            fcntl.lockf(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # EAGAIN or EACCES: another process holds it
            self._file.seek(0)
            holder = _holder(self._file.read())
            self._file.close()
            raise FactError(f"the scene is already open in another factviz ({holder}); use that one, or stop it "
                            "first", self.path.parent) from None  # fmt: skip
        _HELD.add(self.path)
        self.describe(url)

    def describe(self, url: str) -> None:
        """Write who holds the lock (read by a refused second server)."""
        self._file.seek(0)
        self._file.truncate()
        self._file.write(json.dumps({"pid": os.getpid(), "url": url, "since": time.strftime("%Y-%m-%d %H:%M:%S")}))
        self._file.flush()

    def release(self) -> None:
        if not self._file.closed:
            fcntl.lockf(self._file, fcntl.LOCK_UN)
            self._file.close()
            _HELD.discard(self.path)


def _holder(text: str) -> str:
    try:
        d = json.loads(text)
        return f"pid {d['pid']}" + (f", {d['url']}" if d.get("url") else "") + f", since {d['since']}"
    except (ValueError, KeyError, TypeError):
        return "holder unknown"
