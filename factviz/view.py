"""One browser tab: the map, the clickable edges, the filters, the review queue and history; owns its panels.

Per-tab state is only the selection, the filters, the colouring and the proposal in progress (in the
pair panel); everything else is read from the shared Review at each repaint.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from fact.geometry import N_CLASSES, class_label
from fact.verdicts import EdgePrediction
from factviz.draw import (
    INSUFFICIENT_COLOR,
    REJECTED_COLOR,
    SELECTED_COLOR,
    SUSPECT_COLOR,
    batched_wxyz_position,
    class_color,
    cylinder_mesh,
    edge_instances,
    legend_html,
    near_pair,
    scan_colors,
)
from factviz.mapclouds import MapClouds
from factviz.review import flagged

MAP_COLOURS = ("height", "scan", "class of incoming edge")
REVIEWED = {"all": None, "unreviewed": False, "reviewed": True}
SUSPECTS = {"all edges": False, "suspects only": True}  # suspects: flagged by FACT, kinematics or the loops
EDGE_RADIUS = {"odometry": 1.0, "loop": 0.7, "rejected": 0.4}  # x the scene's edge scale
INSPECT_SCALE = 0.12  # thinner edges while a pair is open
INSPECT_RADIUS_M = 40.0  # ... and only those with an end this near the pair's, the nearest INSPECT_EDGES at most
INSPECT_EDGES = 300  # (a software-rendering browser draws a few hundred tubes briskly and thousands slowly)
AXES_RADIUS_M = 0.05
AXES_UP_TO = 1000  # scans: a longer sequence opens with its sensor poses hidden (thousands of axes draw slowly)
NO_CHOICE = "(choose an edge)"
QUEUE_LISTED = 300  # queue entries in the edge list (a sequence has thousands; the worst come first)
EDGE_MATERIAL = "standard"


def queue_label(rank: int, k: int, review) -> str:
    """One line of the queue: rank, edge, kind, class, P(>=I3), entropy, status."""
    s = review.states[k]
    p = s.prediction
    score = f"I{p.predicted_class} P(≥I3) {p.p_bad:.2f} H {p.entropy:.2f}" if p else _cell(s)
    still = ", still flagged" if s.still_flagged else ""
    status = "" if s.status == "unreviewed" else f" [{s.status}{still}]"
    evidence = "".join(f" ⚠{f}" for f in review.flags(k) if f != "fact")
    return f"{rank + 1}. {s.edge.target}→{s.edge.source} {s.edge.kind} {score}{evidence}{status}"


class ClientView:
    """What one tab sees and does."""

    def __init__(self, app, client):
        from factviz.export_panel import ExportPanel
        from factviz.pairview import PairPanel

        self.app, self.client, self.review = app, client, app.review
        self.cid = (
            f"tab-{client.client_id}@{app.started}"  # tab numbers restart with the server: the start tells them apart
        )
        self.closed = False
        self.lock = threading.RLock()  # repaints (redraw thread) and events (viser's pool) take turns
        self.selected: int | None = None
        self.visible_edges: list[int] = []
        self.queue: list[int] = []
        scene = self.review.scene
        self.incoming = {s.edge.source: k for k, s in enumerate(self.review.states)
                         if s.edge.kind == "odometry" and s.edge.source == s.edge.target + 1}  # fmt: skip
        self.palette = scan_colors(len(scene))
        self.clouds = MapClouds(self)
        client.gui.configure_theme(control_width="large", show_share_button=False)
        client.gui.main_panel.dock_right()
        with client.atomic():
            self._build_header()
            self.pair = PairPanel(self)
            self._build_map_gui()
            self.export = ExportPanel(self)
            self._build_legend()
            self._draw_map()
            self._frame_map()
        if self.app.lod:  # a big map: fine scans around the camera's focus, following it, after the map is out
            self.app.spawn(lambda: self._camera_moved(None), name="factviz-detail", client=client)
            client.camera.on_update(self._camera_moved)
        self._hotkeys()

    # ---- GUI ---------------------------------------------------------------------------------------
    def _build_header(self) -> None:
        gui, r = self.client.gui, self.review
        gt = "with ground truth" if r.scene.gt_poses is not None else "no ground truth"
        gui.add_markdown(f"**FACT review** · `{r.scene.name}` · {len(r.scene)} scans · {len(r)} edges · {gt}")
        self.progress_md = gui.add_markdown("", visible=False)
        self.progress_bar = gui.add_progress_bar(0.0, animated=True, visible=False)
        with gui.add_folder("Review queue"):
            self.queue_md = gui.add_markdown("")
            self.queue_dd = gui.add_dropdown("Edge", (NO_CHOICE,), initial_value=NO_CHOICE)
            self.queue_dd.on_update(self._queue_chosen)
            self.prev_btn = gui.add_button("Previous edge", hint="hotkey P", icon="arrow-left")
            self.next_btn = gui.add_button("Next edge", hint="hotkey N", icon="arrow-right")
            self.prev_btn.on_click(lambda e: self.step(-1))
            self.next_btn.on_click(lambda e: self.step(+1))
            self.undo_btn = gui.add_button("Undo", icon="arrow-back-up")
            self.redo_btn = gui.add_button("Redo", icon="arrow-forward-up")
            self._update_history_buttons()  # enabled, and their hints, from the shared history
            self.undo_btn.on_click(lambda e: self.history("undo"))
            self.redo_btn.on_click(lambda e: self.history("redo"))
        self.show_progress(self.app.progress_state)

    def _build_map_gui(self) -> None:
        gui = self.client.gui
        with gui.add_folder("Map and filters", expand_by_default=False):
            self.frame_btn = gui.add_button("View whole map", icon="zoom-out-area", hint="hotkey M")
            self.frame_btn.on_click(lambda e: self._frame_map())
            self.colour_dd = gui.add_dropdown("Colour scans by", MAP_COLOURS, initial_value=MAP_COLOURS[0])
            self.show_axes = gui.add_checkbox("Sensor poses", len(self.review.scene) <= AXES_UP_TO,
                                              hint="one set of axes per scan")  # fmt: skip
            self.map_with_pair = gui.add_checkbox("Map while inspecting", False, hint="show the map around a pair")
            self.show_opened = gui.add_checkbox("Map as opened (before)", False, hint="poses before any fix")
            gui.add_markdown("**Edges shown and queued**")
            self.class_boxes = [gui.add_checkbox(class_label(k), True) for k in range(N_CLASSES)]
            self.min_conf = gui.add_slider("Min confidence", 0.0, 1.0, 0.05, 0.0)
            self.kind_boxes = {kind: gui.add_checkbox(kind, True) for kind in ("odometry", "loop")}
            self.reviewed_dd = gui.add_dropdown("Reviewed", tuple(REVIEWED), initial_value="all")
            self.suspects_dd = gui.add_dropdown("Suspects", tuple(SUSPECTS), initial_value="all edges",
                                                hint="flagged by FACT, by implausible motion or by the loops")  # fmt: skip
        for h in (self.colour_dd, self.show_axes, self.map_with_pair, self.show_opened, self.min_conf,
                  self.reviewed_dd, self.suspects_dd, *self.class_boxes, *self.kind_boxes.values()):  # fmt: skip
            h.on_update(lambda e: self.refresh() if e.client is not None else None)

    def _build_legend(self) -> None:
        panel = self.client.gui.add_panel()
        with panel.add_tab("Legend"):
            self.client.gui.add_html(legend_html())
            self.colorbar = self.client.gui.add_html("", visible=False)
            self.grid_md = self.client.gui.add_markdown("")
        panel.float(x=12, y=-12, width=290)

    def _hotkeys(self) -> None:
        gui = self.client.gui
        for label, key, mod, fn in (("Next edge", "N", None, lambda: self.step(+1)),
                                    ("Previous edge", "P", None, lambda: self.step(-1)),
                                    ("Accept edge", "A", None, lambda: self.pair.accept()),
                                    ("Close pair", "escape", None, lambda: self.select(None)),
                                    ("View whole map", "M", None, self._frame_map),
                                    ("Undo", "Z", "cmd/ctrl", lambda: self.history("undo")),
                                    ("Redo", "Z", "cmd/ctrl+shift", lambda: self.history("redo"))):  # fmt: skip
            gui.add_command(label, hotkey=key, modifier=mod).on_trigger(lambda e, fn=fn: fn())

    def show_progress(self, state: tuple[str, float] | None) -> None:
        """The shared progress bar (hidden when nothing runs)."""
        self.progress_md.visible = self.progress_bar.visible = state is not None
        if state is not None:
            self.progress_md.content = state[0]
            self.progress_bar.value = float(min(max(state[1], 0.0), 100.0))

    # ---- map ---------------------------------------------------------------------------------------
    def map_poses(self) -> np.ndarray:
        return np.asarray(self.review.scene.poses if self.show_opened.value else self.review.poses)

    def _draw_map(self) -> None:
        sc, poses = self.client.scene, self.map_poses()
        wx, pos = batched_wxyz_position(poses)
        self.clouds.draw(poses)
        self.axes = sc.add_batched_axes("/map/poses", wx, pos, axes_length=0.8, axes_radius=AXES_RADIUS_M,
                                        visible=bool(self.show_axes.value))  # fmt: skip
        lo, hi = self.app.map_box(poses)
        size = float(np.ceil((max(hi[:2] - lo[:2]) + 20.0) / 50.0) * 50.0)
        ground = float(self.app.height_range[0])
        self.grid = sc.add_grid("/map/grid", size, size, cell_size=10.0, section_size=50.0, position=(
            float(lo[0] + hi[0]) / 2, float(lo[1] + hi[1]) / 2, ground), cell_color=(215, 215, 215),
            section_color=(160, 160, 160), shadow_opacity=0.0, fade_distance=4.0 * size)  # fmt: skip
        self.grid_md.content = f"Grid: {size:.0f} m square, 10 m cells, 50 m sections"
        v, f = cylinder_mesh()
        wxyz, p, s, colours = self._edge_geometry(poses)
        self.edges = sc.add_batched_meshes_simple("/map/edges", v, f, wxyz, p, batched_scales=s, batched_colors=colours,
                                                  lod="off", cast_shadow=False, receive_shadow=False,
                                                  material=EDGE_MATERIAL)  # fmt: skip
        self.edges.on_click(self._edge_clicked)
        self.highlight = sc.add_batched_meshes_simple("/map/selected", v, f, np.array([[1.0, 0, 0, 0]]), np.zeros((1, 3)),
                                                      batched_colors=SELECTED_COLOR, opacity=0.55, lod="off",
                                                      cast_shadow=False, receive_shadow=False, visible=False)  # fmt: skip
        self._update_queue()

    def _camera_moved(self, _camera) -> None:
        """A big map: the fine scans follow the camera's focus (factviz.mapclouds)."""
        focus = np.asarray(self.client.camera.look_at, np.float64)
        with self.lock:  # the first draw (a job at connect) and the camera's updates: one of them draws
            if not self.closed and self.clouds.moved_to(focus):
                self.draw_detail(focus)

    def draw_detail(self, focus: np.ndarray) -> None:
        """The fine scans around ``focus`` (world xyz), in place of those drawn before."""
        t = time.perf_counter()
        with self.lock, self.client.atomic():
            n = self.clouds.draw_detail(focus, self.map_poses(), not self._inspecting())
        self.app.note(f"detail {n} points")
        self.app.record("detail_sent", time.perf_counter() - t)

    def _inspecting(self) -> bool:
        """Whether the map is hidden for the open pair."""
        return self.selected is not None and not self.map_with_pair.value

    def _frame_map(self) -> None:
        """Camera across the long side of the map, looking down obliquely, the whole map in view."""
        lo, hi = self.app.map_box(self.map_poses())
        centre = (lo + hi) / 2
        centre[2] = self.app.height_range[0]
        corners = np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])]) - centre[:2]
        pos = self.map_poses()[:, :2, 3] - centre[:2]
        major = np.linalg.svd(pos, full_matrices=False)[2][0] if len(pos) > 2 else np.array([1.0, 0.0])
        length = float(np.ptp(corners @ major)) + 10.0
        side = np.array([major[1], -major[0]])  # look across the long axis, so it lies across the screen
        self.client.camera.far = 20.0 * length
        self._look(centre, centre + np.r_[side * 0.32 * length, 0.55 * length])

    def _look(self, at: np.ndarray, eye: np.ndarray) -> None:
        self.client.camera.position = eye  # moves look_at along: set it after
        self.client.camera.look_at = at

    def frame(self, points: np.ndarray, distance: float) -> None:
        """Camera looking at the centre of world points from an oblique view at the given distance."""
        centre = np.asarray(points, np.float64).reshape(-1, 3).mean(0)
        self._look(centre, centre + np.array([-0.35, -0.6, 0.72]) * distance)

    def _filters(self) -> dict:
        classes = {k for k, cb in enumerate(self.class_boxes) if cb.value}
        kinds = {kind for kind, cb in self.kind_boxes.items() if cb.value}
        return {"classes": None if len(classes) == N_CLASSES else classes, "min_confidence": float(self.min_conf.value),
                "kinds": None if len(kinds) == len(self.kind_boxes) else kinds,
                "reviewed": REVIEWED[self.reviewed_dd.value], "suspects": SUSPECTS[self.suspects_dd.value]}  # fmt: skip

    def _edge_geometry(self, poses: np.ndarray):
        """Instances (wxyz, position, scale, colour) of the edges through the filters, while a pair is open those
        near it; sets the queue."""
        states = list(self.review.states)
        self.queue = self.review.queue(**self._filters())
        self.visible_edges = list(self.queue)
        if self.selected is not None and self.queue:
            e = states[self.selected].edge
            ends = np.array([states[k].edge.key for k in self.queue])
            near = near_pair(ends, poses, (e.target, e.source), INSPECT_RADIUS_M, INSPECT_EDGES)
            self.visible_edges = [self.queue[i] for i in near]
        ks = self.visible_edges or [0]  # a batch needs one instance: a vanishing one when the filters hide all
        pos = poses[:, :3, 3]
        starts = pos[[states[k].edge.target for k in ks]]
        ends = pos[[states[k].edge.source for k in ks]]
        scale = self.app.edge_scale * (INSPECT_SCALE if self.selected is not None else 1.0)
        radius = scale * np.array(
            [EDGE_RADIUS["rejected" if not states[k].active else states[k].edge.kind] for k in ks]
        )
        radius = np.maximum(radius, 2.5 * AXES_RADIUS_M)  # the poses' red x axes stay inside the tubes
        colours = np.array([REJECTED_COLOR if not states[k].active else SUSPECT_COLOR if self.review.fact_blind(k)
                            else INSUFFICIENT_COLOR if states[k].unscorable
                            else class_color(_cls(states[k].prediction)) for k in ks], np.uint8)  # fmt: skip
        wxyz, p, s = edge_instances(starts, ends, radius)
        if not self.visible_edges:
            s = np.full_like(s, 1e-6)
        return wxyz, p, s, colours

    def refresh(self) -> None:
        """Repaint from the shared Review: poses, colours, edges, queue, history buttons, the pair panel."""
        if self.closed:
            return
        t = time.perf_counter()
        with self.lock, self.client.atomic():
            poses = self.map_poses()
            self.clouds.update(poses, not self._inspecting())
            wx, pos = batched_wxyz_position(poses)
            self.axes.batched_wxyzs, self.axes.batched_positions = wx, pos
            self.axes.visible = bool(self.show_axes.value)
            self._update_edges(poses)
            self._update_queue()
            self._update_history_buttons()
            self.pair.refresh()
            self.export.refresh()
        self.app.record("refresh_sent", time.perf_counter() - t)

    def _update_edges(self, poses: np.ndarray) -> None:
        """Edge tubes through the filters (the queue is refreshed with them), and the selected edge's halo."""
        wxyz, p, s, colours = self._edge_geometry(poses)
        self.edges.batched_wxyzs, self.edges.batched_positions = wxyz, p
        self.edges.batched_scales, self.edges.batched_colors = s, colours
        if self.selected is None:
            self.highlight.visible = False
            return
        e = self.review.states[self.selected].edge
        wxyz, p, s = edge_instances(poses[e.target, :3, 3], poses[e.source, :3, 3], 0.6)
        self.highlight.batched_wxyzs, self.highlight.batched_positions, self.highlight.batched_scales = wxyz, p, s
        self.highlight.visible = True

    def _update_queue(self) -> None:
        r, q = self.review, self.queue
        listed = [(n, k) for n, k in enumerate(q) if n < QUEUE_LISTED or k == self.selected]
        labels = [queue_label(n, k, r) for n, k in listed]
        self._label_edge = dict(zip(labels, (k for _, k in listed)))
        current = next((lab for lab, k in self._label_edge.items() if k == self.selected), NO_CHOICE)
        self.queue_dd.options = (NO_CHOICE, *labels)
        self.queue_dd.value = current
        n_flagged = sum(1 for k in q if flagged(r.states[k].prediction))
        n_other = sum(1 for k in q if r.flags(k) and not flagged(r.states[k].prediction))
        rows = [f"| {n + 1} | {r.states[k].edge.target}→{r.states[k].edge.source} | {r.states[k].edge.kind} | "
                f"{_cell(r.states[k])} | {' '.join(f for f in r.flags(k) if f != 'fact')} | "
                f"{r.states[k].status} |" for n, k in enumerate(q[:6])]  # fmt: skip
        self.queue_md.content = (
            f"{len(q)} edges through the filters, {n_flagged} flagged by FACT (I3–I4) and {n_other} by the graph's "
            "evidence only, worst first (FACT and evidence together)"
            + (
                f"; the first {QUEUE_LISTED} in the list, Next and Previous walk them all"
                if len(q) > QUEUE_LISTED
                else ""
            )
            + "\n\n"
            "| # | edge | kind | class · P(≥I3) · H | evidence | status |\n|---|---|---|---|---|---|\n"
            + "\n".join(rows)
        )

    # ---- events ------------------------------------------------------------------------------------
    def _edge_clicked(self, event) -> None:
        i = event.instance_index
        if i is not None and 0 <= i < len(self.visible_edges):
            self.select(self.visible_edges[i])

    def _queue_chosen(self, event) -> None:
        if event.client is None:  # our own assignment
            return
        k = self._label_edge.get(self.queue_dd.value)
        if k is not None and k != self.selected:
            self.select(k)

    def step(self, d: int) -> None:
        """Select the next (d=+1) or previous (d=-1) edge of the queue."""
        if not self.queue:
            return
        if self.selected in self.queue:
            n = (self.queue.index(self.selected) + d) % len(self.queue)
        else:
            n = 0 if d > 0 else len(self.queue) - 1
        self.select(self.queue[n])

    def select(self, k: int | None) -> None:
        """Open edge k in the pair panel (None closes it)."""
        t = time.perf_counter()
        with self.lock, self.client.atomic():
            self.selected = k
            self.pair.open(k)
            poses = self.map_poses()
            self.clouds.set_visible(not self._inspecting())
            self._update_edges(poses)
            self._update_queue()
        self.client.flush()
        if k is not None:
            self.app.record("select_to_pair_sent", time.perf_counter() - t)
            self.app.load_model()  # a fix may follow: the model loads while the expert looks

    def _update_history_buttons(self) -> None:
        """Undo / Redo enabled as the shared history allows, each saying what it would do (and whose edit)."""
        for btn, target, keys in ((self.undo_btn, self.review.undo_target, "Ctrl+Z"),
                                  (self.redo_btn, self.review.redo_target, "Ctrl+Shift+Z")):  # fmt: skip
            btn.disabled = target is None
            btn.hint = keys if target is None else f"{keys}: {_describe(target, self.cid)}"

    def history(self, what: str) -> None:
        """Undo or redo (shared by every tab), then re-score what moved; the tab whose edit it was is told."""
        with self.review.lock:  # the target read and the step taken together, whatever the other tabs do
            target = self.review.undo_target if what == "undo" else self.review.redo_target
            entry = self.review.undo(client=self.cid) if what == "undo" else self.review.redo(client=self.cid)
        if entry is None:
            self.client.add_notification(f"Nothing to {what}", "", auto_close_seconds=3.0)
            return
        if target is not None and target.client and target.client != self.cid:
            for v in self.app.all_views():
                if v.cid == target.client:
                    v.client.add_notification(f"Your edit was {'undone' if what == 'undo' else 'redone'} in another tab",
                                              _describe(target, v.cid), auto_close_seconds=8.0)  # fmt: skip
        self.app.request_rescore()


def _describe(entry, cid: str) -> str:
    """An entry for a person: its action and edges, and whose it was (this tab, another, or an earlier session)."""
    run = cid.partition("@")[2]
    if entry.client == cid:
        who = "this tab"
    elif run and entry.client.endswith("@" + run):
        who = f"another tab, {entry.client.partition('@')[0]}"
    else:
        who = "an earlier session"
    return " ".join(x for x in (entry.action, entry.edges_text, f"({who})") if x)


def _cls(p: EdgePrediction | None) -> int | None:
    return None if p is None else p.predicted_class


def _cell(s) -> str:
    """The queue's class cell of an edge state."""
    p = s.prediction
    return s.verdict_label if p is None else f"I{p.predicted_class} · {p.p_bad:.2f} · {p.entropy:.2f}"
