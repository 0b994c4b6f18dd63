"""Pure drawing helpers of the viewer: the class palette and legend, colormaps, downsampling, edge cylinders.

No viser here: everything returns numpy arrays or small HTML snippets that the app hands to viser.
"""

from __future__ import annotations

import colorsys
import html
import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from fact.errors import INSUFFICIENT
from fact.geometry import CLASS_BOUNDS_M, N_CLASSES, class_label

# The one ordinal palette of the five misalignment classes I0..I4: green, yellow-green, yellow, orange, red.
CLASS_COLORS: np.ndarray = np.array(
    [(26, 150, 65), (140, 200, 60), (235, 200, 20), (245, 120, 30), (215, 25, 28)], dtype=np.uint8
)
UNSCORED_COLOR = np.array((150, 150, 150), np.uint8)
INSUFFICIENT_COLOR = np.array((90, 160, 200), np.uint8)  # a pair too thin for FACT to judge (insufficient overlap)
REJECTED_COLOR = np.array((70, 50, 90), np.uint8)
SUSPECT_COLOR = np.array((200, 60, 210), np.uint8)  # an edge only the graph's evidence flags (FACT sees no error)
FILTERED_COLOR = np.array((175, 175, 175), np.uint8)  # points the co-visibility filter removed
MOVING_COLOR = np.array((0, 205, 190), np.uint8)  # points the moving-object rule flags (a mover or its shadow)
TARGET_COLOR = np.array((40, 110, 230), np.uint8)  # the pair inspector's target scan (P0)
SOURCE_COLOR = np.array((245, 140, 20), np.uint8)  # ... and its source scan (P1)
SELECTED_COLOR = np.array((30, 200, 255), np.uint8)

# Colormaps as control points (0..1 -> RGB), interpolated linearly.
_MAPS: dict[str, np.ndarray] = {
    # slate blue to pale grey, for height: no hue of the class palette, so the coloured edges stand out
    "height": np.array([(40, 50, 85), (75, 95, 140), (120, 140, 180), (170, 185, 210), (215, 222, 232)], float),
    # dark purple -> red -> yellow ("inferno"-like), for co-visibility and misalignment evidence
    "heat": np.array([(20, 12, 60), (120, 28, 109), (212, 72, 66), (250, 160, 30), (252, 255, 164)], float),
}
assert len(CLASS_COLORS) == N_CLASSES


def class_color(k: int | None) -> np.ndarray:
    """RGB of class k (grey for an unscored edge)."""
    return UNSCORED_COLOR if k is None else CLASS_COLORS[int(k)]


def _hex(rgb: Sequence[int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb))


def legend_rows() -> list[tuple[str, str]]:
    """(hex colour, label with its epsilon bounds) per class, then evidence-only suspects, insufficient overlap,
    unscored and rejected."""
    rows = [(_hex(CLASS_COLORS[k]), class_label(k)) for k in range(N_CLASSES)]
    return rows + [(_hex(SUSPECT_COLOR), "suspect by evidence beyond FACT (FACT sees no error)"),
                   (_hex(INSUFFICIENT_COLOR), f"{INSUFFICIENT} (too little co-visible to judge)"),
                   (_hex(UNSCORED_COLOR), "unscored"), (_hex(REJECTED_COLOR), "rejected loop")]  # fmt: skip


def legend_html() -> str:
    """The class legend: a swatch and the epsilon bounds in metres for each class."""
    items = "".join(
        f'<div style="display:flex;align-items:center;gap:6px;margin:1px 0">'
        f'<span style="display:inline-block;width:22px;height:10px;border-radius:2px;background:{c}"></span>'
        f'<span style="font-size:12px">{html.escape(label)}</span></div>'
        for c, label in legend_rows()
    )
    bounds = ", ".join(f"{b:.2f}" for b in CLASS_BOUNDS_M)
    return (
        f'<div style="padding:2px 4px"><div style="font-size:12px;font-weight:600">'
        f"Edge class: misalignment &epsilon; (bounds {bounds} m)</div>{items}</div>"
    )


def colormap(values: np.ndarray, lo: float, hi: float, name: str = "height") -> np.ndarray:
    """(N,3) uint8 colours of values scaled from [lo, hi] to the colormap; NaN gets the filtered grey."""
    v = np.asarray(values, np.float64)
    stops = _MAPS[name]
    t = np.clip((v - lo) / (hi - lo if hi > lo else 1.0), 0.0, 1.0)
    t = np.where(np.isfinite(v), t, 0.0) * (len(stops) - 1)
    i = np.minimum(t.astype(np.int64), len(stops) - 2)
    f = (t - i)[:, None]
    rgb = stops[i] * (1.0 - f) + stops[i + 1] * f
    out = np.rint(rgb).astype(np.uint8)
    out[~np.isfinite(v)] = FILTERED_COLOR
    return out


def _swatch(rgb: np.ndarray, label: str) -> str:
    return (f'<div><span style="display:inline-block;width:10px;height:10px;background:{_hex(rgb)}"></span>'
            f" {html.escape(label)}</div>")  # fmt: skip


def colorbar_html(lo: float, hi: float, label: str, name: str = "heat", unit: str = "", moving: bool = False) -> str:
    """A horizontal colour bar with its end values, for a colormap; ``moving`` adds the moving objects' swatch."""
    stops = ", ".join(_hex(c) for c in np.rint(_MAPS[name]).astype(int))
    return (
        f'<div style="padding:2px 4px;font-size:12px"><div>{html.escape(label)}</div>'
        f'<div style="height:10px;border-radius:2px;background:linear-gradient(to right, {stops})"></div>'
        f'<div style="display:flex;justify-content:space-between"><span>{lo:.3g}{unit}</span>'
        f"<span>{hi:.3g}{unit}</span></div>"
        + _swatch(FILTERED_COLOR, "removed by the co-visibility filter / no value")
        + (_swatch(MOVING_COLOR, "left out as moving (an object, or its shadow)") if moving else "")
        + "</div>"
    )


def probability_bars_html(probabilities: Sequence[float], *, title: str = "P(class)") -> str:
    """A bar per class, its length the probability, in the class colour."""
    rows = []
    for k, p in enumerate(probabilities):
        width = max(0.0, min(1.0, float(p))) * 100
        rows.append(
            f'<div style="display:flex;align-items:center;gap:4px;font-size:11px;line-height:13px">'
            f'<span style="width:18px">I{k}</span>'
            f'<span style="flex:1;background:#eee;height:11px;border-radius:2px">'
            f'<span style="display:block;width:{width:.1f}%;height:11px;border-radius:2px;'
            f'background:{_hex(CLASS_COLORS[k])}"></span></span>'
            f'<span style="width:34px;text-align:right">{p:.2f}</span></div>'
        )
    return f'<div style="padding:2px 4px"><div style="font-size:12px">{html.escape(title)}</div>{"".join(rows)}</div>'


def scan_colors(n: int) -> np.ndarray:
    """(n,3) uint8 distinct colours, one per scan (golden-ratio hues)."""
    hues = (np.arange(n) * 0.618033988749895) % 1.0
    rgb = np.array([colorsys.hsv_to_rgb(h, 0.65, 0.9) for h in hues], np.float64).reshape(-1, 3)
    return np.rint(rgb * 255).astype(np.uint8)


def voxel_keys(cells: Sequence[np.ndarray]) -> np.ndarray:
    """One int64 key per row of (n,3) integer voxel cells, the arrays' rows concatenated: equal cells, equal keys.
    At least one row."""
    filled = [c for c in cells if len(c)]
    lo = np.min([c.min(0) for c in filled], axis=0)
    dims = np.max([c.max(0) for c in filled], axis=0) - lo + 1
    return np.concatenate([((c[:, 0] - lo[0]) * dims[1] + c[:, 1] - lo[1]) * dims[2] + c[:, 2] - lo[2] for c in cells])


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """Indices of one point per occupied voxel (the first in scan order); all points when voxel_m <= 0."""
    pts = np.asarray(points)
    if voxel_m <= 0 or len(pts) == 0:
        return np.arange(len(pts))
    _, first = np.unique(voxel_keys([np.floor(pts[:, :3].astype(np.float64) / voxel_m).astype(np.int64)]),
                         return_index=True)  # fmt: skip
    return np.sort(first)


def wxyz_position(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """viser's (wxyz quaternion, position) of a 4x4 transform."""
    x, y, z, w = Rotation.from_matrix(np.asarray(T)[:3, :3]).as_quat()
    return np.array([w, x, y, z]), np.asarray(T, np.float64)[:3, 3].copy()


def batched_wxyz_position(Ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,4) wxyz and (N,3) positions of (N,4,4) transforms."""
    Ts = np.asarray(Ts, np.float64).reshape(-1, 4, 4)
    if len(Ts) == 0:
        return np.zeros((0, 4)), np.zeros((0, 3))
    q = Rotation.from_matrix(Ts[:, :3, :3]).as_quat()
    return q[:, [3, 0, 1, 2]], Ts[:, :3, 3].copy()


def world_heights(points: np.ndarray, T_world_sensor: np.ndarray) -> np.ndarray:
    """World z of sensor-frame points."""
    T = np.asarray(T_world_sensor, np.float64)
    return np.asarray(points, np.float64) @ T[2, :3] + T[2, 3]


def cylinder_mesh(segments: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder of radius 1 along z from -0.5 to 0.5: (V,3) vertices and (F,3) faces."""
    a = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], -1)
    verts = np.vstack([np.c_[ring, np.full(segments, -0.5)], np.c_[ring, np.full(segments, 0.5)],
                       [[0, 0, -0.5], [0, 0, 0.5]]])  # fmt: skip
    i = np.arange(segments)
    j = (i + 1) % segments
    lo_c, hi_c = 2 * segments, 2 * segments + 1
    faces = np.vstack([np.c_[i, j, j + segments], np.c_[i, j + segments, i + segments],
                       np.c_[np.full(segments, lo_c), j, i], np.c_[np.full(segments, hi_c), i + segments, j + segments]])  # fmt: skip
    return verts.astype(np.float32), faces.astype(np.uint32)


def edge_instances(
    starts: np.ndarray, ends: np.ndarray, radius: float | np.ndarray = 0.15
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Instance (wxyz, position, per-axis scale) putting the unit cylinder between each start and end point."""
    p0, p1 = np.asarray(starts, np.float64).reshape(-1, 3), np.asarray(ends, np.float64).reshape(-1, 3)
    d = p1 - p0
    length = np.linalg.norm(d, axis=1)
    z = np.divide(d, length[:, None], out=np.tile([0.0, 0.0, 1.0], (len(d), 1)), where=length[:, None] > 1e-9)
    # rotation taking +z to z: axis (e_z x z), angle acos(z_z); the antiparallel case turns about x
    axis = np.c_[-z[:, 1], z[:, 0], np.zeros(len(z))]
    s = np.linalg.norm(axis, axis=1)
    angle = np.arctan2(s, z[:, 2])
    axis = np.where(s[:, None] > 1e-9, axis / np.maximum(s, 1e-12)[:, None], [[1.0, 0.0, 0.0]])
    q = Rotation.from_rotvec(axis * angle[:, None]).as_quat() if len(z) else np.zeros((0, 4))
    r = np.broadcast_to(np.asarray(radius, np.float64), (len(d),))
    scales = np.c_[r, r, np.maximum(length, 1e-6)]
    return q[:, [3, 0, 1, 2]].reshape(-1, 4), (p0 + p1) / 2.0, scales


def near_pair(ends: np.ndarray, poses: np.ndarray, pair: tuple[int, int], radius: float, most: int) -> np.ndarray:
    """Indices, ascending, of the edges (ends: (E,2) scan indices) with an end within ``radius`` (m) of an end of
    ``pair``, the ``most`` nearest of them."""
    pos = np.asarray(poses)[:, :3, 3]
    to_pair = np.linalg.norm(pos[:, None, :] - pos[list(pair)][None], axis=2).min(1)
    d = to_pair[np.asarray(ends, np.int64).reshape(-1, 2)].min(1)
    near = np.flatnonzero(d <= radius)
    return np.sort(near[np.argsort(d[near], kind="stable")[:most]])


def covisibility_colours(
    n_points: int, kept: np.ndarray, covisible: np.ndarray, score: np.ndarray, moving: np.ndarray | None = None
) -> np.ndarray:
    """(n_points,3) colours of a scan by co-visibility score; points dropped or filtered out are grey, those
    the moving-object rule left out (``moving``, over the kept points) teal."""
    out = np.tile(FILTERED_COLOR, (n_points, 1))
    idx = np.asarray(kept)[np.asarray(covisible, bool)]
    out[idx] = colormap(np.asarray(score, np.float64)[np.asarray(covisible, bool)], 0.0, 1.0, "heat")
    if moving is not None:
        out[np.asarray(kept)[np.asarray(moving, bool)]] = MOVING_COLOR
    return out


EVIDENCE = {"sinkhorn": "Sinkhorn divergence", "entropy": "joint − own entropy"}


def evidence_values(features: np.ndarray, kind: str) -> np.ndarray:
    """Per-sample misalignment evidence from the (2n,8) feature matrix; NaN where it is undefined."""
    from fact.features.local import FEATURE_INDEX, SINKHORN_EMPTY

    F = np.asarray(features, np.float64)
    if kind == "sinkhorn":
        v = F[:, FEATURE_INDEX["sinkhorn"]].copy()
        v[v == SINKHORN_EMPTY] = np.nan
        return v
    if kind == "entropy":
        return F[:, FEATURE_INDEX["entropy_joint"]] - F[:, FEATURE_INDEX["entropy_own"]]
    raise ValueError(f"unknown evidence {kind!r}")


def value_range(values: np.ndarray, q_lo: float = 5.0, q_hi: float = 90.0) -> tuple[float, float]:
    """Colormap range of the finite values: their q_lo-th to q_hi-th percentile (skewed values still spread)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return 0.0, 1.0
    lo, hi = (float(x) for x in np.percentile(v, [q_lo, q_hi]))
    return lo, hi if hi > lo else lo + 1e-6
