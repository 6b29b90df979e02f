"""HTTP backends (sync and async) over httpcore: one request description, two ways to send it.

Each operation is described once as a `Call` plus a parser of the decoded answer; the sync and
async transports differ only in how they wait. Retries: a failure to connect is always retried
(nothing was sent); a broken or timed-out exchange, 429 and 502-504 are retried only for calls
that are safe to repeat (reads, queries, and stores, which always carry an idempotency key).
"""

from __future__ import annotations

import asyncio
import itertools
import random
import socket
import time
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import httpcore
import orjson

from scorecard.service import codec

from ._asyncio_backend import AsyncioBackend
from ._corked import AsyncCorkedBackend, CorkedBackend
from ._exceptions import APIConnectionError, APITimeoutError, error_for_status

RETRY_STATUSES = frozenset({429, 502, 503, 504})
_CONNECT_ERRORS = (httpcore.ConnectError, httpcore.ConnectTimeout, httpcore.PoolTimeout)
_EXCHANGE_ERRORS = (httpcore.ReadError, httpcore.WriteError, httpcore.RemoteProtocolError,
                    httpcore.ReadTimeout, httpcore.WriteTimeout)  # fmt: skip
_TRANSPORT_ERRORS = _CONNECT_ERRORS + _EXCHANGE_ERRORS


class Reply:
    """An answer read whole: status, lower-cased headers, body."""

    __slots__ = ("status_code", "headers", "content", "reason_phrase")

    def __init__(self, status: int, headers: list[tuple[bytes, bytes]], content: bytes,
                 extensions: dict[str, Any]) -> None:  # fmt: skip
        self.status_code = status
        self.headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in headers}
        self.content = content
        self.reason_phrase = bytes(extensions.get("reason_phrase", b"")).decode("latin-1")

    @property
    def text(self) -> str:
        return self.content.decode("utf-8", "replace")

    def json(self) -> Any:
        return orjson.loads(self.content)


@dataclass
class Call:
    method: str
    path: str
    payload: Any = None  # encoded as msgpack or JSON
    content: bytes | None = None  # sent as is (snapshot import)
    params: dict[str, Any] | None = None
    safe: bool = False  # may be repeated after a broken exchange
    raw: bool = False  # return the response bytes undecoded
    parse: Callable[[Any], Any] = field(default=lambda data: data)


@dataclass(frozen=True)
class RetryPolicy:
    max_retries: int = 2
    base_delay: float = 0.25
    max_delay: float = 8.0

    def delay(self, attempt: int, response: Reply | None = None) -> float:
        if response is not None:
            retry_after = response.headers.get("retry-after")
            if retry_after:
                try:
                    return min(float(retry_after), 60.0)
                except ValueError:
                    pass
        backoff = min(self.max_delay, self.base_delay * 2**attempt)
        return backoff * (0.5 + random.random() / 2)  # jitter so a fleet does not retry in lockstep


class _Encoding:
    def __init__(self, binary: bool) -> None:
        self.binary = binary
        self.accept = codec.MSGPACK if binary else codec.JSON

    def request(self, call: Call) -> tuple[bytes | None, dict[str, str]]:
        if call.content is not None:
            return call.content, {"content-type": "application/octet-stream", "accept": self.accept}
        if call.payload is None:
            return None, {"accept": self.accept}
        if self.binary:
            return codec.packb(call.payload), {"content-type": codec.MSGPACK, "accept": self.accept}
        body = orjson.dumps(call.payload, option=orjson.OPT_SERIALIZE_NUMPY)
        return body, {"content-type": codec.JSON, "accept": self.accept}

    @staticmethod
    def response(call: Call, response: Reply) -> Any:
        if response.status_code >= 400:
            raise _status_error(response)
        if call.raw:
            return response.content
        if response.status_code == 204 or not response.content:
            return call.parse(None)
        media = response.headers.get("content-type", "").split(";")[0].strip()
        data = codec.unpackb(response.content) if media in codec.MSGPACK_TYPES else orjson.loads(response.content)
        return call.parse(data)


def _status_error(response: Reply) -> Exception:
    body: Any = None
    code, message, field_name = "", response.reason_phrase or "error", None
    try:
        media = response.headers.get("content-type", "").split(";")[0].strip()
        body = codec.unpackb(response.content) if media in codec.MSGPACK_TYPES else response.json()
        detail = body.get("error", {}) if isinstance(body, dict) else {}
        code = detail.get("code", "") or ""
        message = detail.get("message", message) or message
        field_name = detail.get("field")
    except Exception:  # a proxy's HTML error page, say: keep the status and the text
        message = response.text[:500] or message
    return error_for_status(response.status_code, code, message, field_name, body)


# With Nagle's algorithm on, a small write waits for the ACK of the previous one.
_SOCKET_OPTIONS = [(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)]


def _headers(api_key: str | None) -> dict[str, str]:
    headers = {"user-agent": "scorecard-client"}
    if api_key:
        headers["authorization"] = f"Bearer {api_key}"
    return headers


def _retry_delay(call: Call, policy: RetryPolicy, attempt: int, base_url: Any,
                 exc: Exception | None = None, response: Reply | None = None) -> float | None:  # fmt: skip
    """Seconds to wait before trying `call` again, or None to answer now (raising for an `exc`)."""
    exhausted = attempt >= policy.max_retries
    if exc is None:
        if response is not None and response.status_code in RETRY_STATUSES and call.safe and not exhausted:
            return policy.delay(attempt, response)
        return None
    if isinstance(exc, _CONNECT_ERRORS):  # nothing was sent: always safe to try again
        if not exhausted:
            return policy.delay(attempt)
        raise APIConnectionError(f"cannot reach the memory service at {base_url}: {exc}") from exc
    if call.safe and not exhausted:
        return policy.delay(attempt)
    if isinstance(exc, httpcore.TimeoutException):
        raise APITimeoutError(f"{call.method} {call.path} timed out") from exc
    raise APIConnectionError(f"{call.method} {call.path} failed: {exc}") from exc


class _Requests:
    """Builds httpcore requests for one base URL: the parts that never change are made once."""

    def __init__(self, base_url: str, api_key: str | None, timeout: float) -> None:
        parts = urllib.parse.urlsplit(base_url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ValueError(f"memory address {base_url!r}: expected http(s)://host:port")
        self.base_url = base_url
        self._scheme = parts.scheme.encode()
        self._host = parts.hostname.encode("idna")
        self._port = parts.port
        self._prefix = parts.path.rstrip("/")
        host = parts.netloc.rpartition("@")[2].encode("idna")
        self._fixed = [(b"host", host)] + [(k.encode(), v.encode()) for k, v in _headers(api_key).items()]
        self._timeouts = {"timeout": {"connect": timeout, "read": timeout, "write": timeout, "pool": timeout}}

    def build(self, call: Call, body: bytes | None, headers: dict[str, str]) -> httpcore.Request:
        target = self._prefix + call.path
        if call.params:
            target += "?" + urllib.parse.urlencode(call.params)
        all_headers = self._fixed + [(k.encode(), v.encode()) for k, v in headers.items()]
        if body is not None:
            all_headers.append((b"content-length", str(len(body)).encode()))
        url = httpcore.URL(scheme=self._scheme, host=self._host, port=self._port, target=target.encode())
        return httpcore.Request(call.method, url, headers=all_headers, content=body or b"",
                                extensions=self._timeouts)  # fmt: skip


def _pool_kwargs(max_connections: int) -> dict[str, Any]:
    return {"max_connections": max_connections, "max_keepalive_connections": max_connections // 2,
            "keepalive_expiry": 5.0, "socket_options": _SOCKET_OPTIONS}  # fmt: skip


class HTTPTransport:
    """Synchronous transport: a pooled httpcore connection pool (httpx's own transport layer).

    The SDK talks to httpcore directly rather than through httpx.Client: the client-side CPU of
    a batch-1 query falls by about 40% without httpx's URL merging, cookie jar, event hooks and
    response wrapping, none of which a JSON/msgpack API with bearer keys needs (BENCHMARKS.md)."""

    def __init__(self, base_url: str, api_key: str | None, timeout: float, retry: RetryPolicy, binary: bool) -> None:
        self._requests = _Requests(base_url, api_key, timeout)
        self._pool = httpcore.ConnectionPool(network_backend=CorkedBackend(), **_pool_kwargs(32))
        self._retry = retry
        self._encoding = _Encoding(binary)

    def send(self, call: Call) -> Any:
        body, headers = self._encoding.request(call)
        request = self._requests.build(call, body, headers)
        for attempt in itertools.count():
            response = None
            try:
                raw = self._pool.handle_request(request)
                try:
                    content = raw.read()
                finally:
                    raw.close()
                response = Reply(raw.status, raw.headers, content, raw.extensions)
                delay = _retry_delay(call, self._retry, attempt, self._requests.base_url, response=response)
            except _TRANSPORT_ERRORS as exc:
                delay = _retry_delay(call, self._retry, attempt, self._requests.base_url, exc=exc)
            if delay is None:
                return self._encoding.response(call, response)
            time.sleep(delay)

    def close(self) -> None:
        self._pool.close()


class AsyncHTTPTransport:
    """The same over httpcore.AsyncConnectionPool (asyncio only)."""

    def __init__(self, base_url: str, api_key: str | None, timeout: float, retry: RetryPolicy, binary: bool) -> None:
        self._requests = _Requests(base_url, api_key, timeout)
        # Plain HTTP on asyncio's own streams (client/_asyncio_backend.py); TLS through anyio.
        inner = AsyncioBackend() if base_url.startswith("http://") else None
        self._pool = httpcore.AsyncConnectionPool(network_backend=AsyncCorkedBackend(inner), **_pool_kwargs(64))
        self._retry = retry
        self._encoding = _Encoding(binary)

    async def send(self, call: Call) -> Any:
        body, headers = self._encoding.request(call)
        request = self._requests.build(call, body, headers)
        for attempt in itertools.count():
            response = None
            try:
                raw = await self._pool.handle_async_request(request)
                try:
                    content = await raw.aread()
                finally:
                    await raw.aclose()
                response = Reply(raw.status, raw.headers, content, raw.extensions)
                delay = _retry_delay(call, self._retry, attempt, self._requests.base_url, response=response)
            except _TRANSPORT_ERRORS as exc:
                delay = _retry_delay(call, self._retry, attempt, self._requests.base_url, exc=exc)
            if delay is None:
                return self._encoding.response(call, response)
            await asyncio.sleep(delay)

    async def close(self) -> None:
        await self._pool.aclose()
