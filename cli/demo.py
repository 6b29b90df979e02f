"""The memory demo: a local service (or embedded engine), filled, queried, relabelled, inspected."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from scorecard.client import MemoryClient
from scorecard.client.local import local_service

DIM, ACTIONS = 128, 29  # the agent's f_c output size and the 29 actions of the paper


def run_memory_demo(memory: str, entries: int, console: Console | None = None) -> None:
    console = console or Console()
    with tempfile.TemporaryDirectory(prefix="scorecard-demo-") as tmp:
        if memory == "serve":
            with local_service(Path(tmp) / "data") as url:
                console.print(f"[bold]memory service[/] started at {url}")
                _exercise(MemoryClient(url), entries, console)
        else:
            _exercise(MemoryClient(memory), entries, console)


def _exercise(mem: MemoryClient, n: int, console: Console) -> None:
    rng = np.random.default_rng(0)
    with mem:
        mem.create_buffer("demo", dim=DIM, num_actions=ACTIONS, capacity=512)
        # Scorecards as the trainer writes them: key f_c(h_{t-k}), action a_{t-k}, Q_bar = tanh(V + A).
        start = time.perf_counter()
        for chunk in np.array_split(np.arange(n), max(1, n // 100)):
            mem.store("demo", rng.normal(size=(len(chunk), DIM)), rng.integers(0, ACTIONS, len(chunk)),
                      np.tanh(rng.normal(size=len(chunk))), agent_ids=[f"robot-{i % 4}" for i in chunk],
                      sources="train")  # fmt: skip
        store_s = time.perf_counter() - start
        kept = " (FIFO keeps the newest 512)" if n > 512 else ""
        console.print(f"stored {n} entries in {store_s * 1e3:.0f} ms{kept}")

        queries = rng.normal(size=(8, DIM))
        start = time.perf_counter()
        hits = mem.query("demo", queries, k=5)
        console.print(f"queried a batch of 8 in {(time.perf_counter() - start) * 1e3:.2f} ms")
        table = Table(title="top-5 for query 0 (alpha = softmax of cosine / tau over the top-K)")
        for col in ("id", "cosine", "alpha", "action", "Q_bar"):
            table.add_column(col, justify="right")
        for j in range(hits.k):
            table.add_row(str(hits.ids[0, j]), f"{hits.similarities[0, j]:.3f}", f"{hits.weights[0, j]:.3f}",
                          str(hits.actions[0, j]), f"{hits.q[0, j]:+.3f}")  # fmt: skip
        console.print(table)
        console.print(f"pooled Q_bar of query 0: {hits.pooled_q[0]:+.3f}")

        target = int(hits.ids[0, 0])
        mem.relabel("demo", target, -1.0, reason="curator: this led to a human collision")
        after = mem.query("demo", queries[:1], k=5)
        console.print(f"curator relabelled entry {target} to -1: pooled Q_bar {hits.pooled_q[0]:+.3f} -> "
                      f"{after.pooled_q[0]:+.3f}")  # fmt: skip
        entry = mem.get_entry("demo", target)
        console.print(f"audit: {entry.history[-1].old_q:+.3f} -> {entry.history[-1].new_q:+.3f} by "
                      f"{entry.history[-1].who!r} ({entry.history[-1].reason})")  # fmt: skip

        stats = mem.get_buffer("demo")
        summary = Table(title=f"buffer {stats.name!r}")
        summary.add_column("stat")
        summary.add_column("value", justify="right")
        for key in ("size", "capacity", "inserted_total", "evicted_total", "relabeled_total", "queries_total",
                    "oldest_id", "newest_id"):  # fmt: skip
            summary.add_row(key, str(getattr(stats, key)))
        summary.add_row("by_agent", ", ".join(f"{k}={v}" for k, v in sorted(stats.by_agent.items())))
        summary.add_row("q histogram", " ".join(str(c) for c in stats.q_histogram.counts))
        console.print(summary)
