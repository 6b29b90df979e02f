"""Start a memory service on this machine for the length of a `with` block.

For demos, fleets of local agents and tests: the service's own entry point
(`python -m scorecard.service`, which needs the `service` extra) runs in a child process on a
free loopback port. The client never imports the server; it only launches it.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ._wire import ConnectFailed, ExchangeFailed, Origin, SyncPool


def free_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def local_service(data_dir: Path | None = None, timeout: float = 30.0, api_keys: str | None = None) -> Iterator[str]:
    """Yield the URL of a fresh memory service (persistent under data_dir, else in memory);
    `api_keys` ('role:name:key' triples, as SCORECARD_API_KEYS) makes it ask for keys."""
    port = free_loopback_port()
    args = [sys.executable, "-m", "scorecard.service", "--port", str(port), "--log-level", "warning"]
    args += ["--data-dir", str(data_dir)] if data_dir is not None else ["--in-memory"]
    env = dict(os.environ, SCORECARD_API_KEYS=api_keys) if api_keys else None
    proc = subprocess.Popen(args, env=env)
    url = f"http://127.0.0.1:{port}"
    probe = SyncPool(Origin(url), timeout=1.0, max_idle=0)
    try:
        deadline = time.monotonic() + timeout
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"the memory service exited with code {proc.returncode}")
            try:
                if probe.request("GET", "/readyz", None, {}).status_code == 200:
                    break
            except (ConnectFailed, ExchangeFailed):
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"the memory service did not become ready in {timeout:.0f} s")
            time.sleep(0.1)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
