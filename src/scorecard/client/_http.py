"""HTTP backends (sync and async): one request description, two ways to send it.

Each operation is described once as a `Call` plus a parser of the decoded answer; the sync and
async transports differ only in how they wait. Retries: a failure to connect is always retried
(nothing was sent); a broken or timed-out exchange, 429 and 502-504 are retried only for calls
that are safe to repeat (reads, queries, and stores, which always carry an idempotency key).
"""

from __future__ import annotations

import asyncio
import itertools
import random
import time
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import orjson

from scorecard.service import codec

from ._exceptions import APIConnectionError, APITimeoutError, error_for_status
from ._wire import AsyncPool, ConnectFailed, ExchangeFailed, Origin, Reply, SyncPool

RETRY_STATUSES = frozenset({429, 502, 503, 504})
_TRANSPORT_ERRORS = (ConnectFailed, ExchangeFailed)


@dataclass
class Call:
    method: str
    path: str
    payload: Any = None  # encoded as msgpack or JSON
    content: bytes | None = None  # sent as is (snapshot import)
    params: dict[str, Any] | None = None
    safe: bool = False  # may be repeated after a broken exchange
    raw: bool = False  # return the response bytes undecoded
    headers: dict[str, str] | None = None  # beside the fixed ones (the buffer a create or import names)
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
        body = codec.unpackb(response.content) if media in codec.MSGPACK_TYPES else orjson.loads(response.content)
        detail = body.get("error", {}) if isinstance(body, dict) else {}
        code = detail.get("code", "") or ""
        message = detail.get("message", message) or message
        field_name = detail.get("field")
    except Exception:  # a proxy's HTML error page, say: keep the status and the text
        message = response.text[:500] or message
    return error_for_status(response.status_code, code, message, field_name, body)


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
    if isinstance(exc, ConnectFailed):  # nothing was sent: always safe to try again
        if not exhausted:
            return policy.delay(attempt)
        raise APIConnectionError(f"cannot reach the memory service at {base_url}: {exc}") from exc
    if call.safe and not exhausted:
        return policy.delay(attempt)
    if isinstance(exc, ExchangeFailed) and exc.timeout:
        raise APITimeoutError(f"{call.method} {call.path} timed out") from exc
    raise APIConnectionError(f"{call.method} {call.path} failed: {exc}") from exc


class _Requests:
    """Encodes calls for one service: the headers that never change are made once."""

    def __init__(self, base_url: str, api_key: str | None, binary: bool) -> None:
        self.origin = Origin(base_url)
        self.base_url = base_url
        self._fixed = _headers(api_key)
        self._encoding = _Encoding(binary)

    def build(self, call: Call) -> tuple[str, bytes | None, dict[str, str]]:
        """-> (target, body, headers)."""
        body, headers = self._encoding.request(call)
        target = call.path
        if call.params:
            target += "?" + urllib.parse.urlencode(call.params)
        if call.headers:
            headers.update(call.headers)
        return target, body, {**self._fixed, **headers}

    def answer(self, call: Call, response: Reply | None) -> Any:
        assert response is not None
        return self._encoding.response(call, response)


class HTTPTransport:
    """Synchronous transport over a pool of keep-alive http.client connections (src/scorecard/client/_wire.py)."""

    def __init__(self, base_url: str, api_key: str | None, timeout: float, retry: RetryPolicy, binary: bool) -> None:
        self._requests = _Requests(base_url, api_key, binary)
        self._pool = SyncPool(self._requests.origin, timeout)
        self._retry = retry

    def send(self, call: Call) -> Any:
        target, body, headers = self._requests.build(call)
        for attempt in itertools.count():
            response = None
            try:
                response = self._pool.request(call.method, target, body, headers)
                delay = _retry_delay(call, self._retry, attempt, self._requests.base_url, response=response)
            except _TRANSPORT_ERRORS as exc:
                delay = _retry_delay(call, self._retry, attempt, self._requests.base_url, exc=exc)
            if delay is None:
                return self._requests.answer(call, response)
            time.sleep(delay)

    def close(self) -> None:
        self._pool.close()


class AsyncHTTPTransport:
    """The same over an aiohttp session (asyncio only)."""

    def __init__(self, base_url: str, api_key: str | None, timeout: float, retry: RetryPolicy, binary: bool) -> None:
        self._requests = _Requests(base_url, api_key, binary)
        self._pool = AsyncPool(self._requests.origin, timeout)
        self._retry = retry

    async def send(self, call: Call) -> Any:
        target, body, headers = self._requests.build(call)
        for attempt in itertools.count():
            response = None
            try:
                response = await self._pool.request(call.method, target, body, headers)
                delay = _retry_delay(call, self._retry, attempt, self._requests.base_url, response=response)
            except _TRANSPORT_ERRORS as exc:
                delay = _retry_delay(call, self._retry, attempt, self._requests.base_url, exc=exc)
            if delay is None:
                return self._requests.answer(call, response)
            await asyncio.sleep(delay)

    async def close(self) -> None:
        await self._pool.close()
