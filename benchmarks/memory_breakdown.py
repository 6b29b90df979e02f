"""Where a memory request's time goes, piece by piece (figures quoted in BENCHMARKS.md).

    .venv/bin/python benchmarks/memory_breakdown.py

Prints medians of: the server's own work per request, measured in-process through the ASGI app
(a batch-1 query against N=512 versus /healthz); msgpack encoding and decoding of a batch-64
answer, and the server's encoding and the SDK's decoding of it in the previous and the current
answer layout side by side; a 1,000-entry store request's encoding (SDK) and decoding and
validation (server) as a list of entry objects and as columns; the N=4096 x 128 product with one
and with two BLAS threads; and the
loopback round trip of a hello-world route under uvicorn with http.client, the floor of any
Python HTTP call here.
"""

from __future__ import annotations

import asyncio
import http.client
import socket
import subprocess
import sys
import textwrap
import time
import timeit
from collections.abc import Callable
from typing import Any

import httpx
import numpy as np
from threadpoolctl import threadpool_limits

from scorecard.client._http_backend import _columns_payload
from scorecard.client.types import Retrieval
from scorecard.service import codec
from scorecard.service.api import create_app
from scorecard.service.api.routes import query_payload
from scorecard.service.config import Settings
from scorecard.service.engine import EntryBatch, MemoryEngine
from scorecard.service.engine.buffer import QueryOutcome
from scorecard.service.schemas import BufferConfig, QueryResponse, StoreRequest

DIM, ACTIONS = 128, 29


def previous_payload(outcome: QueryOutcome) -> dict[str, Any]:
    """The query answer as the first wire format sent it: every per-row vector an array extension."""
    r = outcome.result
    rows = [
        {
            "ids": r.ids[i].tolist(),
            "similarities": r.similarities[i],
            "weights": r.weights[i],
            "actions": r.actions[i].tolist(),
            "q": r.q[i],
        }
        for i in range(r.ids.shape[0])
    ]
    return {"results": rows, "pooled": {"key": r.pooled_key, "action_hist": r.pooled_action_hist, "q": r.pooled_q}}


def previous_decode(blob: bytes) -> tuple[np.ndarray, ...]:
    """How the first SDK read an answer: validate QueryResponse, then stack rows."""
    m = QueryResponse.model_validate(codec.unpackb(blob))
    return (
        np.stack([np.asarray(x.ids, np.int64) for x in m.results]),
        np.stack([np.asarray(x.similarities, np.float32) for x in m.results]),
        np.stack([np.asarray(x.weights, np.float32) for x in m.results]),
        np.stack([np.asarray(x.actions, np.int64) for x in m.results]),
        np.stack([np.asarray(x.q, np.float32) for x in m.results]),
        np.asarray(m.pooled.key, np.float32),
    )


def answer_layouts(outcome: QueryOutcome) -> None:
    """Server encode and SDK decode of one answer, the previous layout beside the current one."""
    for name, make, decode in (("previous (per-row arrays, QueryResponse)", previous_payload, previous_decode),
                               ("current (per-row lists, Retrieval.from_payload)", query_payload,
                                lambda b: Retrieval.from_payload(codec.unpackb(b)))):  # fmt: skip
        blob = codec.packb(make(outcome))
        enc = median_us(lambda: codec.packb(make(outcome)), 50)  # noqa: B023 - used at once
        dec = median_us(lambda: decode(blob), 50)  # noqa: B023
        print(
            f"  batch-{outcome.result.ids.shape[0]} answer, {name}: {len(blob)} bytes, "
            f"server encode {enc:.0f} us, SDK decode {dec:.0f} us"
        )


def entries_payload(cols: dict[str, Any]) -> list[dict[str, Any]]:
    """The store request as a list of entry objects, as the SDK sent it before the columns form
    (the API still accepts it): key, action and q per entry (the only fields `store_forms` uses)."""
    actions, q = np.asarray(cols["actions"]).tolist(), np.asarray(cols["q"], dtype=np.float64).tolist()
    return [{"key": key, "action": a, "q": v} for key, a, v in zip(cols["keys"], actions, q)]


def store_forms(n: int = 1000) -> None:
    """A store request's CPU outside the engine, both wire forms: what the columns form saves."""
    rng = np.random.default_rng(2)
    cols = {"keys": rng.normal(size=(n, DIM)).astype(np.float32), "actions": rng.integers(0, ACTIONS, n),
            "q": rng.uniform(-1, 1, n)}  # fmt: skip
    for form, make in (("entries", entries_payload), ("columns", _columns_payload)):

        def encode() -> bytes:
            return codec.packb({form: make(cols)})  # noqa: B023 - used at once

        def decode(blob: bytes) -> EntryBatch:
            body = StoreRequest.model_validate(codec.unpackb(blob))
            return EntryBatch.from_request(body.entries, body.columns, DIM)

        blob = encode()
        print(
            f"  {n}-entry store as {form}: {len(blob)} bytes, SDK encode {median_us(encode, 5):.0f} us, "
            f"server decode + validate {median_us(lambda: decode(blob), 5):.0f} us"
        )  # noqa: B023


def median_us(fn: Callable[[], object], number: int, repeat: int = 7) -> float:
    return float(np.median(timeit.repeat(fn, number=number, repeat=repeat))) / number * 1e6


def filled_engine(n: int) -> MemoryEngine:
    engine = MemoryEngine(None)
    buffer, _ = engine.create_buffer(BufferConfig(name="x", dim=DIM, num_actions=ACTIONS, capacity=n))
    rng = np.random.default_rng(0)
    buffer.store_batch(EntryBatch.from_columns(rng.normal(size=(n, DIM)), rng.integers(0, ACTIONS, n),
                                               rng.uniform(-1, 1, n)))  # fmt: skip
    return engine


def asgi_per_request_us(path: str, body: bytes, app: object, n: int = 2000) -> float:
    headers = [(b"content-type", codec.MSGPACK.encode()), (b"accept", codec.MSGPACK.encode()),
               (b"content-length", str(len(body)).encode())]  # fmt: skip

    async def call() -> None:
        scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
                 "scheme": "http", "path": path, "raw_path": path.encode(), "query_string": b"",
                 "root_path": "", "headers": headers, "client": ("127.0.0.1", 1),
                 "server": ("127.0.0.1", 2), "state": {}}  # fmt: skip
        sent = False

        async def receive() -> dict:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            await asyncio.sleep(10)
            return {"type": "http.disconnect"}

        async def send(message: dict) -> None:
            pass

        await app(scope, receive, send)  # type: ignore[operator]

    async def run() -> float:
        for _ in range(200):
            await call()
        start = time.perf_counter()
        for _ in range(n):
            await call()
        return (time.perf_counter() - start) / n * 1e6

    return asyncio.run(run())


HELLO = textwrap.dedent("""
    from fastapi import FastAPI, Request, Response
    app = FastAPI()
    @app.post("/q")
    async def q(request: Request) -> Response:
        await request.body()
        return Response(b'{"a":1}', media_type="application/json")
""")


def hello_round_trip_ms(workdir: str) -> float:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with open(f"{workdir}/hello_app.py", "w") as f:
        f.write(HELLO)
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "hello_app:app", "--port", str(port), "--loop",
                             "uvloop", "--http", "httptools", "--log-level", "warning", "--no-access-log"],
                            cwd=workdir)  # fmt: skip
    try:
        for _ in range(100):
            try:
                httpx.post(f"http://127.0.0.1:{port}/q", timeout=1)
                break
            except httpx.HTTPError:
                time.sleep(0.1)
        conn = http.client.HTTPConnection("127.0.0.1", port)

        def one() -> None:
            conn.request("POST", "/q", body=b"x" * 600, headers={"content-type": "application/json"})
            conn.getresponse().read()

        for _ in range(200):
            one()
        samples = []
        for _ in range(3000):
            t = time.perf_counter()
            one()
            samples.append(time.perf_counter() - t)
        return float(np.median(samples)) * 1e3
    finally:
        proc.terminate()
        proc.wait(10)


def main() -> None:
    import tempfile

    rng = np.random.default_rng(1)
    small = filled_engine(512)
    app = create_app(Settings(data_dir=None), engine=small)
    query = codec.packb({"queries": rng.normal(size=(1, DIM)).astype(np.float32), "k": 5, "tau": 1.0})
    print(f"server work per request, in-process ASGI, N=512 batch-1 query: "
          f"{asgi_per_request_us('/v1/buffers/x/query', query, app):.0f} us")  # fmt: skip
    print(f"server work per request, in-process ASGI, /healthz: {asgi_per_request_us('/healthz', b'', app):.0f} us")

    big = filled_engine(4096)
    outcome = big.buffer("x").query(rng.normal(size=(64, DIM)).astype(np.float32), 5, 1.0)
    payload = query_payload(outcome)
    blob = codec.packb(payload)
    print(f"batch-64 answer: msgpack encode {median_us(lambda: codec.packb(payload), 50):.0f} us, "
          f"decode {median_us(lambda: codec.unpackb(blob), 50):.0f} us")  # fmt: skip
    answer_layouts(outcome)
    store_forms()

    keys = rng.normal(size=(4096, DIM)).astype(np.float32)
    q = rng.normal(size=(1, DIM)).astype(np.float32)
    for threads in (1, 2):
        with threadpool_limits(threads, user_api="blas"):
            print(f"N=4096 x {DIM} product, batch 1, {threads} BLAS thread(s): "
                  f"{median_us(lambda: q @ keys.T, 300):.1f} us")  # fmt: skip

    with tempfile.TemporaryDirectory() as workdir:
        print(f"hello-world FastAPI round trip (uvicorn, http.client): {hello_round_trip_ms(workdir):.3f} ms p50")


if __name__ == "__main__":
    main()
