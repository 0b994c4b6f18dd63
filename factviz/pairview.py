"""The pair inspector and its fixes, in one tab: both scans, diagnostics, snap gizmo, re-registration, apply.

The pair is drawn in the target's frame, placed by the map: ``/pair`` sits at the target's pose, the
source hangs under a transform gizmo ``/pair/src`` whose local pose is the edge's T_i_j, so dragging
moves it in the browser without a round trip; the release re-scores it here.
"""

from __future__ import annotations

import math
import time

import numpy as np

from fact.errors import INSUFFICIENT, FactError
from fact.geometry import from_xyz_rpy, pcr_class, to_xyz_rpy
from fact.verdicts import EdgePrediction
from factviz.draw import (
    EVIDENCE,
    FILTERED_COLOR,
    SOURCE_COLOR,
    TARGET_COLOR,
    colorbar_html,
    colormap,
    covisibility_colours,
    evidence_values,
    probability_bars_html,
    value_range,
    wxyz_position,
)
from factviz.review import Conflict, Proposal
from factviz.worker import LatestWorker

PAIR_POINT_M = 0.07
EVIDENCE_POINT_M = 0.3
GIZMO_SCALE = 8.0
NUMBER_DEBOUNCE_S = 0.25  # typing in the fields: score once the typing pauses
AXES = (
    ("x", "m", 0.01),
    ("y", "m", 0.01),
    ("z", "m", 0.01),
    ("roll", "°", 0.1),
    ("pitch", "°", 0.1),
    ("yaw", "°", 0.1),
)
DIGITS = {"m": 3, "°": 2}  # typed precision, finer than the arrows' steps
STARTS = ("current estimate", "snapped pose")


def _T_of(wxyz, position) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    w, x, y, z = (float(v) for v in wxyz)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    T[:3, 3] = np.asarray(position, np.float64)
    return T


def _pale(rgb: np.ndarray) -> np.ndarray:
    return (0.35 * rgb.astype(np.float64) + 165.0).astype(np.uint8)


def _describe(p: EdgePrediction | None) -> str:
    return "unscored" if p is None else f"I{p.predicted_class}"


def evidence_lines(ev) -> list[str]:
    """The evidence beyond FACT on an edge (a fact.triage.Evidence): its registration's drift, how far the map
    moves it, the motion it implies, the loops through it."""
    from fact.triage import DRIFT_M, MAP_MOVE_M, MAX_TIED, pair_flags

    out, kin, cyc = [], ev.kinematics, ev.cycles
    if ev.drift_m is not None:
        line = f"Re-registration from this estimate moves it {ev.drift_m:.2f} m"
        out.append(f"⚠ **Registration not converged** · {line}" if ev.drift_m >= DRIFT_M else line)
    if ev.map_m is not None:
        line = f"The map solved with its loops moves it {ev.map_m:.2f} m"
        if ev.map_m >= MAP_MOVE_M and kin is not None and kin.speed_agrees:
            line += "; the measured speed confirms its distance"
        out.append(f"⚠ **The loops disagree** · {line}" if "map" in pair_flags(ev) else line)
    if kin is not None:
        acc = "" if kin.acceleration is None else f", {kin.acceleration:.1f} m/s² off its neighbours"
        measured = "" if kin.measured_speed is None else f" (measured {kin.measured_speed:.2f})"
        line = (f"Motion ({kin.time_source}, {kin.dt:.2f} s): {kin.speed:.2f} m/s{measured}{acc}, "
                f"yaw {kin.yaw_rate:.2f} rad/s, lateral {kin.lateral_acceleration:.1f} m/s²")  # fmt: skip
        if kin.implausible and kin.worst == "measured_speed":
            line = f"⚠ **Off the measured speed**: {kin.ratio:.1f}x its tolerance · " + line
        elif kin.implausible:
            line = (
                f"⚠ **Implausible motion**: {kin.worst.replace('_', ' ')} {kin.ratio:.1f}x the vehicle's limit · "
                + line
            )
        out.append(line)
    if cyc is not None and cyc.cycles:
        own = "" if cyc.residual_m is None else f"; its own cycle closes to {cyc.residual_m:.2f} m"
        line = (f"Loops: {cyc.cycles} cycles through it, {cyc.inconsistent} inconsistent (smallest residual "
                f"{cyc.min_residual_m:.2f} m){own}")  # fmt: skip
        if cyc.suspect and cyc.tied <= MAX_TIED:
            line = f"⚠ **Loops point here** (one of {cyc.tied}) · " + line
        elif cyc.suspect:  # too many to accuse any one (fact.triage): the map line above says more
            line += f"; they implicate a stretch of {cyc.tied} edges, this one among them"
        out.append(line)
    return out


def _candidate_row(v) -> str:
    """One row of the candidates table: a fact.repair.Verdict."""
    c, p = v.candidate, v.prediction
    source = c.source + "".join(f" = {o}" for o in c.also_from)
    if p is None:
        return f"| {source} | unscored | | | {c.fitness:.3f} |"
    return f"| {source} | I{p.predicted_class} | {p.error_text} | {p.p_bad:.2f} | {c.fitness:.3f} |"


class PairPanel:
    """Inspector and fixing panel of one tab."""

    def __init__(self, view):
        self.view, self.app, self.review, self.client = view, view.app, view.review, view.client
        self.k: int | None = None
        self.revision = -1
        self.T = np.eye(4)
        self.features = None  # PairFeatures of self.T, computed on demand
        self.proposal: Proposal | None = None
        self._mine = False
        self._token = 0
        self._last_numbers = 0.0
        self.worker = LatestWorker(self.app.spawn, self.client, name=f"factviz-pair-{self.client.client_id}")
        self._build_gui()

    # ---- GUI ---------------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.client.gui
        self.edge_folder = gui.add_folder("Edge", visible=False)
        with self.edge_folder:
            self.header_md = gui.add_markdown("")
            self.probs_html = gui.add_html("")
            self.stats_md = gui.add_markdown("")
            self.covis_cb = gui.add_checkbox(
                "Colour by co-visibility", False, hint="grey: removed by the filter; teal: left out as moving"
            )
            self.evidence_cb = gui.add_checkbox("Misalignment evidence", False, hint="sampled points")
            self.evidence_dd = gui.add_dropdown(
                "Evidence", tuple(EVIDENCE.values()), initial_value=EVIDENCE["sinkhorn"]
            )
            self.diag_md = gui.add_markdown("")
            self.accept_btn = gui.add_button("Accept edge", icon="check", hint="hotkey A", color="green")
            self.reject_btn = gui.add_button("Reject loop closure", icon="x", color="red")
            self.close_btn = gui.add_button("Close pair", hint="Esc")
        self.fix_folder = gui.add_folder("Fix", visible=False)
        with self.fix_folder:
            self.snap_cb = gui.add_checkbox("Snap gizmo", False, hint="drag the source scan; release to re-score")
            self.numbers = {name: gui.add_number(f"{name} ({unit})", 0.0, step=step) for name, unit, step in AXES}
            for (_, unit, _), h in zip(AXES, self.numbers.values()):
                h.precision = DIGITS[unit]
            self.method_dd = gui.add_dropdown("Method", ("gicp", "icp_p2l"), initial_value="gicp")
            self.start_dd = gui.add_dropdown("Start from", STARTS, initial_value=STARTS[0])
            self.rereg_btn = gui.add_button("Re-register", icon="refresh")
            self.repair_btn = gui.add_button("Repair (candidate search)", icon="wand",
                                             hint="current, motion model, map and global registration, judged by FACT")  # fmt: skip
            self.proposal_md = gui.add_markdown("")
            self.apply_btn = gui.add_button("Apply", icon="check", disabled=True, color="blue")
            self.cancel_btn = gui.add_button("Cancel", disabled=True)
        for cb in (self.covis_cb, self.evidence_cb, self.evidence_dd):
            cb.on_update(lambda e: self._toggle() if e.client is not None else None)
        self.snap_cb.on_update(lambda e: self._set_snap(bool(self.snap_cb.value)) if e.client is not None else None)
        for h in self.numbers.values():
            h.on_update(self._number_changed)
        self.accept_btn.on_click(lambda e: self.accept())
        self.reject_btn.on_click(lambda e: self.reject())
        self.close_btn.on_click(lambda e: self.view.select(None))
        self.rereg_btn.on_click(lambda e: self.reregister())
        self.repair_btn.on_click(lambda e: self.repair())
        self.apply_btn.on_click(lambda e: self.apply())
        self.cancel_btn.on_click(lambda e: self.cancel())

    # ---- opening and drawing -----------------------------------------------------------------------
    def open(self, k: int | None) -> None:
        """Show edge k (None: close the pair)."""
        self._token += 1
        self.k, self.proposal, self.features = k, None, None
        self.edge_folder.visible = self.fix_folder.visible = k is not None
        if k is None:
            self.client.scene.remove_by_name("/pair")
            self.view.colorbar.visible = False
            return
        s = self.review.states[k]
        self.revision, self.T = s.revision, s.edge.T.copy()
        scans = self.review.scene.scans
        self.tgt, self.src = scans[s.edge.target].points, scans[s.edge.source].points
        sc = self.client.scene
        wxyz, pos = wxyz_position(self.view.map_poses()[s.edge.target])
        self.frame_node = sc.add_frame("/pair", show_axes=False, wxyz=wxyz, position=pos)
        self.tgt_node = sc.add_point_cloud("/pair/target", self.tgt[:, :3], TARGET_COLOR, point_size=PAIR_POINT_M,
                                           precision="float32", point_shading="flat")  # fmt: skip
        gw, gp = wxyz_position(self.T)
        self.gizmo = sc.add_transform_controls("/pair/src", scale=GIZMO_SCALE, wxyz=gw, position=gp, depth_test=False)
        self.gizmo.on_update(self._dragged)
        self.src_node = sc.add_point_cloud("/pair/src/points", self.src[:, :3], SOURCE_COLOR, point_size=PAIR_POINT_M,
                                           precision="float32", point_shading="flat")  # fmt: skip
        self.evidence_node = sc.add_point_cloud("/pair/evidence", np.zeros((1, 3), np.float32), FILTERED_COLOR,
                                                point_size=EVIDENCE_POINT_M, precision="float32", visible=False)  # fmt: skip
        self._set_snap(bool(self.snap_cb.value))
        self._show_numbers(self.T)
        self._texts()
        self._show_proposal()
        self._recolour()
        T_w = self.view.map_poses()[s.edge.target]
        ends = np.stack([T_w[:3, 3], (T_w @ self.T)[:3, 3]])
        self.view.frame(ends, max(28.0, 3.0 * float(np.linalg.norm(ends[1] - ends[0]))))
        if self.covis_cb.value or self.evidence_cb.value:
            self._diagnose()

    def refresh(self) -> None:
        """Follow the shared state: the edge changed (here or in another tab), or the map moved the pair."""
        if self.k is None:
            return
        s = self.review.states[self.k]
        if s.revision != self.revision:
            if not self._mine and self.proposal is not None:
                self.client.add_notification("Edge changed in another tab", "Your proposal was dropped; look again.",
                                             auto_close_seconds=8.0, color="yellow")  # fmt: skip
            self._mine, self.revision, self.T = False, s.revision, s.edge.T.copy()
            self._token += 1
            self.proposal, self.features = None, None
            self.gizmo.wxyz, self.gizmo.position = wxyz_position(self.T)
            self._show_numbers(self.T)
            self._show_proposal()
            self._recolour()
            if self.covis_cb.value or self.evidence_cb.value:
                self._diagnose()
        self.frame_node.wxyz, self.frame_node.position = wxyz_position(self.view.map_poses()[s.edge.target])
        self._texts()

    def _texts(self) -> None:
        s = self.review.states[self.k]
        e, p = s.edge, s.prediction
        still = " · still flagged" if s.still_flagged else ""
        self.header_md.content = (f"**Edge {e.target}→{e.source}** · {e.kind} · {s.status}{still} · "
                                  f"revision {s.revision}")  # fmt: skip
        self.probs_html.content = probability_bars_html(p.probabilities if p else [0.0] * 5,
                                                        title="P(class) of its measurement" + ("" if p else f": {s.verdict_label}"))  # fmt: skip
        lines = []
        if s.unscorable:
            lines.append(f"**{INSUFFICIENT.capitalize()}**: {s.unscorable}. FACT does not judge this pair; its "
                         "registration and the graph's evidence below still can")  # fmt: skip
        if p is not None:
            lines.append(f"Estimated ε **{p.error_text}** (class I{p.predicted_class}) · "
                         f"P(≥I3) {p.p_bad:.2f} · entropy {p.entropy:.2f}")  # fmt: skip
        if s.map_prediction is not None:
            lines.append(f"As the map now places it: I{s.map_prediction.predicted_class}, "
                         f"ε̂ {s.map_prediction.error_text}")  # fmt: skip
        c = self.review.constraint(self.k)
        if c.weak:
            axis = ", ".join(f"{x:.2f}" for x in c.axis)
            lines.append(f"⚠ **Weakly constrained** along ({axis}) in scan {e.target}'s frame (share {c.share:.3f}): "
                         "a slide along it looks aligned to FACT, and its registration may stop at a wrong "
                         "optimum; the loops, the motion and re-registration below can tell")  # fmt: skip
        lines += evidence_lines(self.review.evidence(self.k))
        eps = self.review.true_epsilon(self.k)
        if eps is not None:
            lines.append(f"**Ground truth (simulation only):** true ε {eps:.3f} m → class I{pcr_class(eps)}")
        self.stats_md.content = "  \n".join(lines)
        self.reject_btn.disabled = e.kind != "loop" or not s.active

    def _set_snap(self, on: bool) -> None:
        self.gizmo.disable_axes = self.gizmo.disable_sliders = self.gizmo.disable_rotations = not on
        self.gizmo.opacity = 1.0 if on else 0.0

    def _show_numbers(self, T: np.ndarray) -> None:
        x, y, z, roll, pitch, yaw = to_xyz_rpy(T)
        for name, v in zip(self.numbers, (x, y, z, math.degrees(roll), math.degrees(pitch), math.degrees(yaw))):
            self.numbers[name].value = round(float(v), 4)

    def _gizmo_T(self) -> np.ndarray:
        return _T_of(self.gizmo.wxyz, self.gizmo.position)

    # ---- colouring ---------------------------------------------------------------------------------
    def _shown_features(self):
        if self.proposal is not None and self.proposal.features is not None:
            return self.proposal.features
        return self.features

    def _toggle(self) -> None:
        if (self.covis_cb.value or self.evidence_cb.value) and self._shown_features() is None:
            self._diagnose()
        self._recolour()

    def _recolour(self) -> None:
        f = self._shown_features()
        bar = self.view.colorbar
        if self.covis_cb.value and f is not None:
            self.tgt_node.colors = covisibility_colours(len(self.tgt), f.kept0, f.covisible0, f.score0, f.moving0)
            self.src_node.colors = covisibility_colours(len(self.src), f.kept1, f.covisible1, f.score1, f.moving1)
            title = "Co-visibility score (seen from the other sensor)"
            bar.content, bar.visible = colorbar_html(0.0, 1.0, title, moving=f.moving0 is not None), True
        else:
            dim = self.evidence_cb.value and f is not None  # pale pair colours under the evidence
            self.tgt_node.colors = np.tile(_pale(TARGET_COLOR) if dim else TARGET_COLOR, (len(self.tgt), 1))
            self.src_node.colors = np.tile(_pale(SOURCE_COLOR) if dim else SOURCE_COLOR, (len(self.src), 1))
            bar.visible = False
        if self.evidence_cb.value and f is not None:
            kind = next(k for k, v in EVIDENCE.items() if v == self.evidence_dd.value)
            values = evidence_values(f.features, kind)
            lo, hi = value_range(values)
            self.evidence_node.points = np.ascontiguousarray(f.coords, np.float32)
            self.evidence_node.colors = colormap(values, lo, hi, "heat")
            self.evidence_node.visible = True
            if not self.covis_cb.value:
                bar.content, bar.visible = colorbar_html(lo, hi, f"Misalignment evidence: {EVIDENCE[kind]}"), True
        else:
            self.evidence_node.visible = False
        if (self.covis_cb.value or self.evidence_cb.value) and f is None:
            self.diag_md.content = "_computing co-visibility and features…_"

    def _diagnose(self) -> None:
        """Features of the current measurement in the background, then recolour (if still current)."""
        token, k, T = self._token, self.k, self.T.copy()
        self.diag_md.content = "_computing co-visibility and features…_"

        def job() -> None:
            if token != self._token:
                return
            if self.review.predictor is None:
                self.diag_md.content = "no diagnostics: no model loaded"
                return
            t = time.perf_counter()
            try:
                f = self.review.predictor.features(self.tgt, self.src, T, self.review.scene.sensor)
            except FactError as exc:
                self.diag_md.content = f"no diagnostics: {exc}"
                return
            if token == self._token and k == self.k:
                self.features = f
                n0, n1 = int(f.covisible0.sum()), int(f.covisible1.sum())
                moved = "" if f.moving0 is None else f"; {int(f.moving0.sum())} and {int(f.moving1.sum())} moving"
                self.diag_md.content = (f"Co-visible: target {n0} of {len(f.kept0)}, source {n1} of {len(f.kept1)} "
                                        f"points{moved} ({time.perf_counter() - t:.1f} s)")  # fmt: skip
                with self.view.lock, self.client.atomic():
                    self._recolour()

        self.worker.submit(job)

    # ---- fixing ------------------------------------------------------------------------------------
    def _dragged(self, event) -> None:
        if event.phase == "update" and time.perf_counter() - self._last_numbers > 0.1:
            self._last_numbers = time.perf_counter()
            self._show_numbers(self._gizmo_T())
        elif event.phase == "end":
            self._show_numbers(self._gizmo_T())
            self.snap(self._gizmo_T(), time.perf_counter())

    def _number_changed(self, event) -> None:
        if event.client is None or self.k is None:  # our own assignment
            return
        v = {name: float(h.value) for name, h in self.numbers.items()}
        T = from_xyz_rpy(v["x"], v["y"], v["z"], *(math.radians(v[a]) for a in ("roll", "pitch", "yaw")))
        self.gizmo.wxyz, self.gizmo.position = wxyz_position(T)
        self.snap(T, time.perf_counter(), delay=NUMBER_DEBOUNCE_S)

    def snap(self, T: np.ndarray, t0: float, delay: float = 0.0) -> None:
        """Score a hand-placed T in the background and show it as the proposal."""
        self._token += 1
        token, k = self._token, self.k
        self.proposal = None
        self.proposal_md.content = "_scoring the snapped pose…_"
        self.apply_btn.disabled = self.cancel_btn.disabled = True

        def job() -> None:
            time.sleep(delay)
            if token != self._token:
                return
            with self.app.interactive():
                p = self.review.propose_snap(k, T)
            if token == self._token:
                self._offer(p)
                self.app.record("snap_release_to_score_shown", time.perf_counter() - t0)

        self.worker.submit(job)

    def reregister(self) -> None:
        """Re-register the pair (from the estimate or the snapped pose) in the background; show it as the proposal."""
        self._token += 1
        token, k = self._token, self.k
        init = self._gizmo_T() if self.start_dd.value == "snapped pose" else None
        method = self.method_dd.value
        self.proposal_md.content = f"_re-registering with {method}…_"
        self.apply_btn.disabled = self.cancel_btn.disabled = True

        def job() -> None:
            t = time.perf_counter()
            with self.app.interactive():
                p = self.review.propose_reregister(k, method, init)
            if token == self._token:
                self._offer(p, move=True)
                self.app.record("reregister", time.perf_counter() - t)

        self.worker.submit(job)

    def repair(self) -> None:
        """The candidate search (fact.repair) in the background; its best candidate becomes the proposal."""
        self._token += 1
        token, k = self._token, self.k
        self.proposal_md.content = "_searching repair candidates (current, motion model, map, global)…_"
        self.apply_btn.disabled = self.cancel_btn.disabled = True

        def job() -> None:
            t = time.perf_counter()
            with self.app.interactive():
                p = self.review.propose_repair(k)
            if token == self._token:
                self._offer(p, move=True)
                self.app.record("repair", time.perf_counter() - t)

        self.worker.submit(job)

    def _offer(self, p: Proposal, move: bool = False) -> None:
        """Show a scored proposal (``move``: put the source where it proposes)."""
        with self.view.lock, self.client.atomic():
            if move:
                self.gizmo.wxyz, self.gizmo.position = wxyz_position(p.T)
                self._show_numbers(p.T)
            self.proposal = p
            self._show_proposal()
            self._recolour()

    def _show_proposal(self) -> None:
        p = self.proposal
        self.apply_btn.disabled = self.cancel_btn.disabled = p is None
        if p is None:
            self.proposal_md.content = "No proposal: drag the source (snap gizmo), nudge the numbers or re-register."
            return
        now = self.review.states[p.index].prediction
        rows = [("class", _describe(now), _describe(p.prediction))]
        if now is not None and p.prediction is not None:
            rows += [("P(≥I3)", f"{now.p_bad:.2f}", f"{p.prediction.p_bad:.2f}"),
                     ("est. ε", now.error_text, p.prediction.error_text)]  # fmt: skip
        if p.fitness_before is not None:
            rows.append((f"fitness ({p.method})", f"{p.fitness_before:.3f}", f"{p.fitness_after:.3f}"))
        eps0, eps1 = self.review.true_epsilon(p.index), self.review.true_epsilon(p.index, p.T)
        if eps0 is not None:
            rows.append(
                ("true ε (ground truth)", f"{eps0:.3f} m I{pcr_class(eps0)}", f"{eps1:.3f} m I{pcr_class(eps1)}")
            )
        if p.error:
            rows.append(("not scored", "", p.error))
        table = "\n".join(f"| {a} | {b} | **{c}** |" for a, b, c in rows)
        verdict = "FACT: **better**" if p.improves else "FACT: ⚠ **no improvement**: applying needs 'Apply anyway'"
        text = f"**Proposal: {p.action}** (not applied yet) · {verdict}\n\n| | now | proposed |\n|---|---|---|\n{table}"
        if p.candidates:
            text += (
                "\n\n**Candidates considered** (best first)\n\n| from | class | est. ε | P(≥I3) | fitness |\n"
                + "|---|---|---|---|---|\n"
                + "\n".join(_candidate_row(v) for v in p.candidates)
            )
        if p.note:
            text += f"\n\n{p.note}"
        self.proposal_md.content = text
        self.apply_btn.label = "Apply" if p.improves else "Apply anyway"
        self.apply_btn.color = "blue" if p.improves else "orange"

    def apply(self) -> None:
        """Make the proposal the edge's measurement (refused if another tab changed the edge meanwhile)."""
        if self.proposal is not None:
            p = self.proposal  # 'Apply anyway' (shown when FACT sees no improvement) is the confirmation
            self._act(lambda: self.review.apply(p, client=self.view.cid, confirm=not p.improves), "apply")

    def cancel(self) -> None:
        self._token += 1
        self.proposal = None
        self.gizmo.wxyz, self.gizmo.position = wxyz_position(self.T)
        self._show_numbers(self.T)
        self._show_proposal()
        self._recolour()

    def accept(self) -> None:
        if self.k is not None:
            k, rev = self.k, self.revision
            self._act(lambda: self.review.accept(k, client=self.view.cid, revision=rev), "accept")

    def reject(self) -> None:
        if self.k is not None:
            k, rev = self.k, self.revision
            self._act(lambda: self.review.reject(k, client=self.view.cid, revision=rev), "reject")

    def _act(self, action, what: str) -> None:
        """Run a Review action; a conflict or a refusal becomes a notification; then re-score what moved."""
        self._mine = True
        try:
            action()
        except Conflict as exc:
            self._mine = False
            self.client.add_notification("Changed in another tab", str(exc), auto_close_seconds=8.0, color="yellow")
            self.view.select(self.k)
            return
        except FactError as exc:
            self._mine = False
            self.client.add_notification(f"Cannot {what}", str(exc), auto_close_seconds=8.0, color="red")
            return
        self.app.request_rescore()
