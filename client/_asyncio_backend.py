"""An httpcore network backend on plain asyncio streams, for plain-HTTP connections.

httpcore's stock async backend goes through anyio, which opens a cancel scope for every read and
write; for a batch-1 query that bookkeeping is a large share of the client's CPU. Under asyncio
(the only loop the SDK supports) the same streams are a thin layer over StreamReader/Writer.
TLS connections keep the anyio backend (start_tls is not implemented here).
"""

from __future__ import annotations

import asyncio
import select
import socket
import ssl
import typing

import httpcore


class _AsyncioStream(httpcore.AsyncNetworkStream):
    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._reader = reader
        self._writer = writer

    async def read(self, max_bytes: int, timeout: float | None = None) -> bytes:
        try:
            async with asyncio.timeout(timeout):
                return await self._reader.read(max_bytes)
        except TimeoutError as exc:
            raise httpcore.ReadTimeout(str(exc) or "read timed out") from exc
        except OSError as exc:
            raise httpcore.ReadError(str(exc)) from exc

    async def write(self, buffer: bytes, timeout: float | None = None) -> None:
        if not buffer:
            return
        try:
            async with asyncio.timeout(timeout):
                self._writer.write(buffer)
                await self._writer.drain()
        except TimeoutError as exc:
            raise httpcore.WriteTimeout(str(exc) or "write timed out") from exc
        except OSError as exc:
            raise httpcore.WriteError(str(exc)) from exc

    async def aclose(self) -> None:
        self._writer.close()
        try:
            await self._writer.wait_closed()
        except OSError:
            pass

    async def start_tls(self, ssl_context: ssl.SSLContext, server_hostname: str | None = None,
                        timeout: float | None = None) -> httpcore.AsyncNetworkStream:  # fmt: skip
        raise httpcore.UnsupportedProtocol("the asyncio backend serves plain HTTP only")

    def get_extra_info(self, info: str) -> typing.Any:
        if info == "is_readable":  # httpcore asks this of idle connections: did the server hang up?
            if self._writer.is_closing() or self._reader.at_eof():
                return True
            sock = self._writer.get_extra_info("socket")
            return sock is None or bool(select.select([sock], [], [], 0)[0])
        names = {"socket": "socket", "client_addr": "sockname", "server_addr": "peername",
                 "ssl_object": "ssl_object"}  # fmt: skip
        return self._writer.get_extra_info(names[info]) if info in names else None


async def _connect(opening: typing.Awaitable[tuple[asyncio.StreamReader, asyncio.StreamWriter]],
                   timeout: float | None, target: str) -> tuple[asyncio.StreamReader, asyncio.StreamWriter]:  # fmt: skip
    """Await an asyncio connection, with httpcore's connect errors."""
    try:
        async with asyncio.timeout(timeout):
            return await opening
    except TimeoutError as exc:
        raise httpcore.ConnectTimeout(f"connecting to {target} timed out") from exc
    except OSError as exc:
        raise httpcore.ConnectError(str(exc)) from exc


class AsyncioBackend(httpcore.AsyncNetworkBackend):
    async def connect_tcp(self, host: str, port: int, timeout: float | None = None,
                          local_address: str | None = None,
                          socket_options: typing.Iterable[typing.Any] | None = None) -> httpcore.AsyncNetworkStream:  # fmt: skip
        local = (local_address, 0) if local_address else None
        reader, writer = await _connect(asyncio.open_connection(host, port, local_addr=local),
                                        timeout, f"{host}:{port}")
        sock: socket.socket | None = writer.get_extra_info("socket")
        if sock is not None:
            for option in socket_options or ():
                sock.setsockopt(*option)
        return _AsyncioStream(reader, writer)

    async def connect_unix_socket(self, path: str, timeout: float | None = None,
                                  socket_options: typing.Iterable[typing.Any] | None = None) -> httpcore.AsyncNetworkStream:  # fmt: skip
        reader, writer = await _connect(asyncio.open_unix_connection(path), timeout, path)
        return _AsyncioStream(reader, writer)

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(seconds)
