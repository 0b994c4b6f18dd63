"""PLY and PCD point clouds (own numpy code, exact round trips) and the by-extension dispatcher.

PLY: ascii, binary_little_endian and binary_big_endian; the vertex element's x, y, z (float or
double), optional intensity, uchar red/green/blue and a per-point time; other properties and elements are skipped.
PCD: DATA ascii, binary and binary_compressed (PCL's LZF); FIELDS x y z [intensity] [rgb] [time], others skipped.
The time is the first of fact.io.point_times.TIME_FIELDS (time, t, timestamp, offset_time); read_scan converts it.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fact.errors import FactError
from fact.io.lzf import lzf_decompress
from fact.io.point_times import point_times, time_field
from fact.io.pointbin import check_points, read_bin, read_nuscenes_bin, write_bin, write_nuscenes_bin
from fact.io.scene import Scan, ScanFiles

PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_PLY_NAMES = {dt: name for name, dt in PLY_TYPES.items() if not name[-1].isdigit()}  # "f4" -> "float" ...
INTENSITY_NAMES = ("intensity", "scalar_intensity", "reflectance", "remission")
_ASCII_FMT = {"f": "%.9g", "d": "%.17g"}  # enough digits for exact float32 / float64 round trips


@dataclass
class Cloud:
    """Points with optional per-point intensity, colours and times, as stored in a file."""

    points: np.ndarray  # (N,3) float32 or float64
    intensity: np.ndarray | None = None  # (N,) float32
    colors: np.ndarray | None = None  # (N,3) uint8
    times: np.ndarray | None = None  # (N,) the time field as stored (its own dtype; fact.io.point_times)
    time_field: str | None = None  # its name


# ---------------------------------------------------------------- shared parsing helpers


def _header(data: bytes, path: Path, is_last: Callable[[str], bool]) -> tuple[list[str], int]:
    """Header lines up to and including the one ``is_last`` accepts, and the byte offset after it."""
    lines, pos = [], 0
    while len(lines) < 10_000:
        nl = data.find(b"\n", pos)
        if nl < 0:
            break
        lines.append(data[pos:nl].decode("ascii", errors="replace").strip())
        pos = nl + 1
        if is_last(lines[-1]):
            return lines, pos
    raise FactError("header is not terminated", path)


def _int(token: str, path: Path, line: int | None, least: int = 0) -> int:
    """A header's count or size: an integer of at least ``least``."""
    try:
        value = int(token)
    except ValueError:
        raise FactError(f"expected an integer, found {token!r}", path, line) from None
    if value < least:
        raise FactError(f"expected an integer of at least {least}, found {value}", path, line)
    return value


def _ascii_rows(
    data: bytes, offset: int, first_line: int, n_rows: int, n_cols: int, path: Path, skip: int = 0
) -> np.ndarray:
    """Parse ``n_rows`` non-empty text lines (after ``skip`` of them) of ``n_cols`` numbers each, as float64."""
    rows = []
    for k, text in enumerate(data[offset:].decode("ascii", errors="replace").splitlines()):
        if len(rows) == n_rows + skip:
            break
        if text.strip():
            rows.append((first_line + k, text))
    rows = rows[skip:]
    if len(rows) < n_rows:
        raise FactError(f"expected {n_rows} data lines, found {len(rows)}", path)
    for line, text in rows:
        if len(text.split()) != n_cols:
            raise FactError(f"expected {n_cols} values, found {len(text.split())}", path, line)
    try:
        return np.array(" ".join(t for _, t in rows).split(), dtype=np.float64).reshape(n_rows, n_cols)
    except ValueError:
        for line, text in rows:
            try:
                [float(v) for v in text.split()]
            except ValueError:
                raise FactError("values must be numbers", path, line) from None
        raise FactError("values must be numbers", path) from None


def _binary_rows(data: bytes, offset: int, dtype: np.dtype, n_rows: int, path: Path) -> np.ndarray:
    need = n_rows * dtype.itemsize
    if len(data) - offset < need:
        raise FactError(f"truncated: {need} bytes of point data expected, {len(data) - offset} found", path)
    return np.frombuffer(data, dtype=dtype, count=n_rows, offset=offset)


def _cloud(fields: dict[str, np.ndarray], path: Path, color_names: tuple[str, ...]) -> Cloud:
    """Pick x, y, z, intensity, colours and the time out of named columns (names lower-case)."""
    missing = [c for c in "xyz" if c not in fields]
    if missing:
        raise FactError(f"no {', '.join(missing)} field (need x, y, z)", path)
    xyz = [fields[c] for c in "xyz"]
    dtype = np.float64 if all(a.dtype == np.float64 for a in xyz) else np.float32
    points = np.stack([a.astype(dtype) for a in xyz], axis=1)
    check_points(points, path)
    name = next((n for n in INTENSITY_NAMES if n in fields), None)
    intensity = None if name is None else np.ascontiguousarray(fields[name], dtype=np.float32)
    colors = None
    if len(color_names) == 3 and all(fields.get(n, np.empty(0)).dtype == np.uint8 for n in color_names):
        colors = np.stack([fields[n] for n in color_names], axis=1).astype(np.uint8)
    elif len(color_names) == 1 and color_names[0] in fields:
        packed = fields[color_names[0]]
        packed = packed.astype(np.float32).view(np.uint32) if packed.dtype.kind == "f" else packed.astype(np.uint32)
        colors = np.stack([(packed >> s) & 255 for s in (16, 8, 0)], axis=1).astype(np.uint8)
    tname = time_field(fields)
    times = None if tname is None else np.ascontiguousarray(fields[tname])
    return Cloud(points, intensity, colors, times, tname)


def _columns(
    points: np.ndarray, intensity: np.ndarray | None, path, fields: dict[str, np.ndarray] | None = None
) -> list[tuple[str, np.dtype, np.ndarray]]:
    """(name, dtype, values) of x, y, z, intensity and the extra ``fields`` (their own dtype); float64 points stay
    float64."""
    points = np.asarray(points)
    check_points(points, path)
    pdt = np.dtype("f8") if points.dtype == np.float64 else np.dtype("f4")
    cols = [(c, pdt, points[:, k]) for k, c in enumerate("xyz")]
    if intensity is not None:
        if len(intensity) != len(points):
            raise ValueError(f"{len(intensity)} intensities for {len(points)} points")
        cols.append(("intensity", np.dtype("f4"), np.asarray(intensity)))
    for name, values in (fields or {}).items():
        values = np.asarray(values)
        if values.shape != (len(points),) or values.dtype.kind not in "iuf":
            raise ValueError(f"field {name!r} must be ({len(points)},) numbers, got {values.shape} {values.dtype}")
        cols.append((name, np.dtype(values.dtype.str[1:]), values))
    return cols


def _check_colors(colors: np.ndarray, n: int) -> np.ndarray:
    colors = np.asarray(colors)
    if colors.shape != (n, 3):
        raise ValueError(f"colors must be ({n}, 3), got {colors.shape}")
    return colors.astype(np.uint8)


def _write_body(fh, cols: list[tuple[str, np.dtype, np.ndarray]], binary: bool, byteorder: str = "<") -> None:
    if binary:
        rec = np.empty(len(cols[0][2]), dtype=[(n, dt.newbyteorder(byteorder)) for n, dt, _ in cols])
        for n, _, v in cols:
            rec[n] = v
        fh.write(rec.tobytes())
    else:
        table = np.stack([v.astype(np.float64) for _, _, v in cols], axis=1)
        np.savetxt(fh, table, fmt=[_ASCII_FMT.get(dt.char, "%d") for _, dt, _ in cols])


# ---------------------------------------------------------------- PLY


def read_ply(path: str | Path) -> Cloud:
    """Read the vertex element of a PLY file (ascii or binary)."""
    path = Path(path)
    data = path.read_bytes()
    lines, offset = _header(data, path, lambda s: s == "end_header")
    if lines[0] != "ply":
        raise FactError("not a PLY file (first line is not 'ply')", path, 1)
    fmt, elements = None, []  # elements: (name, count, [(prop, dtype or None for lists)])
    for n, line in enumerate(lines[1:-1], start=2):
        f = line.split()
        if not f or f[0] in ("comment", "obj_info"):
            continue
        if f[0] == "format" and len(f) >= 2:
            if f[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise FactError(f"unsupported PLY format {f[1]!r}", path, n)
            fmt = f[1]
        elif f[0] == "element" and len(f) == 3:
            elements.append((f[1], _int(f[2], path, n), []))
        elif f[0] == "property" and elements and len(f) == 5 and f[1] == "list":
            elements[-1][2].append((f[4], None))
        elif f[0] == "property" and elements and len(f) == 3:
            if f[1] not in PLY_TYPES:
                raise FactError(f"unknown PLY property type {f[1]!r}", path, n)
            elements[-1][2].append((f[2].lower(), np.dtype(PLY_TYPES[f[1]])))
        else:
            raise FactError(f"malformed PLY header line {line!r}", path, n)
    if fmt is None:
        raise FactError("PLY header has no format line", path)
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise FactError("PLY file has no vertex element", path)
    before, (_, count, props) = elements[: names.index("vertex")], elements[names.index("vertex")]
    if any(dt is None for _, dt in props):
        raise FactError("list properties in the PLY vertex element are not supported", path)
    if len({name for name, _ in props}) < len(props):
        raise FactError("the PLY vertex element names a property twice", path)
    if fmt == "ascii":
        skip = sum(c for _, c, _ in before)
        table = _ascii_rows(data, offset, len(lines) + 1, count, len(props), path, skip)
        fields = {name: table[:, k].astype(dt) for k, (name, dt) in enumerate(props)}
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        for name, c, eprops in before:
            if any(dt is None for _, dt in eprops):
                raise FactError(f"binary PLY element {name!r} with list properties before the vertices", path)
            offset += c * sum(dt.itemsize for _, dt in eprops)
        dtype = np.dtype([(name, dt.newbyteorder(order)) for name, dt in props])
        rec = _binary_rows(data, offset, dtype, count, path)
        fields = {name: rec[name].astype(dt) for name, dt in props}
    return _cloud(fields, path, ("red", "green", "blue"))


def write_ply(
    path: str | Path,
    points: np.ndarray,
    intensity: np.ndarray | None = None,
    colors: np.ndarray | None = None,
    *,
    binary: bool = True,
    fields: dict[str, np.ndarray] | None = None,
) -> None:
    """Write a PLY vertex cloud (binary little endian or ascii); float64 points are written as double; ``fields``:
    extra per-point properties by name (e.g. a time), in their own dtype."""
    cols = _columns(points, intensity, path, fields)
    if colors is not None:
        c = _check_colors(colors, len(points))
        cols += [(n, np.dtype("u1"), c[:, k]) for k, n in enumerate(("red", "green", "blue"))]
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0", f"element vertex {len(points)}"]
    if bad := [f"{n} ({dt})" for n, dt, _ in cols if dt.str[1:] not in _PLY_NAMES]:
        raise ValueError(f"PLY has no type for {', '.join(bad)}")
    header += [f"property {_PLY_NAMES[dt.str[1:]]} {n}" for n, dt, _ in cols] + ["end_header"]
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        _write_body(fh, cols, binary)


# ---------------------------------------------------------------- PCD

_PCD_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")


def read_pcd(path: str | Path) -> Cloud:
    """Read a PCD file with DATA ascii or binary."""
    path = Path(path)
    data = path.read_bytes()
    lines, offset = _header(data, path, lambda s: s.upper().startswith("DATA"))
    head: dict[str, tuple[list[str], int]] = {}
    for n, line in enumerate(lines, start=1):
        f = line.split()
        if not f or f[0].startswith("#"):
            continue
        if f[0].upper() not in _PCD_KEYS:
            raise FactError(f"unknown PCD header entry {f[0]!r}", path, n)
        head[f[0].upper()] = (f[1:], n)
    if "FIELDS" not in head:
        raise FactError("PCD header has no FIELDS line", path)
    names = [s.lower() for s in head["FIELDS"][0]]
    k = len(names)
    sizes = [_int(s, path, head["SIZE"][1]) for s in head["SIZE"][0]] if "SIZE" in head else [4] * k
    types = [s.upper() for s in head["TYPE"][0]] if "TYPE" in head else ["F"] * k
    counts = [_int(s, path, head["COUNT"][1], 1) for s in head["COUNT"][0]] if "COUNT" in head else [1] * k
    for key, vals in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(vals) != k:
            raise FactError(f"{key} has {len(vals)} entries for {k} FIELDS", path, head[key][1])
    dtypes = []
    for t, s in zip(types, sizes, strict=True):
        if t not in ("F", "I", "U") or s not in (1, 2, 4, 8) or (t == "F" and s not in (4, 8)):
            raise FactError(f"unsupported PCD field type {t}{s}", path, head["TYPE"][1] if "TYPE" in head else None)
        dtypes.append(np.dtype({"F": "f", "I": "i", "U": "u"}[t] + str(s)))
    if "POINTS" in head:
        n_points = _int(head["POINTS"][0][0], path, head["POINTS"][1]) if head["POINTS"][0] else 0
    else:
        w, h = head.get("WIDTH", (["0"], None)), head.get("HEIGHT", (["1"], None))
        n_points = _int((w[0] or [""])[0], path, w[1]) * _int((h[0] or [""])[0], path, h[1])
    record = sum(dt.itemsize * c for dt, c in zip(dtypes, counts, strict=True))
    mode = (head["DATA"][0] or [""])[0].lower()
    if mode == "binary" and n_points * record > len(data) - offset:  # before a record type of any declared count
        raise FactError(f"truncated: {n_points * record} bytes of point data expected, {len(data) - offset} found",
                        path)  # fmt: skip
    if mode == "ascii":
        table = _ascii_rows(data, offset, len(lines) + 1, n_points, sum(counts), path)
        starts = np.cumsum([0, *counts])
        fields = {nm: table[:, starts[i]].astype(dt) for i, (nm, dt) in enumerate(zip(names, dtypes, strict=True))}
        for nm in {"rgb", "rgba"} & fields.keys():  # PCL writes a float rgb as its packed integer in ascii
            if len(table) and np.abs(table[:, starts[names.index(nm)]]).max() >= 1:
                fields[nm] = table[:, starts[names.index(nm)]].astype(np.uint32)
    elif mode == "binary":
        dtype = np.dtype(
            [(f"f{i}", dt.newbyteorder("<"), (c,)) for i, (dt, c) in enumerate(zip(dtypes, counts, strict=True))]
        )
        rec = _binary_rows(data, offset, dtype, n_points, path)
        fields = {nm: rec[f"f{i}"][:, 0].astype(dtypes[i]) for i, nm in enumerate(names)}
    elif mode == "binary_compressed":
        fields = _compressed_columns(data, offset, names, dtypes, counts, n_points, path)
    else:
        raise FactError(f"unknown PCD DATA mode {mode!r} (expected ascii, binary or binary_compressed)", path,
                        len(lines))  # fmt: skip
    return _cloud(fields, path, ("rgb",) if "rgb" in fields else ("rgba",))


def _compressed_columns(data: bytes, offset: int, names, dtypes, counts, n_points: int, path: Path) -> dict:
    """PCL's binary_compressed body: two uint32 sizes, then LZF data that decodes to one column per field."""
    if len(data) < offset + 8:
        raise FactError("binary_compressed data is truncated (no sizes)", path)
    packed, raw = struct.unpack_from("<II", data, offset)
    payload = data[offset + 8 : offset + 8 + packed]
    if len(payload) < packed:
        raise FactError(f"binary_compressed data is truncated: {len(payload)} of {packed} bytes", path)
    want = n_points * sum(dt.itemsize * c for dt, c in zip(dtypes, counts, strict=True))
    if raw != want:
        raise FactError(f"binary_compressed data holds {raw} bytes, {n_points} points need {want}", path)
    try:
        buf = lzf_decompress(payload, raw)
    except ValueError as e:
        raise FactError(f"corrupt binary_compressed data: {e}", path) from None
    fields, pos = {}, 0
    for nm, dt, c in zip(names, dtypes, counts, strict=True):
        col = np.frombuffer(buf, dt.newbyteorder("<"), n_points * c, pos).reshape(n_points, c)
        fields[nm] = col[:, 0].astype(dt)
        pos += col.nbytes
    return fields


def write_pcd(
    path: str | Path,
    points: np.ndarray,
    intensity: np.ndarray | None = None,
    colors: np.ndarray | None = None,
    *,
    binary: bool = True,
    fields: dict[str, np.ndarray] | None = None,
) -> None:
    """Write a PCD v0.7 cloud; colours are packed PCL-style into a uint32 ``rgb`` field; ``fields``: extra per-point
    fields by name (e.g. a time), in their own dtype."""
    cols = _columns(points, intensity, path, fields)
    if colors is not None:
        c = _check_colors(colors, len(points)).astype(np.uint32)
        cols.append(("rgb", np.dtype("u4"), (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]))
    header = [
        "# .PCD v0.7 - Point Cloud Data file format",
        "VERSION 0.7",
        "FIELDS " + " ".join(n for n, _, _ in cols),
        "SIZE " + " ".join(str(dt.itemsize) for _, dt, _ in cols),
        "TYPE " + " ".join(dt.kind.upper() for _, dt, _ in cols),
        "COUNT " + " ".join("1" for _ in cols),
        f"WIDTH {len(points)}",
        "HEIGHT 1",
        "VIEWPOINT 0 0 0 1 0 0 0",
        f"POINTS {len(points)}",
        f"DATA {'binary' if binary else 'ascii'}",
    ]
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        _write_body(fh, cols, binary)


# ---------------------------------------------------------------- dispatch


def point_format(path: str | Path) -> str:
    """Format name of a point file from its extension: 'bin', 'nuscenes', 'ply' or 'pcd'."""
    name = Path(path).name.lower()
    for ext, fmt in ((".pcd.bin", "nuscenes"), (".bin", "bin"), (".ply", "ply"), (".pcd", "pcd")):
        if name.endswith(ext):
            return fmt
    raise FactError(f"unknown point cloud format {Path(path).suffix!r} (expected .bin, .pcd.bin, .ply or .pcd)", path)


def read_cloud(path: str | Path) -> Cloud:
    """Read any supported point file by extension."""
    path = Path(path)
    fmt = point_format(path)
    if not path.is_file():
        raise FactError("scan file not found", path)
    if fmt == "ply":
        return read_ply(path)
    if fmt == "pcd":
        return read_pcd(path)
    if fmt == "nuscenes":
        return Cloud(*read_nuscenes_bin(path))
    return Cloud(*read_bin(path))


def read_scan(path: str | Path, stamp: float | None = None) -> Scan:
    """Read a point file as a Scan (float32 points, intensity and per-point times when the file has them; the
    times in seconds from ``stamp``, the scan's timestamp, when known: fact.io.point_times).

    Points at exactly (0, 0, 0), the marker some drivers write for a beam without a return, are left out:
    they are not measurements, and merged into a map they pile up along the trajectory.
    """
    cloud = read_cloud(path)
    points, intensity, times = cloud.points, cloud.intensity, cloud.times
    hit = np.any(points != 0, axis=1)
    if not hit.all():
        points, intensity = points[hit], None if intensity is None else intensity[hit]
        times = None if times is None else times[hit]
    if times is not None:
        times = point_times(times, stamp, path, cloud.time_field)
    return Scan(np.ascontiguousarray(points, dtype=np.float32), intensity, times)


def write_points(
    path: str | Path,
    points: np.ndarray,
    intensity: np.ndarray | None = None,
    colors: np.ndarray | None = None,
    *,
    binary: bool = True,
    fields: dict[str, np.ndarray] | None = None,
) -> None:
    """Write points by extension (.bin, .pcd.bin, .ply, .pcd); colours and extra ``fields`` need .ply or .pcd."""
    fmt = point_format(path)
    if fmt in ("ply", "pcd"):
        (write_ply if fmt == "ply" else write_pcd)(path, points, intensity, colors, binary=binary, fields=fields)
        return
    if colors is not None or fields:
        raise FactError("colours and extra fields can only be written to .ply or .pcd", path)
    check_points(np.asarray(points), path)
    if fmt == "nuscenes":
        write_nuscenes_bin(path, points, intensity)
    else:
        write_bin(path, points, intensity)


_RECORD_BYTES = {"bin": 16, "nuscenes": 20}


class LazyScans(ScanFiles):
    """Scans read from files on access (any supported format), with a small cache; ``stamps``: the scans'
    timestamps (s), for their per-point times (read_scan)."""

    def __init__(self, files: Sequence[str | Path], cache: int = 64, stamps: Sequence[float] | None = None):
        if stamps is not None and len(stamps) != len(files):
            raise FactError(f"{len(stamps)} timestamps for {len(files)} scans")
        at = {} if stamps is None else {Path(f): float(t) for f, t in zip(files, stamps, strict=True)}
        super().__init__(files, lambda f: read_scan(f, at.get(f)), cache)
        for f in self.files:  # cheap checks now, so a bad folder fails at import, not mid-run
            if not f.is_file():
                raise FactError("scan file not found", f)
            rec = _RECORD_BYTES.get(point_format(f))
            if rec and f.stat().st_size % rec:
                raise FactError(f"size {f.stat().st_size} bytes is not a multiple of {rec} (float32 records)", f)
