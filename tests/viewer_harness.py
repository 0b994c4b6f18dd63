"""Driving `factviz` in Debian's chromium: shared by the browser test and scripts/bench_viewer.py.

The server runs as a subprocess with its stderr (and the `factviz: time NAME SECONDS s` lines the app
logs) in a file; the browser is Debian's /usr/bin/chromium, headless, with software WebGL (swiftshader),
driven by playwright (never a downloaded browser).
"""

from __future__ import annotations

import re
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

REPO = Path(__file__).resolve().parent.parent
CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless=new", "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--ignore-gpu-blocklist"]  # fmt: skip
GUI_THROTTLE_MS = 200  # viser's client sends GUI updates throttled (50 ms, latest only): pause between fields
T = TypeVar("T")


REVIEW_FILES = ("corrections.jsonl*", "export", ".export*", ".factviz.lock")  # what a review adds to a scene
FRESH_FILES = ("predictions.json", ".factviz_cache")  # ... and what a first open computes


def scene_copy(src: Path, dst: Path, fresh: bool = False) -> Path:
    """A copy of a scene to drive: without its review (journal, export, lock) and, ``fresh``, without what a first
    open computes (predictions, overview cache); its scans linked, not copied (nothing writes them)."""
    skip = shutil.ignore_patterns(*REVIEW_FILES, *(FRESH_FILES if fresh else ()))
    dst.mkdir(parents=True)
    for p in src.iterdir():
        if skip(str(src), [p.name]):
            continue
        if p.name == "scans":
            (dst / p.name).symlink_to(p.resolve(), target_is_directory=True)
        elif p.is_dir():
            shutil.copytree(p, dst / p.name, ignore=skip)
        else:
            shutil.copy2(p, dst / p.name)
    return dst


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(cond: Callable[[], T], timeout: float, what: str, step: float = 0.25) -> T:
    """Poll cond until it returns something truthy (returned); AssertionError after timeout seconds."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(step)
    raise AssertionError(f"timed out waiting for {what}")


class Server:
    """`factviz SCENE --port P` in a subprocess; its stderr (with the measured times) in a log file.

    ``t0`` is taken just before the launch; the constructor returns once the scene is open (``until="ready"``) or
    once the server listens, before it reads the scene (``until="listening"``: a browser can load the page then).
    """

    def __init__(self, scene: Path, log: Path, port: int | None = None, timeout: float = 120, options=(),
                 until: str = "ready"):  # fmt: skip
        self.port = port or free_port()
        self.log = log
        self.t0 = time.perf_counter()
        self._log_file = open(log, "w")  # noqa: SIM115 (closed in stop)
        self.proc = subprocess.Popen(
            [sys.executable, "-c", "from factviz.cli import main; main()", str(scene), "--port", str(self.port), *options],
            stdout=subprocess.DEVNULL, stderr=self._log_file, cwd=REPO,
        )  # fmt: skip
        self.url = f"http://127.0.0.1:{self.port}"
        try:
            line = {"ready": "open http", "listening": "listening on"}[until]
            wait_until(lambda: self._alive() and line in self.text(), timeout, "factviz to start", 0.1)
        except BaseException:
            self.stop()
            raise
        self.t_listening = time.perf_counter()

    def _alive(self) -> bool:
        if self.proc.poll() is not None:
            raise AssertionError(f"factviz exited ({self.proc.returncode}):\n{self.text()[-3000:]}")
        return True

    def text(self) -> str:
        return self.log.read_text()

    def times(self) -> dict[str, list[float]]:
        """Every `factviz: time NAME SECONDS s` line so far, by name, in order."""
        out: dict[str, list[float]] = {}
        for name, value in re.findall(r"factviz: time (\S+) ([0-9.]+) s", self.text()):
            out.setdefault(name, []).append(float(value))
        return out

    def wait_time(self, name: str, count: int = 1, timeout: float = 60) -> list[float]:
        """The times logged under name, once there are at least count of them."""
        return wait_until(lambda: self._alive() and len(v := self.times().get(name, [])) >= count and v,
                          timeout, f"{count} x '{name}' in {self.log}")  # fmt: skip

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log_file.close()


def script(name: str) -> Any:
    """A script of scripts/ (bench_viewer, load_viewer) as a module, for the slow tests that run it."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def launch_chromium(playwright: Any) -> Any:
    """Debian's chromium, headless, software WebGL."""
    return playwright.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)


def open_page(browser: Any, url: str, downloads: bool = False, size: tuple[int, int] = (1600, 1000)) -> Any:
    """A new tab on the viewer (``size``: its viewport), once its canvas and its GUI (the header) are there."""
    page = browser.new_page(viewport={"width": size[0], "height": size[1]}, accept_downloads=downloads)
    page.goto(url)
    page.wait_for_selector("canvas", timeout=60_000)
    page.get_by_text("FACT review").wait_for(timeout=60_000)
    return page


def choose(page: Any, label: str, option: Any, tries: int = 5) -> None:
    """Pick ``option`` (a name or pattern) in the dropdown labelled ``label``. A redraw of the panel (the queue
    re-rendered by background scoring) can close the list under the click: open it again and retry."""
    for n in range(tries):
        page.get_by_label(label, exact=True).click()
        try:
            page.get_by_role("option", name=option, exact=isinstance(option, str)).click(timeout=5_000)
            return
        except Exception:  # playwright's TimeoutError: the list closed or moved
            if n == tries - 1:
                raise


def next_frame(page: Any) -> None:
    """Return once the page has rendered two more animation frames (what it has received is drawn)."""
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r())))")


def close_notifications(page: Any) -> None:
    for button in page.locator(".mantine-Notification-closeButton").all():
        if button.is_visible():
            button.click()


def fill_numbers(page: Any, values: dict[str, float]) -> float:
    """Type values into the number fields by label (Enter after each); perf_counter at the last Enter."""
    t = time.perf_counter()
    for label, value in values.items():
        field = page.get_by_label(label)
        field.fill(f"{value:.3f}")
        t = time.perf_counter()
        field.press("Enter")
        page.wait_for_timeout(GUI_THROTTLE_MS)
    return t


def edge_of(text: str) -> tuple[int, int]:
    """(target, source) of the first `T→S` in a header or queue label."""
    m = re.search(r"(\d+)→(\d+)", text)
    if m is None:
        raise AssertionError(f"no edge in {text!r}")
    return int(m.group(1)), int(m.group(2))
