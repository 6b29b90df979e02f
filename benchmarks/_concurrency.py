"""Start client processes together and count their requests (stdlib only: memory_bench.py and
the Chroma worker, which runs in Chroma's own venv, both use it)."""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from typing import Any


def concurrent_key(batch: int, processes: int, clients: int) -> str:
    """How both sides name a concurrent case; memory_bench.py matches ours to Chroma's by it."""
    return f"batch={batch}, {processes} process(es) x {clients} clients"


def run_together(target: Callable[..., None], args: tuple[Any, ...], processes: int, seconds: float) -> int:
    """Run `processes` spawned `target(*args, ready, go, out)`: each connects, releases `ready`,
    waits for `go`, runs for `seconds` and puts its request count on `out`. Returns the sum."""
    return sum(gather_together(target, args, processes, seconds))


def gather_together(target: Callable[..., None], args: tuple[Any, ...], processes: int, seconds: float) -> list[Any]:
    """The same, returning what each process put on `out` (in the order they finished)."""
    ctx = multiprocessing.get_context("spawn")
    out, ready, go = ctx.Queue(), ctx.Semaphore(0), ctx.Event()
    procs = [ctx.Process(target=target, args=(*args, ready, go, out)) for _ in range(processes)]
    for p in procs:
        p.start()
    for _ in procs:
        ready.acquire(timeout=120)
    go.set()
    results = [out.get(timeout=seconds + 60) for _ in procs]
    for p in procs:
        p.join()
    return results
