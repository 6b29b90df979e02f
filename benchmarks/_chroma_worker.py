"""Peer side of memory_bench.py: Chroma's own HTTP client, run in Chroma's venv.

argv: port, JSON list of sizes, time budget per case (s), directory with keys_N.npy / queries_N_B.npy.
Prints one JSON line: {"N=.. batch=..": {"p50_ms", "p99_ms", "req_per_s"}}.
"""

import json
import sys
import time
from pathlib import Path

import chromadb
import numpy as np

K = 5


def main() -> None:
    port, sizes, budget, data = int(sys.argv[1]), json.loads(sys.argv[2]), float(sys.argv[3]), Path(sys.argv[4])
    client = chromadb.HttpClient(host="127.0.0.1", port=port)
    out = {}
    for n in sizes:
        keys = np.load(data / f"keys_{n}.npy")
        col = client.create_collection(f"n{n}", metadata={"hnsw:space": "cosine"})
        for start in range(0, n, 4096):
            chunk = keys[start : start + 4096]
            col.add(ids=[str(start + i) for i in range(len(chunk))], embeddings=chunk.tolist())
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
    print(json.dumps(out))


if __name__ == "__main__":
    main()
