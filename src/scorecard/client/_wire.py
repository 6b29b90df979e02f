"""The SDK's HTTP/1.1 connections: a pool of stdlib `http.client` connections (sync) and an
aiohttp session (async), behind one small contract: `request(...) -> Reply`, raising
`ConnectFailed` (nothing was sent: always safe to try again) or `ExchangeFailed` (the request
may have arrived).

Why not httpcore and h11, which the SDK used before: they parse HTTP in pure Python, and on 2
cores the client's CPU caps a fleet's request rate. Side by side, these transports take about a
third less client CPU per batch-1 query (BENCHMARKS.md).
"""

from __future__ import annotations

import asyncio
import http.client
import select
import ssl
import threading
import urllib.parse
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # aiohttp is imported on first use: sync-only users need not load it
    import aiohttp


class ConnectFailed(Exception):
    """No connection: the request was not sent."""


class ExchangeFailed(Exception):
    """The connection broke or timed out after the request (or part of it) was sent."""

    def __init__(self, message: str, *, timeout: bool = False) -> None:
        super().__init__(message)
        self.timeout = timeout


class Reply:
    """An answer read whole: status, lower-cased headers, body."""

    __slots__ = ("status_code", "headers", "content", "reason_phrase")

    def __init__(self, status: int, headers: dict[str, str], content: bytes, reason: str) -> None:
        self.status_code = status
        self.headers = headers
        self.content = content
        self.reason_phrase = reason

    @property
    def text(self) -> str:
        return self.content.decode("utf-8", "replace")


class Origin:
    """scheme://host:port[/prefix] of a memory service, parsed once."""

    def __init__(self, base_url: str) -> None:
        parts = urllib.parse.urlsplit(base_url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ValueError(f"memory address {base_url!r}: expected http(s)://host:port")
        self.base_url = base_url
        self.tls = parts.scheme == "https"
        self.host = parts.hostname
        self.port = parts.port or (443 if self.tls else 80)
        self.prefix = parts.path.rstrip("/")


class _OneWrite:
    """http.client sends a request's head and its body in two writes; a server woken by the
    head reads half a request and sleeps again, which costs more than a small query. Hold the
    sends of a request and hand them to the socket together when its response is awaited."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._pending: list[bytes] = []

    def send(self, data: Any) -> None:
        if isinstance(data, (bytes, bytearray, memoryview)):
            self._pending.append(bytes(data))
            return
        self._flush()
        super().send(data)  # type: ignore[misc]  # a file-like body: http.client streams it

    def _flush(self) -> None:
        if self._pending:
            data = b"".join(self._pending)
            self._pending.clear()
            super().send(data)  # type: ignore[misc]

    def getresponse(self) -> http.client.HTTPResponse:
        self._flush()
        return super().getresponse()  # type: ignore[misc]

    def close(self) -> None:
        self._pending.clear()
        super().close()  # type: ignore[misc]


class _Connection(_OneWrite, http.client.HTTPConnection):
    pass


class _TLSConnection(_OneWrite, http.client.HTTPSConnection):
    pass


class SyncPool:
    """Keep-alive `http.client` connections to one origin, safe to share between threads.

    Each request takes an idle connection (most recent first) or opens one; a connection the
    server has closed while idle is noticed before reuse (its socket reads as ready), the way
    httpcore and urllib3 do it."""

    def __init__(self, origin: Origin, timeout: float, max_idle: int = 32) -> None:
        self._origin = origin
        self._timeout = timeout
        self._max_idle = max_idle
        self._idle: list[http.client.HTTPConnection] = []
        self._lock = threading.Lock()
        self._tls = ssl.create_default_context() if origin.tls else None

    def _open(self) -> http.client.HTTPConnection:
        o = self._origin
        conn: http.client.HTTPConnection
        if self._tls is not None:
            conn = _TLSConnection(o.host, o.port, timeout=self._timeout, context=self._tls)
        else:
            conn = _Connection(o.host, o.port, timeout=self._timeout)
        try:
            conn.connect()  # sets TCP_NODELAY
        except TimeoutError as exc:
            conn.close()
            raise ConnectFailed(f"connecting to {o.host}:{o.port} timed out") from exc
        except OSError as exc:  # refused, unreachable, unknown host, TLS handshake
            conn.close()
            raise ConnectFailed(str(exc) or type(exc).__name__) from exc
        return conn

    def _checkout(self) -> http.client.HTTPConnection:
        with self._lock:
            while self._idle:
                conn = self._idle.pop()
                if _still_open(conn):
                    return conn
                conn.close()
        return self._open()

    def _checkin(self, conn: http.client.HTTPConnection) -> None:
        with self._lock:
            if len(self._idle) < self._max_idle:
                self._idle.append(conn)
                return
        conn.close()

    def request(self, method: str, target: str, body: bytes | None, headers: dict[str, str]) -> Reply:
        conn = self._checkout()
        try:
            conn.request(method, self._origin.prefix + target, body=body, headers=headers)
            response = conn.getresponse()
            content = response.read()
        except TimeoutError as exc:
            conn.close()
            raise ExchangeFailed(f"{method} {target} timed out", timeout=True) from exc
        except (OSError, http.client.HTTPException) as exc:
            conn.close()
            raise ExchangeFailed(str(exc) or type(exc).__name__) from exc
        reply = Reply(response.status, {k.lower(): v for k, v in response.getheaders()}, content, response.reason)
        if response.will_close:
            conn.close()
        else:
            self._checkin(conn)
        return reply

    def close(self) -> None:
        with self._lock:
            idle, self._idle = self._idle, []
        for conn in idle:
            conn.close()


def _still_open(conn: http.client.HTTPConnection) -> bool:
    sock = conn.sock
    if sock is None:
        return False
    try:  # an idle keep-alive socket with anything to read has been closed (or broken) by the server
        return not select.select([sock], [], [], 0)[0]
    except (OSError, ValueError):
        return False


class AsyncPool:
    """An aiohttp session per event loop (a session belongs to the loop that made it), opened on
    first use so the client can be built outside a running loop."""

    def __init__(self, origin: Origin, timeout: float, max_connections: int = 64) -> None:
        import aiohttp

        self._origin = origin
        self._root = ("https" if origin.tls else "http") + f"://{_netloc(origin)}{origin.prefix}"
        self._timeout = aiohttp.ClientTimeout(total=None, connect=timeout, sock_connect=timeout, sock_read=timeout)
        self._max_connections = max_connections
        self._session: aiohttp.ClientSession | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    def _get(self) -> aiohttp.ClientSession:
        import aiohttp

        loop = asyncio.get_running_loop()
        if self._session is None or self._loop is not loop or self._session.closed:
            connector = aiohttp.TCPConnector(limit=self._max_connections, keepalive_timeout=5.0)
            self._session = aiohttp.ClientSession(
                connector=connector, timeout=self._timeout, cookie_jar=aiohttp.DummyCookieJar(),
                skip_auto_headers=("User-Agent",), raise_for_status=False,
            )  # fmt: skip
            self._loop = loop
        return self._session

    async def request(self, method: str, target: str, body: bytes | None, headers: dict[str, str]) -> Reply:
        import aiohttp

        session = self._get()
        try:
            async with session.request(method, self._root + target, data=body, headers=headers) as response:
                content = await response.read()
                return Reply(response.status, {k.lower(): v for k, v in response.headers.items()}, content,
                             response.reason or "")  # fmt: skip
        except aiohttp.ConnectionTimeoutError as exc:
            raise ConnectFailed(f"connecting to {self._origin.host}:{self._origin.port} timed out") from exc
        except aiohttp.ClientConnectorError as exc:
            raise ConnectFailed(str(exc)) from exc
        except (TimeoutError, aiohttp.ServerTimeoutError) as exc:
            raise ExchangeFailed(f"{method} {target} timed out", timeout=True) from exc
        except (aiohttp.ClientError, OSError) as exc:
            raise ExchangeFailed(str(exc) or type(exc).__name__) from exc

    async def close(self) -> None:
        session, self._session = self._session, None
        if session is not None and not session.closed:
            await session.close()


def _netloc(origin: Origin) -> str:
    host = f"[{origin.host}]" if ":" in origin.host else origin.host  # IPv6 literal
    return f"{host}:{origin.port}"


__all__ = ["AsyncPool", "ConnectFailed", "ExchangeFailed", "Origin", "Reply", "SyncPool"]
