"""A tab's map point clouds: the scans in runs of consecutive scans, and a big map's fine scans near the focus.

A browser draws a few hundred point clouds briskly and thousands slowly, so a map of many scans is drawn in at
most MAP_NODES runs, each in its first scan's frame: a run moves as one when its scans keep their places against
each other, and is rebuilt when they move apart or their colours change. A map of MAP_NODES scans or fewer gets
a cloud per scan. Where the map level is coarser than the fine overview (factviz.overview), the scans near the
camera's focus are drawn fine in one more cloud, redrawn when the focus moves a quarter of their radius.
"""

from __future__ import annotations

import numpy as np

from factviz.draw import batched_wxyz_position, class_color, colormap, world_heights
from factviz.overview import DETAIL_RADIUS_M, OVERVIEW_VOXEL_M, detail_level

MAP_NODES = 200
POINT_SIZE_M = 0.18


def scan_runs(n: int, most: int = MAP_NODES) -> list[range]:
    """Consecutive runs of n scans, at most ``most`` of them, of equal length but the last."""
    size = max(1, -(-n // most))
    return [range(a, min(n, a + size)) for a in range(0, n, size)]


class MapClouds:
    """The map's clouds of one tab (ClientView): draw once, update on every repaint, follow the focus."""

    def __init__(self, view):
        self.view, self.app = view, view.app
        self.runs = scan_runs(len(self.app.overview))
        self.nodes: list = []
        self._keys: list[tuple | None] = [None] * len(self.runs)  # each run's _run_state when drawn
        self._anchors = np.full((len(self.runs), 4, 4), np.nan)
        self.detail = None  # the fine scans near the focus: one cloud
        self.detail_scans: list[int] = []
        self._detail_key: tuple | None = None
        self.focus: np.ndarray | None = None

    # ---- colours -------------------------------------------------------------------------------------
    def _colour_key(self, k: int, T: np.ndarray) -> tuple:
        mode = self.view.colour_dd.value
        if mode == "height":
            return (mode, T.tobytes())
        if mode == "scan":
            return (mode,)
        e = self.view.incoming.get(k)
        p = None if e is None else self.view.review.states[e].prediction
        return (mode, None if p is None else p.predicted_class)

    def _colours(self, k: int, T: np.ndarray, pts: np.ndarray) -> np.ndarray:
        mode = self.view.colour_dd.value
        if mode == "height":
            return colormap(world_heights(pts, T), *self.app.height_range, "height")
        if mode == "scan":
            return np.tile(self.view.palette[k], (len(pts), 1))
        return np.tile(class_color(self._colour_key(k, T)[1]), (len(pts), 1))

    def _cloud(self, scans, clouds, poses: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (float32, in ``frame``) and colours of scans whose sensor-frame clouds are given."""
        to_frame = [np.linalg.inv(frame) @ poses[k] for k in scans]
        pts = [p @ M[:3, :3].T.astype(np.float32) + M[:3, 3].astype(np.float32) for p, M in zip(clouds, to_frame)]
        cols = [self._colours(k, poses[k], p) for k, p in zip(scans, clouds)]
        if not pts:
            return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
        return np.concatenate(pts).astype(np.float32), np.concatenate(cols)

    def _run_state(self, run: range, poses: np.ndarray) -> tuple[np.ndarray, tuple]:
        """What a run's cloud is made from: its scans' poses in its first scan's frame, and their colour keys."""
        anchor = np.linalg.inv(poses[run.start])
        return np.stack([anchor @ poses[k] for k in run]), tuple(self._colour_key(k, poses[k]) for k in run)

    @staticmethod
    def _same(a: tuple | None, b: tuple) -> bool:
        """The same cloud: the same colours, the scans in the same places to float noise (a rigid move's)."""
        return a is not None and a[1] == b[1] and np.allclose(a[0], b[0], rtol=0, atol=1e-9)

    # ---- drawing -------------------------------------------------------------------------------------
    def draw(self, poses: np.ndarray) -> None:
        sc, ov = self.view.client.scene, self.app.overview
        size = POINT_SIZE_M * max(1.0, ov.voxel_m / OVERVIEW_VOXEL_M) ** 0.5  # a coarse level fills in
        wx, pos = batched_wxyz_position(poses)
        self.nodes = []
        for r, run in enumerate(self.runs):
            pts, cols = self._cloud(run, [ov.points[k] for k in run], poses, poses[run.start])
            self.nodes.append(sc.add_point_cloud(f"/map/scans_{run.start:06d}", pts, cols, point_size=size,
                                                 precision="float32", point_shading="flat", wxyz=wx[run.start],
                                                 position=pos[run.start]))  # fmt: skip
            self._keys[r], self._anchors[r] = self._run_state(run, poses), poses[run.start]

    def update(self, poses: np.ndarray, visible: bool) -> None:
        """Move, recolour or rebuild what changed; show or hide the map."""
        ov = self.app.overview
        for r, (run, node) in enumerate(zip(self.runs, self.nodes)):
            key = self._run_state(run, poses)
            if not self._same(self._keys[r], key):
                node.points, node.colors = self._cloud(run, [ov.points[k] for k in run], poses, poses[run.start])
                self._keys[r] = key
            if not np.array_equal(poses[run.start], self._anchors[r]):
                node.wxyz, node.position = batched_wxyz_position(poses[run.start])[0][0], poses[run.start][:3, 3]
                self._anchors[r] = poses[run.start]
            node.visible = visible
        if self.detail is not None:
            if not self._same(self._detail_key, self._detail_state(poses)):
                self.draw_detail(self.focus, poses, visible)
            self.detail.visible = visible

    def set_visible(self, visible: bool) -> None:
        for node in (*self.nodes, *([self.detail] if self.detail is not None else [])):
            node.visible = visible

    def _detail_state(self, poses: np.ndarray) -> tuple[np.ndarray, tuple]:
        return poses[self.detail_scans], tuple(self._colour_key(k, poses[k]) for k in self.detail_scans)

    def moved_to(self, focus: np.ndarray) -> bool:
        """Whether the focus has moved far enough from the fine scans' for them to follow."""
        return self.focus is None or float(np.linalg.norm(focus[:2] - self.focus[:2])) > DETAIL_RADIUS_M / 4

    def draw_detail(self, focus: np.ndarray, poses: np.ndarray, visible: bool) -> int:
        """The fine scans around ``focus`` (world xyz) in one cloud, in place of those before; their points."""
        self.focus = np.asarray(focus, np.float64)
        self.detail_scans, clouds = detail_level(self.app.fine, poses, self.focus, self.app.detail_points)
        frame = np.eye(4)
        frame[:3, 3] = self.focus  # float32 points near their origin
        pts, cols = self._cloud(self.detail_scans, clouds, poses, frame)
        if self.detail is not None:
            self.detail.remove()
        self.detail = self.view.client.scene.add_point_cloud(
            "/map/detail", pts, cols, point_size=POINT_SIZE_M, precision="float32", point_shading="flat",
            position=self.focus, visible=visible)  # fmt: skip
        self._detail_key = self._detail_state(poses)
        return len(pts)
