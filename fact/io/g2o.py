"""g2o pose graphs: VERTEX_SE3:QUAT and EDGE_SE3:QUAT.

g2o stores the 6x6 information matrix translation-first (x y z, then rotation) as its upper
triangle, row by row. Inside this project information is rotation-first (gtsam, Open3D,
small_gicp); the conversion happens here and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fact.errors import FactError
from fact.geometry import from_quat, to_quat
from fact.io.numbers import finite_rows, text_lines, unit_quaternions

# Index permutation between rotation-first and translation-first 6-vectors (its own inverse).
_SWAP = np.array([3, 4, 5, 0, 1, 2])
_IU = np.triu_indices(6)


def rot_first_to_g2o(info: np.ndarray) -> np.ndarray:
    """Reorder a rotation-first information matrix (or each of (..., 6, 6)) to g2o's translation-first order."""
    return info[..., _SWAP, :][..., _SWAP]


def g2o_to_rot_first(info: np.ndarray) -> np.ndarray:
    """Reorder a g2o translation-first information matrix (or each of (..., 6, 6)) to rotation-first."""
    return info[..., _SWAP, :][..., _SWAP]


@dataclass
class G2OGraph:
    """Vertices (id -> pose) and edges (id_from, id_to, T_from_to, rotation-first information)."""

    vertices: dict[int, np.ndarray]
    edges: list[tuple[int, int, np.ndarray, np.ndarray]]


def _pose_fields(T: np.ndarray) -> list[str]:
    t, q = to_quat(T)
    return [repr(float(v)) for v in (*t, *q)]


def write_g2o(path: str | Path, graph: G2OGraph) -> None:
    """Write a graph; edge information given rotation-first is written translation-first."""
    lines = []
    for vid in sorted(graph.vertices):
        lines.append(" ".join(["VERTEX_SE3:QUAT", str(vid), *_pose_fields(graph.vertices[vid])]))
    for a, b, T, info in graph.edges:
        upper = rot_first_to_g2o(np.asarray(info, dtype=np.float64))[_IU]
        lines.append(" ".join(["EDGE_SE3:QUAT", str(a), str(b), *_pose_fields(T), *(repr(float(v)) for v in upper)]))
    Path(path).write_text("\n".join(lines) + "\n")


def read_g2o(path: str | Path) -> G2OGraph:
    """Read VERTEX_SE3:QUAT / EDGE_SE3:QUAT lines; other tags are an error, FIX lines are ignored."""
    path = Path(path)
    if not path.is_file():
        raise FactError("g2o file not found", path)
    vertex_ids, vertex_rows, vertex_lines, ends, edge_rows, edge_lines = [], [], [], [], [], []
    for n, line in enumerate(text_lines(path), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#") or fields[0] == "FIX":
            continue
        tag = fields[0]
        if tag == "VERTEX_SE3:QUAT":
            if len(fields) != 9:
                raise FactError(f"VERTEX_SE3:QUAT needs 8 values, found {len(fields) - 1}", path, n)
            vertex_ids.append(_id(fields[1], path, n))
            vertex_rows.append(fields[2:])
            vertex_lines.append(n)
        elif tag == "EDGE_SE3:QUAT":
            if len(fields) != 31:
                raise FactError(f"EDGE_SE3:QUAT needs 30 values, found {len(fields) - 1}", path, n)
            ends.append((_id(fields[1], path, n), _id(fields[2], path, n)))
            edge_rows.append(fields[3:])
            edge_lines.append(n)
        else:
            raise FactError(f"unsupported g2o element {tag!r} (only VERTEX_SE3:QUAT, EDGE_SE3:QUAT)", path, n)
    V, E = finite_rows(vertex_rows, vertex_lines, path, 7), finite_rows(edge_rows, edge_lines, path, 28)
    V[:, 3:7], E[:, 3:7] = (
        unit_quaternions(V[:, 3:7], path, vertex_lines),
        unit_quaternions(E[:, 3:7], path, edge_lines),
    )
    poses, Ts = from_quat(V[:, :3], V[:, 3:7]), from_quat(E[:, :3], E[:, 3:7])  # the rotations at once: fast
    info_g2o = np.zeros((len(E), 6, 6))
    info_g2o[:, _IU[0], _IU[1]] = E[:, 7:]
    info_g2o = info_g2o + np.triu(info_g2o, 1).swapaxes(1, 2)
    infos = g2o_to_rot_first(info_g2o)
    return G2OGraph(dict(zip(vertex_ids, poses)), [(a, b, T, info) for (a, b), T, info in zip(ends, Ts, infos)])


def _id(token: str, path: Path, n: int) -> int:
    try:
        return int(token)
    except ValueError:
        raise FactError(f"vertex id {token!r} is not an integer", path, n) from None
