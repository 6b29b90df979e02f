"""The shards of a shard map and their nginx proxy as child processes (`scorecard shards run`).

Each shard is the service's own entry point (`python -m scorecard.service`) on its address and
data dir, named with --shard; nginx runs in the foreground over a folder written from the map.
Start-up waits until every shard and then the proxy answer /readyz; stop() ends nginx first
(so no request reaches a shard that is going) and then the shards.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

from .nginx import nginx_command, write_proxy_dir
from .shardmap import Shard, ShardMap, split_address

INSTALL_HINT = "apt-get install nginx libnginx-mod-http-js (as root: bash scripts/install-nginx.sh)"


class FleetError(RuntimeError):
    """A shard or the proxy did not start, or stopped on its own."""


def find_nginx(given: str | None = None) -> str:
    """The nginx binary: the one given, else on PATH, else Debian's /usr/sbin/nginx (which is not
    on an ordinary user's PATH)."""
    if given is not None:
        return given
    found = shutil.which("nginx", path=os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/usr/local/sbin"]))
    if found is None:
        raise FleetError(f"nginx is not installed: {INSTALL_HINT}")
    return found


def shard_command(shard: Shard, keys_file: Path | None, log_level: str = "warning") -> list[str]:
    args = [sys.executable, "-m", "scorecard.service", "--host", shard.host, "--port", str(shard.port),
            "--data-dir", str(shard.data_dir), "--shard", shard.name, "--log-level", log_level]  # fmt: skip
    if keys_file is not None:
        args += ["--keys-file", str(keys_file)]
    return args


def probe_url(address: str) -> str:
    """http://host:port of an address as seen from this machine (a wildcard bind is reached on loopback)."""
    host, port = split_address(address)
    host = {"0.0.0.0": "127.0.0.1", "::": "::1"}.get(host, host)
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


def is_ready(url: str) -> bool:
    try:
        with urllib.request.urlopen(f"{url}/readyz", timeout=1.0) as reply:
            return bool(reply.status == 200)
    except (urllib.error.URLError, OSError):
        return False


class Fleet:
    """`with Fleet(shard_map) as fleet:` the shards and the proxy, stopped on leaving."""

    def __init__(self, shard_map: ShardMap, run_dir: Path | None = None, nginx: str | None = None,
                 log_level: str = "warning") -> None:  # fmt: skip
        self.shard_map = shard_map
        self.nginx = find_nginx(nginx)
        self.log_level = log_level
        self._own_dir = run_dir is None
        self.run_dir = Path(tempfile.mkdtemp(prefix="scorecard-proxy-")) if run_dir is None else run_dir
        self.shards: dict[str, subprocess.Popen[bytes]] = {}
        self.proxy: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return probe_url(self.shard_map.proxy.listen)

    def start(self, timeout: float = 60.0) -> Fleet:
        try:
            env = {k: v for k, v in os.environ.items() if not k.startswith("SCORECARD_")}  # the map says it all
            for shard in self.shard_map.shards:
                cmd = shard_command(shard, self.shard_map.keys_file, self.log_level)
                self.shards[shard.name] = subprocess.Popen(cmd, env=env)
            deadline = time.monotonic() + timeout
            for shard in self.shard_map.shards:
                self._wait(shard.name, probe_url(shard.address), deadline)
            write_proxy_dir(self.shard_map, self.run_dir)
            self.proxy = subprocess.Popen(nginx_command(self.nginx, self.run_dir))
            self._wait("the proxy", self.url, deadline)
        except BaseException:
            self.stop()
            raise
        return self

    def _wait(self, what: str, url: str, deadline: float) -> None:
        while time.monotonic() < deadline:
            stopped = self.stopped()
            if stopped is not None:
                raise FleetError(f"{stopped} exited during start-up")
            if is_ready(url):
                return
            time.sleep(0.1)
        raise FleetError(f"{what} at {url} did not become ready")

    def stopped(self) -> str | None:
        """What has exited on its own ('shard NAME (exit N)', 'nginx (exit N)'), or None."""
        for name, proc in self.shards.items():
            if proc.poll() is not None:
                return f"shard {name} (exit {proc.returncode})"
        if self.proxy is not None and self.proxy.poll() is not None:
            return f"nginx (exit {self.proxy.returncode})"
        return None

    def stop(self, grace: float = 10.0) -> None:
        if self.proxy is not None:
            _end(self.proxy, signal.SIGQUIT, grace)  # nginx's graceful stop: finish what is in flight
            self.proxy = None
        for proc in self.shards.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.shards.values():
            _end(proc, signal.SIGTERM, grace)
        self.shards.clear()
        if self._own_dir:
            shutil.rmtree(self.run_dir, ignore_errors=True)

    def __enter__(self) -> Fleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _end(proc: subprocess.Popen[bytes], sig: signal.Signals, grace: float) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(grace)
