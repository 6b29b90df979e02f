"""Client-side CPU per batch-1 query (N=4096, dim 128), the figures behind BENCHMARKS.md's
"what changed on the client side".

    .venv/bin/python benchmarks/client_cpu.py

Starts `scorecard serve` on loopback and, three rounds each, times 1,000 sequential queries of
(a) a raw http.client request with a pre-encoded msgpack body and (b) `MemoryClient.query`, then
16 concurrent `AsyncMemoryClient`s of 300 queries each. Prints p50 wall time and this process's
CPU time per query (`time.process_time`): CPU is less sensitive than wall time to what else the
machine is doing, and it is the client's share of the 2 cores that limits the request rate.
"""

from __future__ import annotations

import asyncio
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from memory_bench import DIM, K, RawHTTP, start_server
from scorecard.client import AsyncMemoryClient, MemoryClient
from scorecard.service import codec


def sequential(fn: Callable[[], object], n: int = 1000) -> tuple[float, float]:
    """-> (p50 wall ms, client CPU us) per call."""
    for _ in range(100):
        fn()
    walls = []
    cpu0 = time.process_time()
    for _ in range(n):
        t = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t)
    return float(np.median(walls)) * 1e3, (time.process_time() - cpu0) / n * 1e6


async def concurrent(url: str, queries: np.ndarray, clients: int = 16, n: int = 300) -> tuple[float, float]:
    """-> (requests/s, client CPU us per request) for `clients` async clients."""
    mems = [AsyncMemoryClient(url) for _ in range(clients)]
    await asyncio.gather(*[m.query("b", queries, k=K) for m in mems])

    async def worker(mem: AsyncMemoryClient) -> None:
        for _ in range(n):
            await mem.query("b", queries, k=K)

    cpu0, t0 = time.process_time(), time.perf_counter()
    await asyncio.gather(*[worker(m) for m in mems])
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    for m in mems:
        await m.close()
    return clients * n / wall, cpu / (clients * n) * 1e6


def main() -> None:
    proc, url = start_server(Path(tempfile.mkdtemp(prefix="scorecard-cpu-")))
    try:
        rng = np.random.default_rng(0)
        with MemoryClient(url) as mem:
            mem.create_buffer("b", dim=DIM, num_actions=29, capacity=4096)
            for _ in range(4):
                mem.store(
                    "b",
                    rng.standard_normal((1024, DIM)).astype(np.float32),
                    rng.integers(0, 29, 1024),
                    rng.uniform(-1, 1, 1024),
                )
            q = rng.standard_normal((1, DIM)).astype(np.float32)
            raw = RawHTTP(url, "/v1/buffers/b/query", codec.packb({"queries": q, "k": K, "tau": 1.0}))
            for _ in range(3):
                for name, fn in (("raw http.client", raw), ("MemoryClient", lambda: mem.query("b", q, k=K))):
                    wall, cpu = sequential(fn)
                    print(f"{name:16s} p50 {wall:.3f} ms, client CPU {cpu:.0f} us/query")
                rate, cpu = asyncio.run(concurrent(url, q))
                print(f"{'16 async clients':16s} {rate:.0f} req/s, client CPU {cpu:.0f} us/query")
    finally:
        proc.kill()


if __name__ == "__main__":
    main()
