"""A real memory server for the tests: `scorecard serve` in a child process on a free loopback port."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import httpx

if TYPE_CHECKING:
    from scorecard.service.sharding import ShardMap


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def end(proc: subprocess.Popen | None, sig: signal.Signals) -> None:
    """Stop a child with `sig`, killing it if it has not gone within 10 s."""
    if proc is not None and proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


@dataclass
class ServerProcess:
    """`scorecard serve` in a child process; restartable on the same port and data dir."""

    data_dir: Path | None
    keys_file: Path | None = None
    extra_args: list[str] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)
    port: int = field(default_factory=free_port)
    proc: subprocess.Popen | None = None
    log_path: Path | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 60.0) -> ServerProcess:
        args = [sys.executable, "-m", "scorecard.cli.main", "serve", "--port", str(self.port), "--log-level", "warning"]
        args += ["--in-memory"] if self.data_dir is None else ["--data-dir", str(self.data_dir)]
        if self.keys_file is not None:
            args += ["--keys-file", str(self.keys_file)]
        args += self.extra_args
        env = {k: v for k, v in os.environ.items() if not k.startswith("SCORECARD_")} | self.env
        log = open(self.log_path, "ab") if self.log_path else subprocess.DEVNULL
        self.proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=env)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}")
            try:
                if httpx.get(f"{self.url}/readyz", timeout=1.0).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.05)
        self.stop()
        raise RuntimeError("server did not become ready")

    def kill(self) -> None:
        """SIGKILL: no shutdown handler runs, nothing is flushed."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(10)
        self.proc = None

    def stop(self) -> None:
        end(self.proc, signal.SIGTERM)
        self.proc = None


@dataclass
class NginxProxy:
    """The shard proxy: nginx in the foreground over a folder written from a shard map."""

    shard_map: ShardMap
    directory: Path
    proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"http://{self.shard_map.proxy.listen}"

    def start(self, timeout: float = 20.0) -> NginxProxy:
        from scorecard.service.sharding import nginx_command, write_proxy_dir
        from scorecard.service.sharding.fleet import FleetError, find_nginx

        try:
            nginx = find_nginx()
        except FleetError as exc:  # CI installs it (scripts/install-nginx.sh): missing is a failure
            raise RuntimeError(f"the sharding tests need nginx: {exc}") from None
        write_proxy_dir(self.shard_map, self.directory)
        log = open(self.directory / "nginx.log", "ab")
        self.proc = subprocess.Popen(nginx_command(nginx, self.directory), stdout=log, stderr=subprocess.STDOUT)
        host, port = self.shard_map.proxy.listen.rsplit(":", 1)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"nginx exited with {self.proc.returncode}:\n"
                                   + (self.directory / "nginx.log").read_text())  # fmt: skip
            try:
                socket.create_connection((host, int(port)), timeout=1.0).close()
                return self
            except OSError:
                time.sleep(0.05)
        self.stop()
        raise RuntimeError("nginx did not start listening")

    def stop(self) -> None:
        end(self.proc, signal.SIGQUIT)  # graceful: the workers finish what they hold
        self.proc = None


def start_all(servers: list[ServerProcess]) -> list[ServerProcess]:
    """Start servers side by side (each start mostly waits for its process to import)."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(len(servers)) as pool:
        return list(pool.map(lambda s: s.start(), servers))
