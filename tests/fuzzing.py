"""Mutations of valid files and the property every parser keeps under them (tests/test_parsers_fuzz.py)."""

from __future__ import annotations

import copy
import json
import os
import re
import signal
import tempfile
import tracemalloc
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import yaml
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from fact.errors import FactError

# FUZZ_SCALE=20 runs twenty times the examples, drawn afresh each run (the default suite: the same few, quickly).
SCALE = int(os.environ.get("FUZZ_SCALE", "1"))
FUZZ = settings(max_examples=60 * SCALE, deadline=None, database=None, derandomize=SCALE == 1,
                suppress_health_check=list(HealthCheck))  # fmt: skip
LIMIT_S = 10  # one parse longer than this is a hang
PEAK_BYTES = 64 << 20  # what one parse of these small files may allocate at most

# ---------------------------------------------------------------- mutations

NUMBERS = [b"nan", b"-nan", b"inf", b"-inf", b"1e309", b"-1", b"0", b"1e300", b"99999999999999999999", b"4294967295",
           b"2147483648", b"0.5", b""]  # fmt: skip
JUNK = [*NUMBERS, b"x", b"\xff\xfe", b"\x00", b"#", b" ", b"\n", b"\r", b",", b"[", b"{", b'"', b":", b"- ", b"&a ",
        b"*a", b"!!python/object:os.system", b"\x1c", b"ply", b"DATA ", b"end_header\n"]  # fmt: skip
NUMBER = re.compile(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?")


@st.composite
def mutated(draw, base: bytes) -> bytes:
    """``base`` after one to four cuts, byte flips, insertions, deletions, replaced numbers or junk lines."""
    data = bytearray(base)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["cut", "flip", "insert", "delete", "number", "number", "line"]))
        at = draw(st.integers(0, len(data)))
        if kind == "cut":
            del data[at:]
        elif kind == "flip" and at < len(data):
            data[at] ^= draw(st.integers(1, 255))
        elif kind == "insert":
            data[at:at] = draw(st.sampled_from(JUNK) | st.binary(min_size=1, max_size=8))
        elif kind == "delete":
            del data[at : at + draw(st.integers(1, 16))]
        elif kind == "number" and (found := list(NUMBER.finditer(data))):
            m = draw(st.sampled_from(found))
            data[m.start() : m.end()] = draw(st.sampled_from(NUMBERS))
        elif kind == "line":
            starts = [0, *(m.end() for m in re.finditer(rb"\n", data))]
            k = draw(st.sampled_from(starts))
            data[k:k] = b" ".join(draw(st.lists(st.sampled_from(JUNK), min_size=1, max_size=6))) + b"\n"
    return bytes(data)


VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
    max_leaves=6,
)


def _places(doc, at=()) -> list[tuple]:
    """Paths (key and index tuples) of every value inside a JSON-like document."""
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    return [p for k, v in items for p in [(*at, k), *_places(v, (*at, k))]]


@st.composite
def edited(draw, doc):
    """A deep copy of ``doc`` with one to three values replaced by junk, deleted or duplicated."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        if not (places := _places(doc)):
            return draw(VALUES)
        *head, key = draw(st.sampled_from(places))
        parent = doc
        for k in head:
            parent = parent[k]
        kind = draw(st.sampled_from(["replace", "replace", "delete", "duplicate"]))
        if kind == "replace":
            parent[key] = draw(VALUES)
        elif kind == "delete":
            del parent[key]
        elif isinstance(parent, list):
            parent.insert(key, copy.deepcopy(parent[key]))
        else:
            parent[key] = [parent[key], parent[key]]
    return doc


def as_json(doc) -> bytes:
    return json.dumps(doc).encode()


def as_yaml(doc) -> bytes:
    return yaml.safe_dump(doc).encode()


def variants(base: bytes, doc=None, dump=as_json):
    """Byte mutations of ``base``, junk bytes and, for a JSON or YAML ``doc``, documents with values edited."""
    s = mutated(base) | st.binary(max_size=300)
    return s if doc is None else s | edited(doc).map(dump)


# ---------------------------------------------------------------- the property


class Hang(BaseException):
    """Raised by the time limit; a BaseException so that no parser's ``except Exception`` hides it."""


@contextmanager
def time_limit(seconds: int):
    def hang(signum, frame):
        raise Hang(f"no answer in {seconds} s")

    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def outcome(read, names: Path | None, check=None, peak: int | None = PEAK_BYTES, expected: type = FactError):
    """``read()``'s result, checked by ``check``; None after a FactError of one line that names ``names`` (or
    another ``expected`` error). ``peak``: the most it may allocate (numpy and Python; None: unchecked)."""
    if peak is not None:
        tracemalloc.start()
    try:
        with time_limit(LIMIT_S), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                result = read()
                if check is not None:
                    check(result)  # inside: it may read what is read lazily
            except expected as exc:
                msg = str(exc)
                assert "\n" not in msg and str(names or "") in msg, msg
                return None
        return result
    finally:
        if peak is not None:
            used = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            assert used < peak, f"{used / 2**20:.0f} MiB allocated"


def write_file(folder: str, name: str, data: bytes) -> Path:
    path = Path(folder) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def fuzz_file(name: str, data: bytes, read, check=None, peak: int | None = PEAK_BYTES):
    """The property for ``read(path)`` of one file holding ``data``."""
    with tempfile.TemporaryDirectory() as d:
        path = write_file(d, name, data)
        return outcome(lambda: read(path), path, check, peak)


def finite(*arrays) -> None:
    for a in arrays:
        assert np.all(np.isfinite(np.asarray(a, np.float64))), a


def poses_ok(poses: np.ndarray) -> None:
    """(N, 4, 4) finite poses, N > 0."""
    poses = np.asarray(poses)
    assert poses.ndim == 3 and poses.shape[1:] == (4, 4) and len(poses)
    finite(poses)
