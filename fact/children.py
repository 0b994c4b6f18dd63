"""Worker processes that never outlive their parent: the initializer of every process pool of the project."""

from __future__ import annotations

import os
import signal


def die_with_parent(parent_pid: int) -> None:
    """In a worker process: SIGTERM when the parent ends, however it ends (kill -9 included), so that no worker
    outlives a stopped server or command (Linux; elsewhere the pool's own shutdown only). Ctrl-C is the
    parent's to handle: the worker ignores SIGINT, and takes SIGTERM plainly (not as a handler it was forked with).
    ``parent_pid``: the parent's pid (``initargs=(os.getpid(),)``), to catch a parent that ended before."""
    import ctypes

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return
    pr_set_pdeathsig = 1
    if hasattr(libc, "prctl") and libc.prctl(pr_set_pdeathsig, signal.SIGTERM) == 0 and os.getppid() != parent_pid:
        os._exit(0)  # the parent ended before the request took hold
