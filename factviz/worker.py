"""A one-job-at-a-time worker whose waiting job is replaced by a newer one (the pair panel's re-scoring)."""

from __future__ import annotations

import threading
from collections.abc import Callable

Spawn = Callable[..., threading.Thread]  # ViewerApp.spawn: runs fn in a thread, reporting its errors to the client


class LatestWorker:
    """Runs jobs one at a time in its own thread; a job submitted while another waits replaces the waiting one."""

    def __init__(self, spawn: Spawn, client=None, name: str = "factviz-worker"):
        self.spawn, self.client, self.name = spawn, client, name
        self._cond = threading.Condition()
        self._next: Callable[[], None] | None = None
        self._thread: threading.Thread | None = None

    def submit(self, fn: Callable[[], None]) -> None:
        with self._cond:
            self._next = fn
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name=self.name, daemon=True)
                self._thread.start()
            self._cond.notify()

    def _loop(self) -> None:
        while True:
            with self._cond:
                while self._next is None:
                    self._cond.wait()
                fn, self._next = self._next, None
            self.spawn(fn, name=self.name, client=self.client).join()
