"""The server's coalescing transport: each response leaves in one write (src/scorecard/service/api/coalesce.py).

Every API test runs through it too, since `scorecard serve` uses it; these pin down the merging.
"""

from __future__ import annotations

import asyncio
import socket

from scorecard.service.api.coalesce import _CoalescingTransport


class _Recorder:
    def __init__(self) -> None:
        self.writes: list[bytes] = []
        self.closed = False

    def write(self, data: bytes) -> None:
        self.writes.append(data)

    def is_closing(self) -> bool:
        return self.closed

    def close(self) -> None:
        self.closed = True

    def get_write_buffer_size(self) -> int:
        return 0

    def get_extra_info(self, name: str) -> str:
        return f"info:{name}"


def test_writes_of_one_loop_iteration_leave_as_one() -> None:
    async def main() -> None:
        inner = _Recorder()
        transport = _CoalescingTransport(inner, asyncio.get_running_loop())  # type: ignore[arg-type]
        transport.write(b"HTTP/1.1 200 OK\r\ncontent-length: 4\r\n\r\n")
        transport.write(b"")
        transport.write(b"body")
        assert inner.writes == [] and transport.get_write_buffer_size() == 42
        await asyncio.sleep(0)
        assert inner.writes == [b"HTTP/1.1 200 OK\r\ncontent-length: 4\r\n\r\nbody"]
        transport.write(b"next")
        await asyncio.sleep(0)
        assert inner.writes[-1] == b"next" and len(inner.writes) == 2  # later iterations: later writes
        transport.write(b"last words")
        transport.close()  # flushes before closing
        assert inner.writes[-1] == b"last words" and inner.closed
        assert transport.get_extra_info("peername") == "info:peername"  # the rest is delegated

    asyncio.run(main())


def test_a_response_arrives_whole(shared_server) -> None:
    host, port = shared_server.url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=5) as sock:
        for _ in range(3):  # keep-alive: one response after another on the same connection
            sock.sendall(b"GET /healthz HTTP/1.1\r\nhost: x\r\n\r\n")
            data = sock.recv(65536)
            head, _, body = data.partition(b"\r\n\r\n")
            assert head.startswith(b"HTTP/1.1 200") and b'"status":"ok"' in body.replace(b" ", b"")
