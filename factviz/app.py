"""The viser app: one server and one shared Review, a view per browser tab; it draws and forwards events only.

Threads: viser runs callbacks in its pool; whole-scene predictions and re-scoring
run in background threads; a redraw thread repaints every tab after each change of the Review
(its listeners may fire from any thread, so the listener only wakes the redraw thread).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from fact.errors import FactError
from fact.predict import Predictor, Stopped, stop_feature_workers
from factviz.lock import SceneLock
from factviz.overview import BROWSER_POINTS, MAP_SHARE, Overview, load_map_level, load_overview, n_points
from factviz.review import Review, flagged


def _process_start() -> float:
    """The process's start on the perf_counter clock (Linux: /proc; elsewhere this module's import)."""
    now = time.perf_counter()
    try:
        ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])  # field 22: starttime
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return now - max(0.0, uptime - ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return now


START = _process_start()  # startup times (startup_to_map_sent) are measured from here
PREDICT_CHUNK = 8  # edges scored between writes of predictions.json: a stopped server resumes from the last
MODEL_WARMUP_S = 30.0  # after the first tab's map is sent, the model loads (factviz opens and draws without it)


class Closing(Exception):
    """Raised in a background job when the server closes: the job ends quietly."""


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def log(msg: str) -> None:
    """One line on stderr, flushed (the browser test reads the timings from it)."""
    print(f"factviz: {msg}", file=sys.stderr, flush=True)


def world_sample(overview: Overview, poses: np.ndarray, n: int = 200_000) -> np.ndarray:
    """About n overview points in world coordinates (for colour ranges and framing)."""
    step = max(1, sum(len(p) for p in overview.points) // n)
    parts = [p[::step].astype(np.float64) @ T[:3, :3].T + T[:3, 3] for p, T in zip(overview.points, poses)]
    return np.concatenate(parts) if parts else np.zeros((1, 3))


def height_range(world: np.ndarray) -> tuple[float, float]:
    """2nd and 98th percentile of world heights (the height colormap's range)."""
    lo, hi = np.percentile(world[:, 2], [2, 98])
    return float(lo), float(max(hi, lo + 1.0))


class ViewerApp:
    """The server, the shared review and the per-tab views."""

    def __init__(self, review: Review, server, *, overview: Overview | None = None, points: int = BROWSER_POINTS):
        """``server``: a viser server already listening (serve() starts it before the scene is read, Opening: the
        browser loads its page meanwhile)."""
        from factviz.view import ClientView

        self.review = review
        # the scans' fine overview, and the whole map's level: the fine one shared, or coarser for a big map whose
        # scans near the camera are then drawn fine beside it (factviz.overview)
        if points < 10_000:
            raise FactError(f"the browser needs at least 10,000 points for a map, not {points}")
        self.fine = load_overview(review.root, review.scene.scans) if overview is None else overview
        budget = int(points * MAP_SHARE)
        self.overview = load_map_level(review.root, self.fine, review.poses, budget) if overview is None else overview
        self.lod = self.overview.voxel_m > self.fine.voxel_m
        self.detail_points = points - n_points(self.overview)  # left for the fine scans near the focus
        if self.lod:
            log(
                f"map level {self.overview.voxel_m:.1f} m voxels ({n_points(self.overview)} points),"
                f" fine scans near the camera at {self.fine.voxel_m:.1f} m"
            )
        self.height_range = height_range(world_sample(self.overview, review.poses))
        pos = review.poses[:, :3, 3]
        self.edge_scale = float(np.clip(0.004 * np.ptp(pos[:, :2], axis=0).max(initial=0.0), 0.25, 1.5))
        self.views: dict[int, ClientView] = {}
        self.progress_state: tuple[str, float] | None = None
        self.timings: dict[str, list[float]] = {}
        self._dirty = threading.Event()
        self._rescoring = threading.Lock()
        self._interactive = 0  # snaps and re-registrations running: background re-scoring yields to them
        self._views_lock = threading.Lock()
        review.listeners.append(lambda _r: self._dirty.set())
        self.lock: SceneLock | None = None  # the scene's, when serve() opened it
        self.started = time.strftime("%Y-%m-%dT%H:%M:%S")  # this server's start: part of every tab's id
        self._closing = threading.Event()
        self._jobs: list[threading.Thread] = []
        self._model_job: threading.Thread | None = None  # load_model's
        self._model_lock = threading.Lock()
        self.server = server
        self._light_scene()
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self._view_cls = ClientView
        threading.Thread(target=self._redraw_loop, name="factviz-redraw", daemon=True).start()
        if review.predictor is not None and (review.unscored or review.affected):
            self.spawn(self._resume, name="factviz-predict")

    def map_box(self, poses: np.ndarray) -> np.ndarray:
        """(2,3) corners of the box where most of the map lies (3rd to 97th percentile) with these poses."""
        return np.percentile(world_sample(self.overview, poses, 50_000), [3, 97], axis=0)

    def _light_scene(self) -> None:
        """Plain light (no environment map, no shadows), so meshes keep the legend's class colours."""
        sc = self.server.scene
        sc.configure_default_lights(False, False)
        sc.configure_environment_map(None)
        sc.add_light_ambient("/light/ambient", intensity=1.4)
        sc.add_light_directional("/light/sun", intensity=0.5, wxyz=(0.92, 0.2, 0.3, 0.0))

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    # ---- background work ---------------------------------------------------------------------------
    def spawn(self, fn: Callable[[], None], *, name: str = "factviz-job", client=None) -> threading.Thread:
        """Run fn in a daemon thread; a FactError becomes a notification (to ``client`` or every tab)."""

        def run() -> None:
            try:
                fn()
            except (Closing, Stopped):  # the server is closing
                pass
            except FactError as exc:
                self.notify("Could not do that", str(exc), client=client, color="red")
            except Exception as exc:  # a bug: keep the server up, show it, log the trace
                log("".join(traceback.format_exception(exc)))
                self.notify("Internal error", f"{type(exc).__name__}: {exc}", client=client, color="red")

        t = threading.Thread(target=run, name=name, daemon=True)
        t.start()
        self._jobs = [j for j in self._jobs if j.is_alive()] + [t]
        return t

    def check_open(self) -> None:
        """Raise Closing in a background job once the server is closing (its progress callbacks call this)."""
        if self._closing.is_set():
            raise Closing

    def notify(self, title: str, body: str, *, client=None, color: str | None = None) -> None:
        """A notification in one tab (``client``) or in all."""
        targets = [client] if client is not None else [v.client for v in self.all_views()]
        for c in targets:
            c.add_notification(title, body, auto_close_seconds=8.0, color=color)

    @staticmethod
    def note(msg: str) -> None:
        """A line on the server's log (factviz: ...)."""
        log(msg)

    def record(self, what: str, seconds: float) -> None:
        """Keep and log a measured time (startup, select, snap)."""
        self.timings.setdefault(what, []).append(seconds)
        log(f"time {what} {seconds:.3f} s")

    def progress(self, label: str | None, done: int = 0, total: int = 1) -> None:
        """Show (or with label None, hide) the shared progress bar in every tab."""
        self.progress_state = None if label is None else (f"{label}: {done}/{total}", 100.0 * done / max(total, 1))
        for v in self.all_views():
            v.show_progress(self.progress_state)

    def _resume(self) -> None:
        """What a stop cut short, on open: the unscored edges scored, then the edges the journal's edits moved."""
        if self.review.unscored:
            self.predict_all()
        if self.review.affected:
            self.request_rescore()

    def predict_all(self) -> None:
        """Score the unscored edges (every edge of a scene without predictions; those a stop left unscored),
        PREDICT_CHUNK at a time, each chunk written to predictions.json; shows progress."""
        from fact.predict import predict_scene

        t = time.perf_counter()
        todo = self.review.unscored
        self.progress("Scoring edges", 0, len(todo))
        try:
            for a in range(0, len(todo), PREDICT_CHUNK):
                self.check_open()
                ks = todo[a : a + PREDICT_CHUNK]

                def step(done: int, _total: int, a=a) -> None:
                    self.check_open()
                    self.progress("Scoring edges", a + done, len(todo))

                edges = [self.review.scene.edges[k] for k in ks]  # the measurements (an edited edge keeps its own)
                preds = predict_scene(self.review.scene, self.review.predictor, edges=edges, progress=False,
                                      callback=step)  # fmt: skip
                self.review.set_predictions(preds, ks)
        finally:
            self.progress(None)
        self.record("predict_scene", time.perf_counter() - t)

    @contextmanager
    def interactive(self):
        """Mark an expert-facing job (snap, re-register) as running, so background re-scoring pauses."""
        with self._views_lock:
            self._interactive += 1
        try:
            yield
        finally:
            with self._views_lock:
                self._interactive -= 1

    def request_rescore(self) -> None:
        """Re-score the affected edges in the background (one run at a time; it loops until none is left)."""

        def run() -> None:
            if not self._rescoring.acquire(blocking=False):
                return
            try:
                while self.review.affected and self.review.predictor is not None:
                    done = self.review.rescore_affected(lambda d, n: self.progress("Re-scoring affected edges", d, n),
                                                        stop=lambda: self._interactive > 0 or self._closing.is_set(),
                                                        on_screen=self.on_screen)  # fmt: skip
                    if not done:
                        if self._interactive == 0 or self._closing.is_set():
                            break
                        time.sleep(0.5)  # wait for the expert's job, then go on
            finally:
                self._rescoring.release()
                self.progress(None)

        self.spawn(run, name="factviz-rescore")

    def on_screen(self) -> set[int]:
        """The edges an expert has selected in some tab."""
        return {v.selected for v in self.all_views() if v.selected is not None}

    # ---- tabs ----------------------------------------------------------------------------------------
    def all_views(self) -> list:
        with self._views_lock:
            return list(self.views.values())

    def _connect(self, client) -> None:
        t = time.perf_counter()
        view = self._view_cls(self, client)
        with self._views_lock:
            self.views[client.client_id] = view
        client.flush()
        self.record("client_map_sent", time.perf_counter() - t)
        if len(self.timings["client_map_sent"]) == 1:
            self.record("startup_to_map_sent", time.perf_counter() - START)
            self.spawn(lambda: self._closing.wait(MODEL_WARMUP_S) or self.load_model(), name="factviz-warmup")

    def load_model(self) -> None:
        """Load the model in the background, once: at the first select, or MODEL_WARMUP_S after the first tab
        has its map (torch takes seconds of the CPU that the browser drawing it needs); scoring that comes
        sooner loads it itself."""
        with self._model_lock:
            if self._model_job is None:
                self._model_job = self.spawn(self._load_model, name="factviz-model")

    def _load_model(self) -> None:
        """predictor.ready(); a model of the wrong task is said in every tab and on the log, and each scoring
        action says it again."""
        if (predictor := self.review.predictor) is None:
            return
        t = time.perf_counter()
        try:
            predictor.ready()
        except FactError as exc:
            log(f"model not loaded: {exc}")
            self.notify("Model not loaded", f"{exc}; the scene can be viewed, not scored", color="red")
            return
        self.record("model_loaded", time.perf_counter() - t)

    def _disconnect(self, client) -> None:
        with self._views_lock:
            view = self.views.pop(client.client_id, None)
        if view is not None:
            view.closed = True

    def _redraw_loop(self) -> None:
        while True:
            self._dirty.wait()
            time.sleep(0.05)  # gather a burst of changes into one repaint
            self._dirty.clear()
            for v in self.all_views():
                try:
                    v.refresh()
                except Exception as exc:  # a tab that went away mid-repaint, or a bug: keep repainting the others
                    log(f"redraw failed: {type(exc).__name__}: {exc}")

    def wait(self) -> None:
        """Serve until interrupted: Ctrl-C, or SIGTERM (made the same), then close."""
        previous = signal.signal(signal.SIGTERM, _interrupt)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            log("stopped")
        finally:
            signal.signal(signal.SIGTERM, previous)
            self.close()

    def close(self, timeout: float = 4.0) -> None:
        """Stop serving and release the scene: background scoring stops now (its feature workers terminated,
        fact.predict.stop_feature_workers), its jobs waited for up to ``timeout`` s. Nothing is lost: the journal
        is on disk entry by entry, and edges left unscored are scored on the next open."""
        self._closing.set()
        stop_feature_workers()
        self.server.stop()
        deadline = time.monotonic() + timeout
        for job in self._jobs:
            job.join(max(0.0, deadline - time.monotonic()))
        if self.lock is not None:
            self.lock.release()


def free_port(host: str, port: int) -> int:
    """``port`` when nothing listens on it at ``host`` (0: any free one), else FactError: viser alone would
    move to the next port without a word, and a bookmark on this one would show another server."""
    import socket

    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            raise FactError(f"port {port} on {host} is in use ({exc.strerror}); choose another with --port, or "
                            "--port 0 for any free one") from None  # fmt: skip
        return s.getsockname()[1]


class Opening:
    """The server, listening while the scene is read: each tab that connects is told so, until ``done()``."""

    def __init__(self, host: str, port: int, name: str):
        import viser

        self.server = viser.ViserServer(host=host, port=port, label="factviz", verbose=False)
        self.name, self._notes, self._done, self._lock = name, [], False, threading.Lock()
        self.server.on_client_connect(self._note)

    def _note(self, client) -> None:
        with self._lock:
            if not self._done:
                self._notes.append(client.gui.add_markdown(f"factviz · opening `{self.name}` ..."))

    def done(self) -> None:
        """No more notes; those shown removed (the viewer's GUI follows)."""
        with self._lock:
            self._done = True
        for note in self._notes:
            note.remove()


def serve(root: str | Path, *, model: str = "pcr", host: str = "127.0.0.1", port: int = 8080,
          block: bool = True, points: int = BROWSER_POINTS) -> ViewerApp:  # fmt: skip
    """Open a scene folder in the viewer and serve it (until Ctrl-C or SIGTERM when ``block``): one server per
    scene (factviz.lock), on exactly the port asked for (0: a free one, printed). The server listens while the
    scene is read."""
    t = time.perf_counter()
    predictor = Predictor(model, threads=1, task="pcr")  # one torch thread: 2 cores thrash with 2; loads later
    if not (Path(root) / "scene.yaml").is_file():
        raise FactError("not a scene folder (no scene.yaml)", root)
    lock = SceneLock(root)
    opening = None
    try:
        port = free_port(host, port)
        opening = Opening(host, port, Path(root).resolve().name)
        if opening.server.get_port() != port:  # taken between the check and the start
            raise FactError(f"port {port} on {host} was taken while starting; choose another with --port")
        log(f"listening on {host}:{port}, opening the scene")
        review = Review.open(root, predictor)
        opening.done()
        app = ViewerApp(review, opening.server, points=points)
    except BaseException:
        if opening is not None:
            opening.server.stop()
        lock.release()
        raise
    app.lock = lock
    lock.describe(app.url)
    n_bad = sum(1 for s in review.states if flagged(s.prediction))
    log(f"{review.scene.name}: {len(review.scene)} scans, {len(review)} edges, {len(review.unscored)} unscored, "
        f"{n_bad} flagged; ready in {time.perf_counter() - t:.1f} s")  # fmt: skip
    log(f"open {app.url} in a browser")
    if block:
        app.wait()
    return app
