"""Memory service benchmark: query latency and throughput, store throughput, and a peer (Chroma).

    .venv/bin/python benchmarks/memory_bench.py                 # full run, prints markdown tables
    .venv/bin/python benchmarks/memory_bench.py --quick         # fewer sizes and repetitions
    .venv/bin/python benchmarks/memory_bench.py --chroma-venv .venv-chroma   # add the peer

Everything runs side by side in one run on this machine, on the same keys and queries:
(a) numpy brute force, the floor: unit keys precomputed, one matmul, argpartition, softmax;
(b) the embedded backend (MemoryClient("memory://")); (c) the SDK over HTTP on loopback;
(d) a raw http.client request with a pre-encoded msgpack body to the same server;
(e) Chroma (`chroma run` + its HttpClient, in its own venv: scripts/setup-bench.sh), and its
AsyncHttpClient in the same concurrent layouts as our async SDK clients.
Latencies are per request (a batch of 1 or 64 queries); medians and 99th percentiles.
"""

from __future__ import annotations

import argparse
import asyncio
import http.client
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from _concurrency import concurrent_key, run_together  # benchmarks/, shared with the Chroma worker
from scorecard.client import AsyncMemoryClient, MemoryClient
from scorecard.service import codec
from scorecard.service.engine.blas import limit_blas_threads

DIM, K, ACTIONS = 128, 5, 29
ROOT = Path(__file__).resolve().parents[1]
# (batch, processes, clients): concurrent clients at N=4096, the same layouts for ours and Chroma's
CONCURRENT_CASES = ((1, 1, 16), (1, 3, 8), (64, 1, 8), (64, 3, 4))


def percentiles(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples)
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def time_calls(fn: Callable[[], object], min_iters: int, budget_s: float) -> dict[str, float]:
    for _ in range(min(50, min_iters)):  # warm-up
        fn()
    samples = []
    start = time.perf_counter()
    while len(samples) < min_iters or time.perf_counter() - start < budget_s:
        t = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t)
        if len(samples) >= 20 * min_iters:
            break
    p50, p99 = percentiles(samples)
    return {"p50_ms": p50 * 1e3, "p99_ms": p99 * 1e3, "req_per_s": len(samples) / sum(samples)}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if httpx.get(url, timeout=1).status_code < 500:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"{url} did not come up")


def start_server(data_dir: Path, durability: str = "full") -> tuple[subprocess.Popen, str]:
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "scorecard.cli.main", "serve", "--port", str(port), "--data-dir", str(data_dir),
         "--durability", durability, "--log-level", "warning"],
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    wait_http(url + "/readyz")
    return proc, url


def floor_search(unit: np.ndarray) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    def search(queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qn = queries / np.linalg.norm(queries, axis=1, keepdims=True)
        sims = qn @ unit.T
        part = np.argpartition(-sims, K - 1, axis=1)[:, :K]
        top = np.take_along_axis(sims, part, axis=1)
        e = np.exp(top - top.max(axis=1, keepdims=True))
        return part, e / e.sum(axis=1, keepdims=True)

    return search


class RawHTTP:
    """http.client with a body encoded once: the floor for one HTTP round trip to our server."""

    def __init__(self, url: str, path: str, body: bytes) -> None:
        host, port = url.removeprefix("http://").split(":")
        self.conn = http.client.HTTPConnection(host, int(port))
        self.path, self.body = path, body
        self.headers = {"content-type": codec.MSGPACK, "accept": codec.MSGPACK}

    def __call__(self) -> object:
        self.conn.request("POST", self.path, body=self.body, headers=self.headers)
        response = self.conn.getresponse()
        data = response.read()
        if response.status != 200:
            raise RuntimeError(data[:200])
        return codec.unpackb(data)


def _client_process(url: str, name: str, batch: int, clients: int, seconds: float, ready: Any, go: Any,
                    out: Any) -> None:  # fmt: skip
    rng = np.random.default_rng(5)
    queries = rng.normal(size=(batch, DIM)).astype(np.float32)

    async def run() -> int:
        mems = [AsyncMemoryClient(url) for _ in range(clients)]
        await asyncio.gather(*[m.query(name, queries, k=K) for m in mems])  # connect and warm up
        ready.release()
        await asyncio.to_thread(go.wait)
        done = 0
        stop_at = time.perf_counter() + seconds

        async def worker(mem: AsyncMemoryClient) -> None:
            nonlocal done
            while time.perf_counter() < stop_at:
                await mem.query(name, queries, k=K)
                done += 1

        await asyncio.gather(*[worker(m) for m in mems])
        for m in mems:
            await m.close()
        return done

    out.put(asyncio.run(run()))


def concurrent_throughput(url: str, name: str, batch: int, processes: int, clients: int, seconds: float) -> float:
    """Queries per second answered for `processes` x `clients` concurrent async SDK clients, as in a
    fleet; all clients connect first, then run for the same `seconds` window."""
    requests = run_together(_client_process, (url, name, batch, clients, seconds), processes, seconds)
    return requests * batch / seconds


def store_throughput(mem: MemoryClient, name: str, batch: int, batches: int) -> float:
    rng = np.random.default_rng(7)
    keys = rng.normal(size=(batch, DIM)).astype(np.float32)
    actions = rng.integers(0, ACTIONS, batch)
    q = rng.uniform(-1, 1, batch)
    mem.store(name, keys, actions, q)  # warm-up
    start = time.perf_counter()
    for _ in range(batches):
        mem.store(name, keys, actions, q)
    return batch * batches / (time.perf_counter() - start)


def paced_load(url: str, name: str, dim: int, query_rate: float, store_rate: float, entries: int,
               seconds: float) -> list[list[float]]:  # fmt: skip
    """Open-loop load, as robots make it: queries (batch 1) and stores (one episode's entries)
    sent on a fixed schedule whatever the answers' speed; latency counts from the scheduled time."""
    rng = np.random.default_rng(11)
    query = rng.normal(size=(1, dim)).astype(np.float32)
    keys = rng.normal(size=(entries, dim)).astype(np.float32)
    actions, q = rng.integers(0, ACTIONS, entries), rng.uniform(-1, 1, entries)

    async def run() -> list[list[float]]:
        mems = [AsyncMemoryClient(url) for _ in range(32)]
        await asyncio.gather(*[m.query(name, query, k=K) for m in mems])  # connect and warm up
        lat: list[list[float]] = [[], []]
        loop = asyncio.get_running_loop()
        start = loop.time()
        tasks = []

        async def one(i: int, kind: int, due: float) -> None:
            await asyncio.sleep(max(0.0, due - loop.time()))
            mem = mems[i % len(mems)]
            if kind == 0:
                await mem.query(name, query, k=K)
            else:
                await mem.store(name, keys, actions, q, sources="online")
            lat[kind].append(loop.time() - due)

        for kind, rate in ((0, query_rate), (1, store_rate)):
            count = int(rate * seconds)
            tasks += [asyncio.create_task(one(i, kind, start + i / rate)) for i in range(count)]
        await asyncio.gather(*tasks)
        for m in mems:
            await m.close()
        return lat

    return asyncio.run(run())


def fleet_capacity(
    url: str, hz: float, decisions_per_episode: int, entries_per_episode: int, seconds: float
) -> dict[str, Any]:
    """Robots at `hz` one service process can serve: from its saturated query rate (batch 1,
    concurrent async clients) and store rate (one episode's entries per request), each robot
    querying once per decision and storing once per episode; then the latency under that load,
    at 50% and 90% of it (open loop)."""
    from scorecard.trainer.config import MemoryConfig

    # The shipped agents' buffer size N; keys of the benchmark's DIM (128, above their proj_dim
    # of 64: a slightly dearer query, so the figure errs low).
    mc = MemoryConfig()
    name = "fleet-capacity"
    rng = np.random.default_rng(3)
    with MemoryClient(url) as mem:
        mem.create_buffer(name, dim=DIM, num_actions=ACTIONS, capacity=mc.capacity)
        mem.store(
            name,
            rng.normal(size=(mc.capacity, DIM)).astype(np.float32),
            rng.integers(0, ACTIONS, mc.capacity),
            rng.uniform(-1, 1, mc.capacity),
        )
        query_rate = concurrent_throughput(url, name, 1, 1, 16, seconds)
        store_rate = store_throughput(mem, name, entries_per_episode, 200) / entries_per_episode
    stores_per_robot = hz / decisions_per_episode
    robots = 1.0 / (hz / query_rate + stores_per_robot / store_rate)
    loads = {}
    for share in (0.5, 0.9):
        n = robots * share
        parts = paced_load(url, name, DIM, n * hz, n * stores_per_robot, entries_per_episode,
                           seconds)  # fmt: skip
        loads[f"{share:.0%}"] = {
            "robots": n,
            "query_p50_ms": percentiles(parts[0])[0] * 1e3,
            "query_p99_ms": percentiles(parts[0])[1] * 1e3,
            "store_p50_ms": percentiles(parts[1])[0] * 1e3 if parts[1] else None,
            "store_p99_ms": percentiles(parts[1])[1] * 1e3 if parts[1] else None,
        }
    return {
        "hz": hz,
        "decisions_per_episode": decisions_per_episode,
        "entries_per_episode": entries_per_episode,
        "buffer_capacity": mc.capacity,
        "key_dim": DIM,
        "query_requests_per_s": query_rate,
        "store_requests_per_s": store_rate,
        "robots_per_process": robots,
        "latency_at_load": loads,
    }


def chroma_bench(venv: Path, sizes: list[int], budget: float, workdir: Path, seconds: float) -> dict[str, dict]:
    """Start `chroma run` and measure its own HTTP clients from its own venv (a subprocess): one
    client in sequence per case, then concurrent async clients in the layouts of ours."""
    chroma = venv / "bin" / "chroma"
    port = free_port()
    env = {**os.environ, "ANONYMIZED_TELEMETRY": "False"}
    server = subprocess.Popen([str(chroma), "run", "--path", str(workdir / "chroma"), "--port", str(port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)  # fmt: skip
    try:
        wait_http(f"http://127.0.0.1:{port}/api/v2/heartbeat")
        out = subprocess.run(
            [str(venv / "bin" / "python"), str(ROOT / "benchmarks" / "_chroma_worker.py"), str(port),
             json.dumps(sizes), str(budget), str(workdir),
             json.dumps([[b, p, c, seconds] for b, p, c in CONCURRENT_CASES])],
            capture_output=True, text=True, check=True, env=env,
        )  # fmt: skip
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        server.terminate()
        server.wait(20)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="smaller sizes and time budgets")
    parser.add_argument("--chroma-venv", type=Path, default=None, help="venv with chromadb (peer benchmark)")
    parser.add_argument("--json", type=Path, default=None, help="also write the raw figures here")
    parser.add_argument(
        "--fleet-capacity", action="store_true", help="only the fleet figure: robots at --hz one service process serves"
    )
    parser.add_argument("--hz", type=float, default=3.0, help="decisions per second per robot")
    parser.add_argument("--decisions-per-episode", type=int, default=100)
    parser.add_argument(
        "--entries-per-episode",
        type=int,
        default=5,
        help="online entries a robot stores when an episode ends (top 5%%)",
    )
    args = parser.parse_args()
    if args.fleet_capacity:
        limit_blas_threads(1)
        workdir = Path(tempfile.mkdtemp(prefix="scorecard-bench-"))
        proc, url = start_server(workdir / "server")
        try:
            fleet = fleet_capacity(url, args.hz, args.decisions_per_episode, args.entries_per_episode,
                                   2.0 if args.quick else 5.0)  # fmt: skip
        finally:
            proc.terminate()
            proc.wait(20)
            shutil.rmtree(workdir, ignore_errors=True)
        print(
            f"one service process: {fleet['query_requests_per_s']:.0f} queries/s, "
            f"{fleet['store_requests_per_s']:.0f} stores/s -> {fleet['robots_per_process']:.0f} robots "
            f"at {args.hz:g} Hz"
        )
        for share, row in fleet["latency_at_load"].items():
            print(
                f"  at {share} of that ({row['robots']:.0f} robots): query p50 {row['query_p50_ms']:.2f} ms, "
                f"p99 {row['query_p99_ms']:.2f} ms; store p50 {row['store_p50_ms']:.2f} ms"
            )
        if args.json:
            args.json.write_text(json.dumps({"cpu_count": os.cpu_count(), "load_1min": os.getloadavg()[0],
                                             "fleet_capacity": fleet}, indent=2))  # fmt: skip
        return
    sizes = [512, 4096] if args.quick else [512, 4096, 65536]
    budget = 0.5 if args.quick else 2.0
    seconds = 2.0 if args.quick else 5.0  # window of each concurrent case
    limit_blas_threads(1)
    rng = np.random.default_rng(0)
    results: dict[str, object] = {"sizes": sizes, "dim": DIM, "k": K, "cpu_count": os.cpu_count()}
    latency: dict[str, dict] = {}
    workdir = Path(tempfile.mkdtemp(prefix="scorecard-bench-"))
    proc, url = start_server(workdir / "server")
    try:
        embedded = MemoryClient("memory://")
        sdk = MemoryClient(url)
        for n in sizes:
            name = f"n{n}"
            keys = rng.normal(size=(n, DIM)).astype(np.float32)
            actions = rng.integers(0, ACTIONS, n)
            q = np.tanh(rng.normal(size=n))
            for mem in (embedded, sdk):
                mem.create_buffer(name, dim=DIM, num_actions=ACTIONS, capacity=n)
                for chunk in np.array_split(np.arange(n), max(1, n // 4096)):
                    mem.store(name, keys[chunk], actions[chunk], q[chunk])
            np.save(workdir / f"keys_{n}.npy", keys)  # the peer gets the very same data
            floor = floor_search(keys / np.linalg.norm(keys, axis=1, keepdims=True))
            for batch in (1, 64):
                queries = rng.normal(size=(batch, DIM)).astype(np.float32)
                np.save(workdir / f"queries_{n}_{batch}.npy", queries)
                iters = 300 if batch == 1 else 100
                body = codec.packb({"queries": queries, "k": K, "tau": 1.0})
                raw = RawHTTP(url, f"/v1/buffers/{name}/query", body)
                row = {
                    "numpy floor": time_calls(lambda: floor(queries), iters, budget),
                    "embedded": time_calls(lambda: embedded.query(name, queries, k=K), iters, budget),
                    "SDK over HTTP": time_calls(lambda: sdk.query(name, queries, k=K), iters, budget),
                    "raw http.client": time_calls(raw, iters, budget),
                }
                latency[f"N={n} batch={batch}"] = row
                print(f"N={n:>6} batch={batch:>2}: " + ", ".join(
                    f"{k} {v['p50_ms']:.3f} ms" for k, v in row.items()), flush=True)  # fmt: skip
        results["latency"] = latency

        conc = {}
        for batch, procs, clients in CONCURRENT_CASES:
            key = concurrent_key(batch, procs, clients)
            conc[key] = concurrent_throughput(url, f"n{4096}", batch, procs, clients, seconds)
            print(f"concurrent SDK clients, N=4096, {key}: {conc[key]:.0f} queries/s", flush=True)
        results["concurrent_queries_per_s"] = conc

        stores = {}
        sdk.create_buffer("store", dim=DIM, num_actions=ACTIONS, capacity=100_000)
        embedded_durable_dir = workdir / "embedded"
        with MemoryClient(f"embedded:{embedded_durable_dir}") as durable:
            durable.create_buffer("store", dim=DIM, num_actions=ACTIONS, capacity=100_000)
            for batch in (100, 1000):
                batches = 20 if args.quick else 50
                stores[f"SDK over HTTP, batch {batch}"] = store_throughput(sdk, "store", batch, batches)
                stores[f"embedded, batch {batch}"] = store_throughput(durable, "store", batch, batches)
        results["durable_store_entries_per_s"] = stores
        for key, value in stores.items():
            print(f"durable store ({key}): {value:.0f} entries/s", flush=True)
        embedded.close()
        sdk.close()
    finally:
        proc.terminate()
        proc.wait(20)

    if args.chroma_venv is not None:
        results["chroma"] = chroma_bench(args.chroma_venv, sizes, budget, workdir, seconds)
        for key, row in results["chroma"].items():
            if key == "concurrent":
                for case, qps in row.items():
                    print(f"chroma concurrent clients, N=4096, {case}: {qps:.0f} queries/s", flush=True)
            else:
                print(f"chroma {key}: p50 {row['p50_ms']:.3f} ms, {row['req_per_s']:.0f} req/s", flush=True)
    shutil.rmtree(workdir, ignore_errors=True)
    print()
    print(markdown(results))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


def markdown(results: dict) -> str:
    lines = ["| case | backend | p50 ms | p99 ms | requests/s | queries/s |", "|---|---|---:|---:|---:|---:|"]
    chroma = results.get("chroma", {})
    for case, row in results["latency"].items():
        batch = int(case.split("batch=")[1])
        merged = dict(row)
        if case in chroma:
            merged["Chroma (HTTP)"] = chroma[case]
        for backend, r in merged.items():
            lines.append(f"| {case} | {backend} | {r['p50_ms']:.3f} | {r['p99_ms']:.3f} | {r['req_per_s']:.0f} | "
                         f"{r['req_per_s'] * batch:.0f} |")  # fmt: skip
    lat = results["latency"]
    lines += ["", "| ratio | value |", "|---|---:|"]
    if "N=4096 batch=1" in lat:
        row = lat["N=4096 batch=1"]
        lines.append(f"| embedded / numpy floor, N=4096 batch 1 (p50) | "
                     f"{row['embedded']['p50_ms'] / row['numpy floor']['p50_ms']:.2f} |")  # fmt: skip
        lines.append(f"| SDK / raw HTTP, N=4096 batch 1 (p50) | "
                     f"{row['SDK over HTTP']['p50_ms'] / row['raw http.client']['p50_ms']:.2f} |")  # fmt: skip
        small = lat["N=512 batch=1"]["embedded"]["p50_ms"]
        lines.append(f"| embedded latency growth N=512 -> 4096 (p50) | {row['embedded']['p50_ms'] / small:.2f} |")
        small_http = lat["N=512 batch=1"]["SDK over HTTP"]["p50_ms"]
        lines.append(f"| SDK over HTTP latency growth N=512 -> 4096 (p50) | "
                     f"{row['SDK over HTTP']['p50_ms'] / small_http:.2f} |")  # fmt: skip
        if "N=4096 batch=1" in chroma:
            ours = lat["N=4096 batch=1"]["SDK over HTTP"]["req_per_s"]
            ratio = ours / chroma["N=4096 batch=1"]["req_per_s"]
            lines.append(f"| SDK over HTTP / Chroma queries/s, N=4096 batch 1 | {ratio:.2f} |")
        if "N=4096 batch=64" in chroma:
            ours = lat["N=4096 batch=64"]["SDK over HTTP"]["req_per_s"]
            ratio = ours / chroma["N=4096 batch=64"]["req_per_s"]
            lines.append(f"| SDK over HTTP / Chroma queries/s, N=4096 batch 64 | {ratio:.2f} |")
    chroma_conc = chroma.get("concurrent", {})
    for key, value in results["concurrent_queries_per_s"].items():
        lines.append(f"| concurrent SDK clients, N=4096, {key}: queries/s | {value:.0f} |")
        if key in chroma_conc:
            lines.append(f"| concurrent Chroma clients, N=4096, {key}: queries/s | {chroma_conc[key]:.0f} |")
            lines.append(f"| ours / Chroma, concurrent clients, N=4096, {key} | {value / chroma_conc[key]:.2f} |")
    for key, value in results["durable_store_entries_per_s"].items():
        lines.append(f"| durable store, {key}: entries/s | {value:.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
