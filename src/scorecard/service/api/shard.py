"""Behind the shard proxy: each response names the shard that gave it (X-Scorecard-Shard), and
a create or import routed by the X-Scorecard-Buffer header must act on the buffer it names."""

from __future__ import annotations

from starlette.requests import Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from ..schemas import BUFFER_HEADER, SHARD_HEADER
from .errors import ApiError


class ShardHeader:
    """Adds X-Scorecard-Shard: NAME to every HTTP response (installed only for a named shard)."""

    def __init__(self, app: ASGIApp, name: str) -> None:
        self.app = app
        self.header = (SHARD_HEADER.lower().encode(), name.encode())

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def named(message: Message) -> None:
            if message["type"] == "http.response.start":
                message["headers"] = [*message.get("headers", ()), self.header]
            await send(message)

        await self.app(scope, receive, named)


def check_routed_buffer(request: Request, name: str, field: str) -> None:
    """The proxy sent this request to the shard of the header's buffer: refuse to act on another
    (it would land on a shard that is not its own). No header (a server on its own): no check."""
    routed = request.headers.get(BUFFER_HEADER)
    if routed is not None and routed != name:
        raise ApiError(400, "buffer_mismatch", f"the {BUFFER_HEADER} header says {routed!r} but the request acts "
                       f"on buffer {name!r} (its {field}): a shard proxy routes it by the header, so the two must "
                       "agree", field)  # fmt: skip
