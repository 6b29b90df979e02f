"""The SDK: the same scenario on every backend (embedded, in-memory, HTTP msgpack, HTTP JSON)."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from scorecard.client import (
    APIConnectionError,
    APITimeoutError,
    AsyncMemoryClient,
    ConflictError,
    InvalidInputError,
    MemoryClient,
    NotFoundError,
    parse_address,
)

DIM, ACTIONS = 6, 29
BACKENDS = ["memory", "embedded", "http-msgpack", "http-json"]


@pytest.fixture(params=BACKENDS)
def address(request, tmp_path: Path, shared_server) -> tuple[str, dict]:
    kind = request.param
    if kind == "memory":
        return "memory://", {}
    if kind == "embedded":
        return f"embedded:{tmp_path / 'mem'}", {}
    return shared_server.url, {"binary": kind == "http-msgpack"}


def unique(name: str, request) -> str:
    return f"{name}-{abs(hash(request.node.name)) % 10**8}"


def test_same_scenario_on_every_backend(address, request) -> None:
    url, kwargs = address
    name = unique("scenario", request)
    rng = np.random.default_rng(0)
    with MemoryClient(url, **kwargs) as mem:
        assert mem.health()["status"] == "ok"
        stats = mem.create_buffer(name, dim=DIM, num_actions=ACTIONS, capacity=10, state_dim=8)
        assert stats.size == 0 and stats.capacity == 10
        assert mem.create_buffer(name, dim=DIM, num_actions=ACTIONS, capacity=10, state_dim=8).size == 0
        with pytest.raises(ConflictError):
            mem.create_buffer(name, dim=DIM + 1, num_actions=ACTIONS, capacity=10)

        empty = mem.query(name, rng.normal(size=(3, DIM)))
        assert empty.k == 0 and empty.pooled_key.shape == (3, DIM) and not empty.pooled_key.any()

        keys = torch.randn(12, DIM)  # tensors are accepted
        out = mem.store(name, keys, torch.arange(12) % ACTIONS, np.linspace(-1, 1, 12),
                        states=rng.normal(size=(12, 8)), agent_ids="robot-7",
                        episode_ids=[f"ep{i // 4}" for i in range(12)],
                        steps=list(range(12)), metas=[{"i": i} for i in range(12)])  # fmt: skip
        assert out.ids == list(range(1, 13)) and out.evicted == [1, 2]

        hits = mem.query(name, keys[5], k=3, include_keys=True, include_states=True)
        assert hits.ids.shape == (1, 3) and hits.ids[0, 0] == 6
        assert hits.keys.shape == (1, 3, DIM) and hits.states.shape == (1, 3, 8)
        np.testing.assert_allclose(hits.keys[0, 0], keys[5].numpy(), atol=1e-6)
        assert hits.weights.sum() == pytest.approx(1.0, abs=1e-5)
        expected_q = float((hits.weights[0] * hits.q[0]).sum())
        assert hits.pooled_q[0] == pytest.approx(expected_q, abs=1e-6)

        before = hits.pooled_q[0]
        entry = mem.relabel(name, 6, -1.0, reason="collision")
        assert entry.q == -1.0 and entry.history[-1].reason == "collision"
        after = mem.query(name, keys[5], k=3)
        assert after.pooled_q[0] < before  # the curator's label is seen by the next query

        assert [e.id for e in mem.iter_entries(name, page_size=3)] == list(range(3, 13))
        assert [e.id for e in mem.iter_entries(name, episode_id="ep2")] == [9, 10, 11, 12]
        got = mem.get_entry(name, 7)
        assert got.meta == {"i": 6} and got.agent_id == "robot-7" and got.step == 6

        assert mem.rekey(name, [3, 4], np.ones((2, DIM))).updated == 2
        mem.delete_entry(name, 3)
        with pytest.raises(NotFoundError):
            mem.get_entry(name, 3)

        with pytest.raises(InvalidInputError) as err:
            mem.store(name, np.ones((2, DIM)), [0, 1], [0.0, 2.0])
        assert err.value.field == "entries[1].q"
        with pytest.raises(InvalidInputError):
            mem.query(name, np.ones((1, DIM + 1)))
        with pytest.raises(NotFoundError):
            mem.query("no-such-buffer", np.ones(DIM))

        snapshot = mem.export_buffer(name)
        copy = mem.import_buffer(snapshot, name=f"{name}-copy")
        assert copy.size == mem.get_buffer(name).size
        stats = mem.get_buffer(name)
        assert stats.by_agent == {"robot-7": stats.size} and stats.relabeled_total == 1
        mem.delete_buffer(name)
        mem.delete_buffer(f"{name}-copy")
        assert name not in [b.name for b in mem.list_buffers()]


def test_async_client_on_every_backend(address, request) -> None:
    url, kwargs = address
    name = unique("async", request)

    async def scenario() -> None:
        async with AsyncMemoryClient(url, **kwargs) as mem:
            await mem.create_buffer(name, dim=DIM, num_actions=ACTIONS)
            stores = [mem.store(name, np.eye(DIM)[i % DIM], [i % ACTIONS], [0.1]) for i in range(20)]
            results = await asyncio.gather(*stores)
            assert sorted(i for r in results for i in r.ids) == list(range(1, 21))
            hits = await asyncio.gather(*[mem.query(name, np.eye(DIM)[:2], k=4) for _ in range(10)])
            assert all(h.ids.shape == (2, 4) for h in hits)
            page = await mem.list_entries(name, limit=5)
            assert len(page.entries) == 5
            assert len([e async for e in mem.iter_entries(name, page_size=7)]) == 20
            await mem.relabel(name, 1, 1.0)
            assert (await mem.get_buffer(name)).relabeled_total == 1
            await mem.delete_buffer(name)

    asyncio.run(scenario())


def test_embedded_clients_share_one_engine_per_directory(tmp_path: Path) -> None:
    address = f"embedded:{tmp_path / 'mem'}"
    with MemoryClient(address) as a, MemoryClient(address) as b:
        a.create_buffer("m", dim=2, num_actions=2)
        a.store("m", [[1, 0]], [0], [0.5])
        assert b.get_buffer("m").size == 1
    with MemoryClient(address) as c:  # persisted
        assert c.get_buffer("m").size == 1


def test_idempotency_key_over_http(shared_server) -> None:
    with MemoryClient(shared_server.url) as mem:
        mem.create_buffer("idem", dim=2, num_actions=2)
        first = mem.store("idem", [[1, 0], [0, 1]], [0, 1], [0.1, 0.2], idempotency_key="batch-42")
        again = mem.store("idem", [[1, 0], [0, 1]], [0, 1], [0.1, 0.2], idempotency_key="batch-42")
        assert again.replayed and again.ids == first.ids
        assert mem.get_buffer("idem").inserted_total == 2


class DropFirstResponseProxy:
    """Forwards loopback TCP to the server but swallows the first response it sees:
    the batch commits, its acknowledgement never arrives."""

    def __init__(self, upstream_port: int) -> None:
        self.upstream_port = upstream_port
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.connections = 0
        self._stop = False
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        self.listener.settimeout(0.2)
        while not self._stop:
            try:
                client, _ = self.listener.accept()
            except OSError:
                continue
            self.connections += 1
            upstream = socket.create_connection(("127.0.0.1", self.upstream_port))
            drop = self.connections == 1
            threading.Thread(target=self._pump, args=(client, upstream, False), daemon=True).start()
            threading.Thread(target=self._pump, args=(upstream, client, drop), daemon=True).start()

    @staticmethod
    def _pump(src: socket.socket, dst: socket.socket, drop: bool) -> None:
        try:
            while data := src.recv(65536):
                if drop:  # the response arrived: cut the client off without it
                    break
                dst.sendall(data)
        except OSError:
            pass
        for s in (src, dst):
            try:
                s.shutdown(socket.SHUT_RDWR)  # wakes the other pump blocked in recv()
            except OSError:
                pass
            s.close()

    def close(self) -> None:
        self._stop = True
        self.listener.close()


def test_store_retry_after_lost_response_does_not_duplicate(shared_server) -> None:
    with MemoryClient(shared_server.url) as direct:
        direct.create_buffer("lost", dim=2, num_actions=2)
    proxy = DropFirstResponseProxy(shared_server.port)
    try:
        with MemoryClient(f"http://127.0.0.1:{proxy.port}", max_retries=3) as mem:
            out = mem.store("lost", [[1, 0], [0, 1], [1, 1]], [0, 1, 0], [0.1, 0.2, 0.3])
        assert out.replayed and out.ids == [1, 2, 3]
        assert proxy.connections >= 2
    finally:
        proxy.close()
    with MemoryClient(shared_server.url) as direct:
        assert direct.get_buffer("lost").inserted_total == 3  # committed once, acknowledged on the retry


def test_connection_errors_are_typed_after_retries() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens here once closed
    with MemoryClient(f"http://127.0.0.1:{port}", max_retries=1, timeout=1.0) as mem:
        with pytest.raises(APIConnectionError, match="cannot reach"):
            mem.health()


def test_async_store_retry_after_lost_response_does_not_duplicate(shared_server) -> None:
    """The same over the async client's asyncio streams: the broken exchange is retried."""
    with MemoryClient(shared_server.url) as direct:
        direct.create_buffer("lost-async", dim=2, num_actions=2)
    proxy = DropFirstResponseProxy(shared_server.port)

    async def scenario() -> None:
        async with AsyncMemoryClient(f"http://127.0.0.1:{proxy.port}", max_retries=3) as mem:
            out = await mem.store("lost-async", [[1, 0], [0, 1]], [0, 1], [0.1, 0.2])
            assert out.replayed and out.ids == [1, 2]
            hits = await mem.query("lost-async", [[1, 0]], k=1)  # the pooled connection works on
            assert hits.ids.tolist() == [[1]]

    try:
        asyncio.run(scenario())
        assert proxy.connections >= 2
    finally:
        proxy.close()
    with MemoryClient(shared_server.url) as direct:
        assert direct.get_buffer("lost-async").inserted_total == 2


def test_async_connection_errors_are_typed_after_retries() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]

    async def scenario() -> None:
        async with AsyncMemoryClient(f"http://127.0.0.1:{port}", max_retries=1, timeout=1.0) as mem:
            with pytest.raises(APIConnectionError, match="cannot reach"):
                await mem.health()

    asyncio.run(scenario())


def test_a_server_that_never_answers_times_out_on_both_clients() -> None:
    with socket.socket() as listener:  # accepts connections (the kernel does) and says nothing
        listener.bind(("127.0.0.1", 0))
        listener.listen(8)
        url = f"http://127.0.0.1:{listener.getsockname()[1]}"
        with MemoryClient(url, max_retries=0, timeout=0.3) as mem:
            with pytest.raises(APITimeoutError, match="timed out"):
                mem.query("any", [[1.0, 0.0]])

        async def scenario() -> None:
            async with AsyncMemoryClient(url, max_retries=0, timeout=0.3) as mem:
                with pytest.raises(APITimeoutError, match="timed out"):
                    await mem.query("any", [[1.0, 0.0]])

        asyncio.run(scenario())


def test_address_parsing() -> None:
    assert parse_address("http://h:1/") == ("http", "http://h:1")
    assert parse_address("memory://") == ("embedded", None)
    assert parse_address("embedded:/tmp/x") == ("embedded", Path("/tmp/x"))
    with pytest.raises(ValueError, match="expected"):
        parse_address("ftp://x")
    with pytest.raises(ValueError, match="no directory"):
        parse_address("embedded:")


def test_request_head_and_body_leave_in_one_write(shared_server, monkeypatch: pytest.MonkeyPatch) -> None:
    """Each request reaches the socket as one write on both clients: a head and a body sent
    apart wake the server twice, which costs more than a small query (src/scorecard/client/_wire.py)."""
    import asyncio.selector_events as selector_events

    writes: list[bytes] = []
    sendall = socket.socket.sendall
    transport_write = selector_events._SelectorSocketTransport.write

    def counting_sendall(self: socket.socket, data: bytes, *args: object) -> None:
        writes.append(bytes(data))
        sendall(self, data, *args)

    def counting_write(self: object, data: bytes) -> None:
        writes.append(bytes(data))
        transport_write(self, data)

    monkeypatch.setattr(socket.socket, "sendall", counting_sendall)
    monkeypatch.setattr(selector_events._SelectorSocketTransport, "write", counting_write)
    with MemoryClient(shared_server.url) as mem:
        mem.create_buffer("corked", dim=2, num_actions=2)
        writes.clear()
        mem.store("corked", [[1, 0]], [0], [0.5])

    async def store_async() -> None:
        async with AsyncMemoryClient(shared_server.url) as amem:
            await amem.health()  # opens the connection
            writes.clear()
            await amem.store("corked", [[0, 1]], [1], [0.5])

    sync_writes = list(writes)
    asyncio.run(store_async())
    for sent in (sync_writes, writes):
        assert len(sent) == 1, [w[:60] for w in sent]
        head, _, body = sent[0].partition(b"\r\n\r\n")
        assert head.startswith(b"POST /v1/buffers/corked/entries") and len(body) > 0


def test_query_answer_decoding_checks_shapes() -> None:
    from scorecard.client import ScorecardError
    from scorecard.client.types import Retrieval

    row = {"ids": [4, 2], "similarities": [0.9, 0.5], "weights": [0.6, 0.4], "actions": [1, 3], "q": [0.5, -1.0]}
    good = {
        "results": [row, row],
        "pooled": {"key": [[1.0, 0.0], [0.0, 1.0]], "action_hist": [[0, 0.6, 0, 0.4]] * 2, "q": [0.1, 0.1]},
    }
    r = Retrieval.from_payload(good)
    assert r.ids.shape == (2, 2) and r.ids.dtype == np.int64 and r.weights.dtype == np.float32
    assert r.pooled_action_hist.shape == (2, 4) and r.keys is None and r.states is None
    empty = Retrieval.from_payload(
        {
            "results": [{"ids": [], "similarities": [], "weights": [], "actions": [], "q": [], "keys": []}],
            "pooled": {"key": [[0.0, 0.0]], "action_hist": [[0.0] * 4], "q": [0.0]},
        }
    )
    assert empty.k == 0 and empty.keys.shape == (1, 0, 2)
    ragged = {**good, "results": [row, {**row, "weights": [1.0]}]}
    for bad in (
        ragged,
        {"results": [row]},
        {**good, "results": [row]},
        [1, 2],
        {**good, "pooled": {**good["pooled"], "key": [1.0, 2.0]}},
    ):
        with pytest.raises(ScorecardError, match="malformed query response"):
            Retrieval.from_payload(bad)


def test_sync_pool_drops_a_connection_the_server_closed_while_idle() -> None:
    """A keep-alive connection the server has since closed is not reused: the next request, even
    one that is not safe to repeat, goes out on a fresh connection instead of failing."""
    import http.server

    from scorecard.client._wire import Origin, SyncPool

    connections: list[object] = []

    class HangUpAfterEachAnswer(http.server.BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"  # answers look keep-alive...

        def setup(self) -> None:
            super().setup()
            connections.append(self.connection)

        def do_PATCH(self) -> None:  # noqa: N802 - http.server's naming
            body = self.rfile.read(int(self.headers["content-length"]))
            self.send_response(200)
            self.send_header("content-length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)
            self.close_connection = True  # ...but the server hangs up after each one

        def log_message(self, *args: object) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), HangUpAfterEachAnswer)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    pool = SyncPool(Origin(f"http://127.0.0.1:{server.server_address[1]}"), timeout=2.0)
    try:
        for n in range(3):
            reply = pool.request("PATCH", "/x", f"call {n}".encode(), {"content-type": "text/plain"})
            assert (reply.status_code, reply.content) == (200, f"call {n}".encode())
            time.sleep(0.05)  # let the hang-up arrive before the next checkout
        assert len(connections) == 3
    finally:
        pool.close()
        server.shutdown()
        server.server_close()
