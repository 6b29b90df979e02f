"""Sharded memory service benchmark: throughput of 2 shards against 1, behind the same nginx proxy.

    .venv/bin/python benchmarks/shard_bench.py            # writes benchmarks/results/shard_bench.{json,md}
    .venv/bin/python benchmarks/shard_bench.py --quick    # shorter windows, fewer repeats

One run, side by side, on the same buffers and load: (a) one shard reached directly (no proxy),
(b) one shard behind the shard proxy (nginx, `scorecard.service.sharding`), (c) two shards behind
it. Four buffers of 4096 entries (128-d keys), named so that two live on each shard of (c). The
load: client processes (spawned), each with async SDK clients that send batch-1 top-5 queries, or
durable stores of 8 entries, back to back; client i of a process works on buffer i % 4. Each case
runs for a fixed window after every client has connected; the cases take turns within each repeat
so that a change in the machine's load falls on all of them. Reported: requests/s per repeat and
their median, the ratio to (b), and the CPU seconds that the shards, nginx and the clients used
per window: on a small machine the clients take much of it. The machine's cores and load
average are recorded.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from _concurrency import gather_together  # benchmarks/
from scorecard.client import AsyncMemoryClient, MemoryClient
from scorecard.service.sharding import Proxy, Shard, ShardMap, shard_for
from scorecard.service.sharding.fleet import Fleet

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
DIM, K, ACTIONS, ENTRIES, STORE_BATCH = 128, 5, 29, 4096, 8
LAYOUTS = ("1 shard, direct", "1 shard, nginx", "2 shards, nginx")
BASELINE = "1 shard, nginx"


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def shard_map(names: list[str], base: Path, workers: int) -> ShardMap:
    shards = [Shard(name=n, address=f"127.0.0.1:{free_port()}", data_dir=base / n) for n in names]
    return ShardMap(proxy=Proxy(listen=f"127.0.0.1:{free_port()}", workers=workers), shards=shards)


def buffer_names(two: ShardMap, per_shard: int) -> list[str]:
    """Buffers spread evenly over the two shards of `two`, interleaved (client i gets buffer i % n)."""
    by_shard: dict[str, list[str]] = {s.name: [] for s in two.shards}
    for i in range(10_000):
        name = f"bench-{i}"
        held = by_shard[shard_for(two, name)]
        if len(held) < per_shard:
            held.append(name)
    return [n for pair in zip(*by_shard.values()) for n in pair]


def _client_process(url: str, names: list[str], workload: str, clients: int, seconds: float, ready: Any, go: Any,
                    out: Any) -> None:  # fmt: skip
    rng = np.random.default_rng(os.getpid())
    query = rng.normal(size=(1, DIM)).astype(np.float32)
    keys = rng.normal(size=(STORE_BATCH, DIM)).astype(np.float32)
    actions, q = rng.integers(0, ACTIONS, STORE_BATCH), rng.uniform(-1, 1, STORE_BATCH)

    async def run() -> int:
        mems = [AsyncMemoryClient(url) for _ in range(clients)]

        async def call(i: int) -> None:
            name = names[i % len(names)]
            if workload == "query":
                await mems[i].query(name, query, k=K)
            else:
                await mems[i].store(name, keys, actions, q)

        await asyncio.gather(*[call(i) for i in range(clients)])  # connect and warm up
        ready.release()
        await asyncio.to_thread(go.wait)
        done = 0
        cpu_at = time.process_time()
        stop_at = time.perf_counter() + seconds

        async def worker(i: int) -> None:
            nonlocal done
            while time.perf_counter() < stop_at:
                await call(i)
                done += 1

        await asyncio.gather(*[worker(i) for i in range(clients)])
        cpu = time.process_time() - cpu_at
        for m in mems:
            await m.close()
        return {"requests": done, "cpu_s": cpu}

    out.put(asyncio.run(run()))


def cpu_seconds(pids: list[int]) -> float:
    """utime + stime of these processes and their children's threads, from /proc (Linux)."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])
    return total / tick


def process_tree(pid: int) -> list[int]:
    """pid and its children (nginx's master and its workers)."""
    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        children = []
    return [pid, *map(int, children)]


class Setup:
    """A layout running: its fleet (shards and proxy), the address clients use, and what to time."""

    def __init__(self, layout: str, fleet: Fleet) -> None:
        self.layout, self.fleet = layout, fleet
        self.direct = layout.endswith("direct")
        shard = fleet.shard_map.shards[0]
        self.url = f"http://{shard.address}" if self.direct else fleet.url

    def pids(self) -> dict[str, list[int]]:
        shards = [p.pid for p in self.fleet.shards.values()]
        proxy = [] if self.fleet.proxy is None or self.direct else process_tree(self.fleet.proxy.pid)
        return {"shards": shards, "nginx": proxy}


def preload(url: str, names: list[str]) -> None:
    rng = np.random.default_rng(0)
    with MemoryClient(url) as mem:
        for name in names:
            mem.create_buffer(name, dim=DIM, num_actions=ACTIONS, capacity=ENTRIES)
            for _ in range(ENTRIES // 512):
                mem.store(name, rng.normal(size=(512, DIM)).astype(np.float32), rng.integers(0, ACTIONS, 512),
                          rng.uniform(-1, 1, 512))  # fmt: skip


def measure(setup: Setup, names: list[str], workload: str, processes: int, clients: int,
            seconds: float) -> dict[str, float]:  # fmt: skip
    pids = setup.pids()
    before = {part: cpu_seconds(p) for part, p in pids.items()}
    clients_out = gather_together(_client_process, (setup.url, names, workload, clients, seconds), processes, seconds)
    # The servers' CPU is read around the whole call (their warm-up calls included: a few
    # requests); the clients' over the window only, by each process itself.
    used = {f"cpu_s_{part}": cpu_seconds(p) - before[part] for part, p in pids.items()}
    requests = sum(c["requests"] for c in clients_out)
    return {"req_per_s": requests / seconds, "requests": requests, **used,
            "cpu_s_clients": sum(c["cpu_s"] for c in clients_out)}  # fmt: skip


def table(results: dict[str, Any]) -> str:
    lines = []
    for workload, rows in results["cases"].items():
        base = rows[BASELINE]["median_req_per_s"]
        lines += [f"\n{workload} ({results['params']['processes']} client processes x "
                  f"{results['params']['clients']} async clients):\n",
                  "| layout | requests/s per repeat | median | vs 1 shard, nginx "
                  "| CPU s per window: shards, nginx, clients |",
                  "|---|---|---:|---:|---|"]  # fmt: skip
        for layout, row in rows.items():
            per = ", ".join(f"{r['req_per_s']:,.0f}" for r in row["repeats"])
            cpu = ", ".join("-" if part == "nginx" and layout.endswith("direct")
                            else f"{np.median([r[f'cpu_s_{part}'] for r in row['repeats']]):.1f}"
                            for part in ("shards", "nginx", "clients"))  # fmt: skip
            lines.append(f"| {layout} | {per} | {row['median_req_per_s']:,.0f} | "
                         f"{row['median_req_per_s'] / base:.2f}x | {cpu} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def report(results: dict[str, Any]) -> str:
    """The run's line (revision, cores, load) and its tables: what OUT.md holds."""
    params = results["params"]
    return (f"benchmarks/shard_bench.py at {results['commit']}: {results['cpu_count']} cores, 1-minute load "
            f"{results['load_1min_at_start']:.1f} at start, {results['load_1min_at_end']:.1f} at end; "
            f"{params['seconds']:g} s windows, {params['repeats']} repeats\n" + table(results))  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="2 s windows, 2 repeats")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=5.0, help="measuring window per case")
    parser.add_argument("--processes", type=int, default=2, help="client processes")
    parser.add_argument("--clients", type=int, default=8, help="async clients per process")
    parser.add_argument("--nginx-workers", type=int, default=1)
    parser.add_argument("--out", type=Path, default=RESULTS / "shard_bench", help="writes OUT.json and OUT.md")
    args = parser.parse_args()
    repeats, seconds = (2, 2.0) if args.quick else (args.repeats, args.seconds)
    base = Path(tempfile.mkdtemp(prefix="scorecard-shard-bench-"))
    two = shard_map(["s0", "s1"], base / "two", args.nginx_workers)
    one = shard_map(["s0"], base / "one", args.nginx_workers)
    names = buffer_names(two, 2)
    fleets = {"one": Fleet(one, base / "one" / "proxy"), "two": Fleet(two, base / "two" / "proxy")}
    load_1min = os.getloadavg()[0]
    try:
        for fleet in fleets.values():
            fleet.start()
            preload(fleet.url, names)
        setups = [Setup(LAYOUTS[0], fleets["one"]), Setup(LAYOUTS[1], fleets["one"]), Setup(LAYOUTS[2], fleets["two"])]
        runs: dict[str, dict[str, list[dict[str, float]]]] = {w: {s.layout: [] for s in setups}
                                                             for w in ("query", "store")}  # fmt: skip
        for repeat in range(repeats):
            for workload in runs:
                for setup in setups:
                    row = measure(setup, names, workload, args.processes, args.clients, seconds)
                    runs[workload][setup.layout].append(row)
                    print(f"repeat {repeat + 1}/{repeats} {workload:5s} {setup.layout:16s} "
                          f"{row['req_per_s']:8,.0f} req/s", file=sys.stderr)  # fmt: skip
    finally:
        for fleet in fleets.values():
            fleet.stop()
        shutil.rmtree(base, ignore_errors=True)
    results = {
        "command": "benchmarks/shard_bench.py" + (" --quick" if args.quick else ""),
        "commit": subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip(),  # fmt: skip
        "cpu_count": os.cpu_count(),
        "load_1min_at_start": load_1min,
        "load_1min_at_end": os.getloadavg()[0],
        "params": {
            "dim": DIM,
            "k": K,
            "entries_per_buffer": ENTRIES,
            "store_batch": STORE_BATCH,
            "buffers": names,
            "processes": args.processes,
            "clients": args.clients,
            "seconds": seconds,
            "repeats": repeats,
            "nginx_workers": args.nginx_workers,
            "durability": "full",
        },  # fmt: skip
        "cases": {
            w: {
                layout: {"median_req_per_s": float(np.median([r["req_per_s"] for r in rows])), "repeats": rows}
                for layout, rows in by_layout.items()
            }
            for w, by_layout in runs.items()
        },  # fmt: skip
    }
    text = report(results)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(results, indent=2) + "\n")
    args.out.with_suffix(".md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
