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
from fact.io.numbers import finite_floats, text_lines, unit_quaternion

# Index permutation between rotation-first and translation-first 6-vectors (its own inverse).
_SWAP = np.array([3, 4, 5, 0, 1, 2])
_IU = np.triu_indices(6)


def rot_first_to_g2o(info: np.ndarray) -> np.ndarray:
    """Reorder a rotation-first information matrix to g2o's translation-first order."""
    return info[np.ix_(_SWAP, _SWAP)]


def g2o_to_rot_first(info: np.ndarray) -> np.ndarray:
    """Reorder a g2o translation-first information matrix to rotation-first."""
    return info[np.ix_(_SWAP, _SWAP)]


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
    vertices: dict[int, np.ndarray] = {}
    edges = []
    for n, line in enumerate(text_lines(path), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#") or fields[0] == "FIX":
            continue
        tag = fields[0]
        if tag == "VERTEX_SE3:QUAT":
            if len(fields) != 9:
                raise FactError(f"VERTEX_SE3:QUAT needs 8 values, found {len(fields) - 1}", path, n)
            v = finite_floats(fields[2:], path, n)
            vertices[_id(fields[1], path, n)] = from_quat(v[:3], unit_quaternion(v[3:7], path, n))
        elif tag == "EDGE_SE3:QUAT":
            if len(fields) != 31:
                raise FactError(f"EDGE_SE3:QUAT needs 30 values, found {len(fields) - 1}", path, n)
            v = finite_floats(fields[3:], path, n)
            T = from_quat(v[:3], unit_quaternion(v[3:7], path, n))
            info_g2o = np.zeros((6, 6))
            info_g2o[_IU] = v[7:]
            info_g2o = info_g2o + np.triu(info_g2o, 1).T
            edges.append((_id(fields[1], path, n), _id(fields[2], path, n), T, g2o_to_rot_first(info_g2o)))
        else:
            raise FactError(f"unsupported g2o element {tag!r} (only VERTEX_SE3:QUAT, EDGE_SE3:QUAT)", path, n)
    return G2OGraph(vertices, edges)


def _id(token: str, path: Path, n: int) -> int:
    try:
        return int(token)
    except ValueError:
        raise FactError(f"vertex id {token!r} is not an integer", path, n) from None
