"""One server per scene, the port asked for, a clean stop, and no process left behind (no browser needed)."""

import os
import signal
import socket
import stat
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
import typer

from fact.cliutil import run_app
from fact.errors import FactError, FactWarning
from factviz.app import free_port
from factviz.lock import SceneLock
from tests.viewer_harness import REPO, Server, wait_until


def children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (from /proc)."""
    parents = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parents[int(d.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - found
        found |= frontier
    return found


def alive(pids: set[int]) -> set[int]:
    out = set()
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            out.add(p)
    return out


def test_a_scene_has_one_lock_and_a_dead_holder_never_leaves_it_stale(tmp_path):
    lock = SceneLock(tmp_path, "http://127.0.0.1:1234")
    with pytest.raises(FactError, match=f"already open in this process \\(pid {os.getpid()}"):
        SceneLock(tmp_path)
    probe = subprocess.run([sys.executable, "-c", f"from factviz.lock import SceneLock; SceneLock({str(tmp_path)!r})"],
                           capture_output=True, text=True, cwd=REPO)  # fmt: skip
    assert f"already open in another factviz (pid {os.getpid()}, http://127.0.0.1:1234" in probe.stderr
    lock.release()
    SceneLock(tmp_path).release()
    holder = subprocess.Popen([sys.executable, "-c", f"from factviz.lock import SceneLock; import time; "
                               f"lock = SceneLock({str(tmp_path)!r}); print('held', flush=True); time.sleep(60)"],
                              stdout=subprocess.PIPE, text=True, cwd=REPO)  # fmt: skip
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(FactError, match=f"pid {holder.pid}"):
        SceneLock(tmp_path)
    holder.kill()  # kill -9: the system releases the lock
    holder.wait()
    SceneLock(tmp_path).release()


def test_a_port_in_use_is_refused_and_port_0_finds_one():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(FactError, match=f"port {s.getsockname()[1]} on 127.0.0.1 is in use"):
            free_port("127.0.0.1", s.getsockname()[1])
    assert free_port("127.0.0.1", 0) > 0


def test_fallback_warnings_are_one_line_in_the_project_s_words(capsys):
    app = typer.Typer()

    @app.command()
    def go() -> None:
        warnings.warn("predictions.json: ignored (bad JSON); the scene will be re-scored", FactWarning, stacklevel=2)

    assert run_app(app, "factviz", []) == 0
    assert (
        capsys.readouterr().err
        == "factviz: warning: predictions.json: ignored (bad JSON); the scene will be re-scored\n"
    )


def test_a_written_folder_has_the_mode_a_plain_mkdir_gives(tmp_path):
    from fact.io.scene import atomic_dir

    with atomic_dir(tmp_path / "out") as d:
        (d / "f").write_text("x")
    (tmp_path / "plain").mkdir()
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == stat.S_IMODE((tmp_path / "plain").stat().st_mode)


@pytest.fixture(scope="module")
def unscored_scene(tmp_path_factory) -> Path:
    """The tiny scene without predictions: a server scores it in the background, with worker processes."""
    from fact.sim.cache import cached_scene

    return cached_scene(REPO / "scenes" / "tiny.yaml", tmp_path_factory.mktemp("cache"))


def _factviz(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "from factviz.cli import main; main()", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, timeout=120)  # fmt: skip


def test_sigterm_stops_the_server_and_its_workers_and_a_second_server_is_refused(unscored_scene, tmp_path):
    server = Server(unscored_scene, tmp_path / "factviz.log")
    try:
        second = _factviz(unscored_scene, "--port", 0)
        assert second.returncode == 2 and len(second.stderr.strip().splitlines()) == 1, second.stderr
        assert f"already open in another factviz (pid {server.proc.pid}, {server.url}" in second.stderr
        workers = wait_until(lambda: children(server.proc.pid), 120, "feature workers scoring the scene", 0.1)
        t = time.perf_counter()
        server.proc.send_signal(signal.SIGTERM)
        server.proc.wait(10)
        assert time.perf_counter() - t < 5, "the server took more than 5 s to stop"
        wait_until(lambda: not alive(workers), 5, f"workers {workers} to end with the server")
        assert "stopped" in server.text()
        SceneLock(unscored_scene).release()  # released
    finally:
        server.stop()
    with socket.socket() as s:  # a taken port: refused, not moved to the next one
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        taken = _factviz(unscored_scene, "--port", port)
    assert taken.returncode == 2 and f"port {port} on 127.0.0.1 is in use" in taken.stderr, taken.stderr


@pytest.mark.slow
def test_kill_9_leaves_no_worker_and_no_lock(unscored_scene, tmp_path):
    server = Server(unscored_scene, tmp_path / "factviz.log")
    try:
        workers = wait_until(lambda: children(server.proc.pid), 120, "feature workers scoring the scene", 0.1)
        server.proc.kill()
        server.proc.wait(10)
        wait_until(lambda: not alive(workers), 5, f"workers {workers} to die with the server")
        SceneLock(unscored_scene).release()
    finally:
        server.stop()


def test_the_server_listens_while_the_scene_is_read_and_a_scene_that_fails_frees_the_port(unscored_scene, monkeypatch):
    import threading
    import urllib.request

    from factviz.app import ViewerApp, serve
    from factviz.review import Review

    def page(port: int) -> bool:
        try:
            return urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2).status == 200
        except OSError:
            return False

    monkeypatch.setattr(ViewerApp, "_resume", lambda self: None)  # no scoring in the background: not what is tested
    real_open, release = Review.open, threading.Event()
    monkeypatch.setattr(Review, "open", classmethod(lambda cls, root, p=None: release.wait(60) and real_open(root, p)))
    port, out = free_port("127.0.0.1", 0), {}
    job = threading.Thread(target=lambda: out.update(app=serve(unscored_scene, port=port, block=False)))
    job.start()
    wait_until(lambda: page(port), 30, "the page served while the scene is read")
    assert job.is_alive() and "app" not in out  # still reading: a browser loads the page meanwhile
    release.set()
    job.join(60)
    app = out["app"]
    try:
        assert app.server.get_port() == port and app.review.scene.name
    finally:
        app.close()

    def broken(cls, root, p=None):
        raise FactError("a broken scene")

    monkeypatch.setattr(Review, "open", classmethod(broken))
    with pytest.raises(FactError, match="a broken scene"):
        serve(unscored_scene, port=port, block=False)
    assert free_port("127.0.0.1", port) == port  # the early server stopped with it ...
    SceneLock(unscored_scene).release()  # ... and the scene's lock is free
