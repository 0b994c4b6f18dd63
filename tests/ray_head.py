"""A Ray head on 127.0.0.1 for the cluster test and benchmark: its own temporary folder and token, stopped on exit."""

import os
import secrets
import socket
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def local_head(tmp: Path, cpus: int = 2):
    """Yields the head's address; RAY_AUTH_TOKEN (Ray's clusters authenticate by token) set for this process."""
    import ray

    port, cli = _free_port(), str(Path(sys.executable).with_name("ray"))
    saved = {k: os.environ.get(k) for k in ("RAY_AUTH_TOKEN", "RAY_USAGE_STATS_ENABLED")}
    os.environ.update(RAY_AUTH_TOKEN=secrets.token_hex(32), RAY_USAGE_STATS_ENABLED="0")
    try:
        subprocess.run([cli, "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port), "--num-cpus",
                        str(cpus), "--include-dashboard", "false", "--object-store-memory", str(200 * 2**20),
                        "--temp-dir", str(tmp), "--disable-usage-stats"], check=True, capture_output=True,
                       timeout=120)  # fmt: skip
        yield f"127.0.0.1:{port}"
    finally:
        ray.shutdown()
        subprocess.run([cli, "stop", "--force"], capture_output=True, timeout=120)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
