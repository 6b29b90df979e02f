"""httpx transports that send a request's headers and body in one write.

httpcore writes the head and the body of a request separately. On a busy machine each write
wakes the server, which reads half a request and sleeps again; for a ~100-byte query that second
wake-up costs more than the query. These transports hold a request's writes until the first read
of its response and send them as one buffer (what http.client does for bytes bodies). Public
httpcore APIs only; if httpx's internals change shape, they fall back to the stock behaviour.
"""

from __future__ import annotations

import ssl
import typing

import httpcore
import httpx


class _CorkedStream(httpcore.NetworkStream):
    def __init__(self, inner: httpcore.NetworkStream) -> None:
        self._inner = inner
        self._pending: list[bytes] = []

    def _flush(self, timeout: float | None) -> None:
        if self._pending:
            data = b"".join(self._pending)
            self._pending.clear()
            self._inner.write(data, timeout)

    def write(self, buffer: bytes, timeout: float | None = None) -> None:
        if buffer:
            self._pending.append(buffer)

    def read(self, max_bytes: int, timeout: float | None = None) -> bytes:
        self._flush(timeout)
        return self._inner.read(max_bytes, timeout)

    def close(self) -> None:
        self._inner.close()

    def start_tls(self, ssl_context: ssl.SSLContext, server_hostname: str | None = None,
                  timeout: float | None = None) -> httpcore.NetworkStream:  # fmt: skip
        self._flush(timeout)
        return _CorkedStream(self._inner.start_tls(ssl_context, server_hostname, timeout))

    def get_extra_info(self, info: str) -> typing.Any:
        return self._inner.get_extra_info(info)


class _CorkedBackend(httpcore.NetworkBackend):
    def __init__(self) -> None:
        self._inner = httpcore.SyncBackend()

    def connect_tcp(self, host: str, port: int, timeout: float | None = None, local_address: str | None = None,
                    socket_options: typing.Iterable[typing.Any] | None = None) -> httpcore.NetworkStream:  # fmt: skip
        return _CorkedStream(self._inner.connect_tcp(host, port, timeout, local_address, socket_options))

    def connect_unix_socket(self, path: str, timeout: float | None = None,
                            socket_options: typing.Iterable[typing.Any] | None = None) -> httpcore.NetworkStream:  # fmt: skip
        return _CorkedStream(self._inner.connect_unix_socket(path, timeout, socket_options))

    def sleep(self, seconds: float) -> None:
        self._inner.sleep(seconds)


class _AsyncCorkedStream(httpcore.AsyncNetworkStream):
    def __init__(self, inner: httpcore.AsyncNetworkStream) -> None:
        self._inner = inner
        self._pending: list[bytes] = []

    async def _flush(self, timeout: float | None) -> None:
        if self._pending:
            data = b"".join(self._pending)
            self._pending.clear()
            await self._inner.write(data, timeout)

    async def write(self, buffer: bytes, timeout: float | None = None) -> None:
        if buffer:
            self._pending.append(buffer)

    async def read(self, max_bytes: int, timeout: float | None = None) -> bytes:
        await self._flush(timeout)
        return await self._inner.read(max_bytes, timeout)

    async def aclose(self) -> None:
        await self._inner.aclose()

    async def start_tls(self, ssl_context: ssl.SSLContext, server_hostname: str | None = None,
                        timeout: float | None = None) -> httpcore.AsyncNetworkStream:  # fmt: skip
        await self._flush(timeout)
        return _AsyncCorkedStream(await self._inner.start_tls(ssl_context, server_hostname, timeout))

    def get_extra_info(self, info: str) -> typing.Any:
        return self._inner.get_extra_info(info)


class _AsyncCorkedBackend(httpcore.AsyncNetworkBackend):
    def __init__(self) -> None:
        self._inner = httpcore.AnyIOBackend()

    async def connect_tcp(self, host: str, port: int, timeout: float | None = None,
                          local_address: str | None = None,
                          socket_options: typing.Iterable[typing.Any] | None = None) -> httpcore.AsyncNetworkStream:  # fmt: skip
        stream = await self._inner.connect_tcp(host, port, timeout, local_address, socket_options)
        return _AsyncCorkedStream(stream)

    async def connect_unix_socket(self, path: str, timeout: float | None = None,
                                  socket_options: typing.Iterable[typing.Any] | None = None) -> httpcore.AsyncNetworkStream:  # fmt: skip
        return _AsyncCorkedStream(await self._inner.connect_unix_socket(path, timeout, socket_options))

    async def sleep(self, seconds: float) -> None:
        await self._inner.sleep(seconds)


def _corked_pool(transport: typing.Any, pool_type: type, backend: typing.Any, limits: httpx.Limits,
                 socket_options: list[typing.Any]) -> bool:  # fmt: skip
    """Swap the transport's stock pool for one on the corked backend; False if httpx has changed."""
    if not isinstance(getattr(transport, "_pool", None), pool_type):
        return False
    transport._pool = pool_type(
        ssl_context=httpx.create_ssl_context(), network_backend=backend,
        max_connections=limits.max_connections, max_keepalive_connections=limits.max_keepalive_connections,
        keepalive_expiry=limits.keepalive_expiry, socket_options=socket_options,
    )  # fmt: skip
    return True


class CorkedHTTPTransport(httpx.HTTPTransport):
    def __init__(self, limits: httpx.Limits, socket_options: list[typing.Any]) -> None:
        super().__init__(limits=limits, socket_options=socket_options)
        self.corked = _corked_pool(self, httpcore.ConnectionPool, _CorkedBackend(), limits, socket_options)


class AsyncCorkedHTTPTransport(httpx.AsyncHTTPTransport):
    def __init__(self, limits: httpx.Limits, socket_options: list[typing.Any]) -> None:
        super().__init__(limits=limits, socket_options=socket_options)
        self.corked = _corked_pool(self, httpcore.AsyncConnectionPool, _AsyncCorkedBackend(), limits, socket_options)
