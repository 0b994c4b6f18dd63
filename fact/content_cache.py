"""A small least-recently-used cache keyed by array contents: a scan's work that no estimate changes (its HPR
from its own sensor, its registration-ready cloud) done once and reused by every edge that shares the scan."""

from __future__ import annotations

import hashlib
import os
import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np

V = TypeVar("V")
_caches: weakref.WeakSet[ContentCache] = weakref.WeakSet()


def content_key(*parts) -> bytes:
    """A digest of arrays (their bytes, dtype and shape) and other values (their repr)."""
    h = hashlib.blake2b(digest_size=16)
    for p in parts:
        if isinstance(p, np.ndarray):
            a = np.ascontiguousarray(p)
            h.update(repr((a.dtype.str, a.shape)).encode())
            h.update(a.tobytes())
        else:
            h.update(repr(p).encode())
        h.update(b"|")
    return h.digest()


class ContentCache(Generic[V]):
    """``cache.get(key, compute)``: the value stored under key, else compute() stored (the oldest dropped past
    ``size``). Thread-safe; compute runs outside the lock (two threads may both compute a missing key)."""

    def __init__(self, size: int):
        self.size = size
        self.misses = 0
        self._items: OrderedDict[bytes, V] = OrderedDict()
        self._lock = threading.Lock()
        _caches.add(self)

    def get(self, key: bytes, compute: Callable[[], V]) -> V:
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
            self.misses += 1
        value = compute()
        with self._lock:
            self._items[key] = value
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


def _after_fork() -> None:
    # fact.predict forks feature workers from the viewer, where another thread may hold a lock at that moment
    for cache in list(_caches):
        cache._lock = threading.Lock()


os.register_at_fork(after_in_child=_after_fork)
