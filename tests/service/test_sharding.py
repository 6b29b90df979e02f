"""The memory service sharded by buffer: real `scorecard serve` shards behind Debian's nginx on
loopback, with the proxy's config written from a shard map (src/scorecard/service/sharding/).

Each shard names itself in an X-Scorecard-Shard header, and each shard is also asked directly,
so every check says which shard holds or answered what. nginx is not optional here: CI installs
it (scripts/install-nginx.sh), and without it the fixtures fail saying so.
"""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
import pytest
import yaml
from selenium.webdriver.common.by import By

from browser import headless_chromium, wait_for
from scorecard.client import AsyncMemoryClient, MemoryClient, ServiceUnavailableError
from scorecard.service.schemas import BUFFER_HEADER, SHARD_HEADER
from scorecard.service.sharding import Proxy, Shard, ShardMap, shard_for
from servers import NginxProxy, ServerProcess, free_port, start_all

SHARDS = ("a", "b")
DIM, ACTIONS = 16, 5


@dataclass
class Sharded:
    shard_map: ShardMap
    servers: dict[str, ServerProcess]
    proxy: NginxProxy

    @property
    def url(self) -> str:
        return self.proxy.url

    def held_by(self, shard: str) -> set[str]:
        """The buffers a shard holds, asked directly (not through the proxy)."""
        with MemoryClient(self.servers[shard].url) as direct:
            return {b.name for b in direct.list_buffers()}


def names_on(shard_map: ShardMap, shard: str, count: int, prefix: str) -> list[str]:
    """The first `count` names PREFIX-i that hash to `shard`."""
    names = (f"{prefix}-{i}" for i in range(10_000))
    return [n for n in names if shard_for(shard_map, n) == shard][:count]


def loopback_map(ports: dict[str, int], data: Path) -> ShardMap:
    shards = [Shard(name=n, address=f"127.0.0.1:{p}", data_dir=data / n) for n, p in ports.items()]
    return ShardMap(proxy=Proxy(listen=f"127.0.0.1:{free_port()}"), shards=shards)


@pytest.fixture(scope="module")
def sharded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Sharded]:
    base = tmp_path_factory.mktemp("sharded")
    servers = {n: ServerProcess(data_dir=base / n, extra_args=["--shard", n], log_path=base / f"{n}.log")
               for n in SHARDS}  # fmt: skip
    shard_map = loopback_map({n: s.port for n, s in servers.items()}, base)
    start_all(list(servers.values()))
    try:
        proxy = NginxProxy(shard_map, base / "proxy").start()
    except BaseException:
        for server in servers.values():
            server.stop()
        raise
    yield Sharded(shard_map, servers, proxy)
    proxy.stop()
    for server in servers.values():
        server.stop()


def batch(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, DIM)).astype(np.float32), rng.integers(0, ACTIONS, n), rng.uniform(-1, 1, n)


# -- routing ----------------------------------------------------------------------------------------


def test_nginx_sends_each_buffer_to_the_shard_the_hash_names(tmp_path: Path) -> None:
    """Five shards, none running: each request's 503 names the shard nginx chose, for a path
    name and for a create's header alike, and `shard_for` names the same one."""
    shard_map = loopback_map({f"s{i}": free_port() for i in range(5)}, tmp_path)
    proxy = NginxProxy(shard_map, tmp_path / "proxy").start()
    names = [f"robot-{i}" for i in range(60)] + ["a", "Z", "0.x-y_z", "n" * 64]
    chosen = {}
    try:
        with httpx.Client(base_url=proxy.url) as http:
            for name in names:
                r = http.get(f"/v1/buffers/{name}/entries")
                assert r.status_code == 503 and r.json()["error"]["code"] == "shard_unavailable", r.text
                chosen[name] = r.json()["error"]["message"].split()[1]
                created = http.post("/v1/buffers", json={"name": name, "dim": 4, "num_actions": 3},
                                    headers={BUFFER_HEADER: name})  # fmt: skip
                assert created.json()["error"]["message"].split()[1] == chosen[name]
    finally:
        proxy.stop()
    assert chosen == {n: shard_for(shard_map, n) for n in names}
    assert set(chosen.values()) == {s.name for s in shard_map.shards}  # not one shard for everything


def test_a_fleets_buffers_live_on_their_shard_only(sharded: Sharded) -> None:
    names = {s: names_on(sharded.shard_map, s, 2, "fleet") for s in SHARDS}
    keys, actions, q = batch(600, 0)  # ~40 kB of keys: bodies larger than nginx's in-memory buffer
    with MemoryClient(sharded.url) as mem:
        for buffers in names.values():
            for name in buffers:
                mem.create_buffer(name, dim=DIM, num_actions=ACTIONS, capacity=1000)
                ids = mem.store(name, keys, actions, q, agent_ids="robot-1").ids
                hits = mem.query(name, keys[:8], k=3, include_keys=True)
                assert list(hits.ids[:, 0]) == ids[:8]  # each stored key finds itself first
                assert mem.get_buffer(name).size == 600
    for shard, other in (SHARDS, SHARDS[::-1]):
        held = sharded.held_by(shard)
        assert set(names[shard]) <= held and not set(names[other]) & held, (shard, held)
    with httpx.Client(base_url=sharded.url) as http:
        for shard, buffers in names.items():
            for name in buffers:
                r = http.get(f"/v1/buffers/{name}")
                assert r.status_code == 200 and r.headers[SHARD_HEADER] == shard
            ghost = names_on(sharded.shard_map, shard, 1, "ghost")[0]
            r = http.post(f"/v1/buffers/{ghost}/query", json={"queries": [[0.0] * DIM], "k": 1})
            assert r.status_code == 404 and r.headers[SHARD_HEADER] == shard, r.text  # the right shard says so
            assert ghost in r.json()["error"]["message"]
        r = http.get("/v1/buffers/not%20a%20name/entries")  # no plain name: refused, sent nowhere
        assert r.status_code == 400 and SHARD_HEADER not in r.headers


def test_the_async_client_and_json_work_through_the_proxy(sharded: Sharded) -> None:
    name = names_on(sharded.shard_map, "b", 1, "async")[0]
    keys, actions, q = batch(20, 1)

    async def run() -> list[int]:
        async with AsyncMemoryClient(sharded.url, binary=False) as mem:
            await mem.create_buffer(name, dim=DIM, num_actions=ACTIONS)
            await mem.store(name, keys, actions, q)
            hits = await mem.query(name, keys[:2], k=1)
            assert name in {b.name for b in await mem.list_buffers()}
            return [int(i) for i in hits.ids[:, 0]]

    assert asyncio.run(run()) == [1, 2]
    assert name in sharded.held_by("b")


# -- the routes about every shard ---------------------------------------------------------------


def test_listing_and_readiness_span_every_shard_and_each_shard_is_reachable(sharded: Sharded) -> None:
    with MemoryClient(sharded.url) as mem:
        for shard in SHARDS:
            mem.create_buffer(names_on(sharded.shard_map, shard, 1, "list")[0], dim=DIM, num_actions=ACTIONS)
        listed = [b.name for b in mem.list_buffers()]
        ready = mem.ready()
    held = {shard: sharded.held_by(shard) for shard in SHARDS}
    assert listed == sorted(held["a"] | held["b"]) and not held["a"] & held["b"]
    assert ready == {"status": "ready", "buffers": len(listed)}
    for shard in SHARDS:
        with MemoryClient(f"{sharded.url}/shards/{shard}") as one:
            assert {b.name for b in one.list_buffers()} == held[shard]
        metrics = httpx.get(f"{sharded.url}/shards/{shard}/metrics")
        assert metrics.headers[SHARD_HEADER] == shard and "scorecard_buffer_entries" in metrics.text
    per_shard = httpx.get(f"{sharded.url}/metrics")
    assert per_shard.status_code == 404 and "/shards/{name}/metrics" in per_shard.json()["error"]["message"]
    assert httpx.get(f"{sharded.url}/healthz").json()["status"] == "ok"
    assert httpx.get(f"{sharded.url}/v1/whoami").json() == {"name": "anonymous", "role": "admin"}


# -- creates and imports, which name their buffer in the body -----------------------------------


def test_a_create_or_import_is_routed_by_its_header_and_refused_when_it_disagrees(sharded: Sharded) -> None:
    a = sharded.servers["a"].url
    body = {"name": "body-name", "dim": 4, "num_actions": 3}
    r = httpx.post(f"{a}/v1/buffers", json=body, headers={BUFFER_HEADER: "other-name"})
    assert r.status_code == 400 and r.json()["error"]["field"] == "name", r.text
    assert httpx.get(f"{a}/v1/buffers/body-name").status_code == 404  # refused before anything was made
    r = httpx.post(f"{sharded.url}/v1/buffers", json=body)  # no header: the proxy cannot route it
    assert r.status_code == 400 and r.json()["error"]["field"] == BUFFER_HEADER, r.text

    src = names_on(sharded.shard_map, "a", 1, "snap")[0]
    moved = names_on(sharded.shard_map, "b", 1, "snap")[0]
    keys, actions, q = batch(30, 2)
    with MemoryClient(sharded.url) as mem:
        mem.create_buffer(src, dim=DIM, num_actions=ACTIONS)
        mem.store(src, keys, actions, q)
        data = mem.export_buffer(src)
        assert mem.import_buffer(data, name=moved).size == 30  # under a new name: on that name's shard
        mem.delete_buffer(src)
        assert mem.import_buffer(data).name == src  # no name: the snapshot's, back on its shard
    assert src in sharded.held_by("a") and moved in sharded.held_by("b") and moved not in sharded.held_by("a")
    octets = {"content-type": "application/octet-stream"}
    r = httpx.post(f"{a}/v1/buffers/import", content=data, headers={**octets, BUFFER_HEADER: "else"})
    assert r.status_code == 400 and r.json()["error"]["field"] == "file", r.text
    r = httpx.post(f"{a}/v1/buffers/import", params={"name": "renamed"}, content=data,
                   headers={**octets, BUFFER_HEADER: "else"})  # fmt: skip
    assert r.status_code == 400 and r.json()["error"]["field"] == "name", r.text


# -- the console ------------------------------------------------------------------------------------


def test_the_console_lists_and_opens_buffers_of_every_shard_through_the_proxy(sharded: Sharded) -> None:
    names = {s: names_on(sharded.shard_map, s, 1, "console")[0] for s in SHARDS}
    keys, actions, q = batch(12, 3)
    with MemoryClient(sharded.url) as mem:
        for name in names.values():
            mem.create_buffer(name, dim=DIM, num_actions=ACTIONS)
            mem.store(name, keys, actions, q, sources="online")
    for path in ("/ui/", "/ui/console.js"):
        r = httpx.get(sharded.url + path)
        assert r.status_code == 200 and "script-src 'self'" in r.headers["content-security-policy"]
    with headless_chromium() as driver:
        driver.get(sharded.url + "/ui/")  # no keys: the page opens without signing in
        for name in names.values():
            wait_for(driver, lambda d, n=name: d.find_element(By.CSS_SELECTOR, f".buffer[data-name='{n}']")).click()
            wait_for(driver, lambda d, n=name: d.find_element(By.CSS_SELECTOR, "#stats h2").text == n)
            wait_for(driver, lambda d: "12 of 512" in d.find_element(By.ID, "stats").text)


# -- a shard that dies ----------------------------------------------------------------------------


def test_a_killed_shard_fails_only_its_buffers_and_loses_no_acknowledged_entry(sharded: Sharded) -> None:
    buffers = {s: names_on(sharded.shard_map, s, 1, "durable")[0] for s in SHARDS}
    acked: dict[str, list[int]] = {name: [] for name in buffers.values()}
    keys, actions, q = batch(8, 4)
    with MemoryClient(sharded.url, max_retries=0) as mem:
        for name in buffers.values():
            mem.create_buffer(name, dim=DIM, num_actions=ACTIONS, capacity=1000)
            for _ in range(3):
                acked[name] += mem.store(name, keys, actions, q).ids
        sharded.servers["b"].kill()  # SIGKILL: nothing flushed, no goodbye
        with httpx.Client(base_url=sharded.url) as http:
            for _ in range(3):
                acked[buffers["a"]] += mem.store(buffers["a"], keys, actions, q).ids
                with pytest.raises(ServiceUnavailableError, match="shard b does not answer"):
                    mem.store(buffers["b"], keys, actions, q)
                for r in (http.get(f"/v1/buffers/{buffers['b']}"),
                          http.post(f"/v1/buffers/{buffers['b']}/query", json={"queries": [[1.0] * DIM]}),
                          http.post("/v1/buffers", json={"name": buffers["b"], "dim": DIM, "num_actions": 2},
                                    headers={BUFFER_HEADER: buffers["b"]})):  # fmt: skip
                    assert r.status_code == 503 and SHARD_HEADER not in r.headers, r.text  # never another shard
                    assert r.json()["error"]["code"] == "shard_unavailable"
                r = http.get(f"/v1/buffers/{buffers['a']}")
                assert r.status_code == 200 and r.headers[SHARD_HEADER] == "a"
            assert http.get("/v1/buffers").status_code == 503  # a list without shard b would look whole
            assert http.get("/readyz").status_code == 503
        sharded.servers["b"].start()  # the same port and data dir
        for name, ids in acked.items():
            assert [e.id for e in mem.iter_entries(name)] == ids, name
        assert mem.store(buffers["b"], keys, actions, q).ids[0] == acked[buffers["b"]][-1] + 1


# -- `scorecard shards run` -------------------------------------------------------------------------


def test_shards_run_starts_the_fleet_and_ctrl_c_stops_all_of_it(tmp_path: Path) -> None:
    ports = {"one": free_port(), "two": free_port()}
    listen = free_port()
    shards = [{"name": n, "address": f"127.0.0.1:{p}", "data_dir": f"data/{n}"} for n, p in ports.items()]
    shard_map = {"proxy": {"listen": f"127.0.0.1:{listen}"}, "shards": shards}
    path = tmp_path / "shards.yaml"
    path.write_text(yaml.safe_dump(shard_map))
    env = {k: v for k, v in os.environ.items() if not k.startswith("SCORECARD_")}
    with open(tmp_path / "run.log", "wb") as log:
        # Its own session: if it fails, the finally below ends its shards and nginx with it.
        proc = subprocess.Popen([sys.executable, "-m", "scorecard.cli.main", "shards", "run", str(path)],
                                stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)  # fmt: skip
    url = f"http://127.0.0.1:{listen}"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if httpx.get(f"{url}/readyz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        assert proc.poll() is None, (tmp_path / "run.log").read_text()
        with MemoryClient(url) as mem:
            mem.create_buffer("run-check", dim=4, num_actions=3)
            assert mem.store("run-check", np.eye(4), [0, 1, 2, 0], [0.1, 0.2, 0.3, 0.4]).ids == [1, 2, 3, 4]
        holder = shard_for(ShardMap.model_validate(shard_map), "run-check")
        assert (tmp_path / "data" / holder).is_dir()  # relative to the shard map's folder
        # The proxy can answer before `run` has seen it ready: Ctrl-C then interrupts the
        # start-up (exit 130). The line it prints once up is the moment to press it.
        while "proxy at" not in (tmp_path / "run.log").read_text():
            assert time.monotonic() < deadline and proc.poll() is None, (tmp_path / "run.log").read_text()
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0, (tmp_path / "run.log").read_text()
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever of its group is left
        except ProcessLookupError:
            pass
        proc.wait()
    for port in (listen, *ports.values()):
        with pytest.raises(OSError):
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
