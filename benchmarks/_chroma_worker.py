"""Peer side of memory_bench.py: Chroma's own HTTP clients, run in Chroma's venv.

argv: port, JSON list of sizes, time budget per case (s), directory with keys_N.npy /
queries_N_B.npy, JSON list of concurrent cases [[batch, processes, clients, seconds], ...] run on
the N=4096 collection with Chroma's AsyncHttpClient (the same layout as our concurrent SDK clients).
Prints one JSON line: {"N=.. batch=..": {"p50_ms", "p99_ms", "req_per_s"}, ...,
"concurrent": {"batch=.., P process(es) x C clients": queries_per_s}}.
"""

import asyncio
import json
import sys
import time
from pathlib import Path

import chromadb
import numpy as np

from _concurrency import concurrent_key, run_together  # benchmarks/ is this script's folder

K = 5
CONCURRENT_N = 4096


def sequential(client, n: int, keys: np.ndarray, data: Path, budget: float) -> dict:
    col = client.create_collection(f"n{n}", metadata={"hnsw:space": "cosine"})
    for start in range(0, n, 4096):
        chunk = keys[start : start + 4096]
        col.add(ids=[str(start + i) for i in range(len(chunk))], embeddings=chunk.tolist())
    out = {}
    for batch in (1, 64):
        queries = np.load(data / f"queries_{n}_{batch}.npy").tolist()
        iters = 300 if batch == 1 else 100
        for _ in range(20):
            col.query(query_embeddings=queries, n_results=K, include=["distances"])
        samples = []
        t0 = time.perf_counter()
        while len(samples) < iters or time.perf_counter() - t0 < budget:
            t = time.perf_counter()
            col.query(query_embeddings=queries, n_results=K, include=["distances"])
            samples.append(time.perf_counter() - t)
            if len(samples) >= 20 * iters:
                break
        a = np.asarray(samples)
        out[f"N={n} batch={batch}"] = {
            "p50_ms": float(np.percentile(a, 50) * 1e3),
            "p99_ms": float(np.percentile(a, 99) * 1e3),
            "req_per_s": len(a) / float(a.sum()),
        }
    return out


def _client_process(port: int, batch: int, clients: int, seconds: float, data: str, ready, go, out) -> None:
    queries = np.load(Path(data) / f"queries_{CONCURRENT_N}_{batch}.npy").tolist()

    async def run() -> int:
        cols = []
        for _ in range(clients):
            client = await chromadb.AsyncHttpClient(host="127.0.0.1", port=port)
            cols.append(await client.get_collection(f"n{CONCURRENT_N}"))
        await asyncio.gather(*[c.query(query_embeddings=queries, n_results=K, include=["distances"]) for c in cols])
        ready.release()
        await asyncio.to_thread(go.wait)
        done = 0
        stop_at = time.perf_counter() + seconds

        async def worker(col) -> None:
            nonlocal done
            while time.perf_counter() < stop_at:
                await col.query(query_embeddings=queries, n_results=K, include=["distances"])
                done += 1

        await asyncio.gather(*[worker(c) for c in cols])
        return done

    out.put(asyncio.run(run()))


def concurrent(port: int, batch: int, processes: int, clients: int, seconds: float, data: Path) -> float:
    """Queries per second for processes x clients concurrent AsyncHttpClients, all connected first."""
    done = run_together(_client_process, (port, batch, clients, seconds, str(data)), processes, seconds)
    return done * batch / seconds


def main() -> None:
    port, sizes, budget, data = int(sys.argv[1]), json.loads(sys.argv[2]), float(sys.argv[3]), Path(sys.argv[4])
    cases = json.loads(sys.argv[5]) if len(sys.argv) > 5 else []
    client = chromadb.HttpClient(host="127.0.0.1", port=port)
    out: dict = {}
    for n in sizes:
        out.update(sequential(client, n, np.load(data / f"keys_{n}.npy"), data, budget))
    if CONCURRENT_N in sizes:
        out["concurrent"] = {concurrent_key(b, p, c): concurrent(port, b, p, c, s, data) for b, p, c, s in cases}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
