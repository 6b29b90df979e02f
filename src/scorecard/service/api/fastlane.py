"""A fast lane for the hottest route: POST /v1/buffers/{name}/query skips FastAPI's routing and
dependency solving (measured at ~40% of the server's work per batch-1 query) and calls the very
same route function with the same context, authentication and error bodies.

Anything it does not recognise (other paths, an invalid buffer name) goes on to FastAPI
unchanged, so the OpenAPI document, validation errors and 404s stay FastAPI's.
"""

from __future__ import annotations

import logging
import re
from typing import Any

from pydantic import ValidationError
from starlette.requests import Request
from starlette.types import ASGIApp, Receive, Scope, Send

from ..engine.errors import EngineError
from ..schemas import NAME_PATTERN
from .deps import Context, authenticate, get_engine
from .errors import ApiError, error_response, validation_response
from .routes import query

log = logging.getLogger("scorecard.service")
_PREFIX, _SUFFIX = "/v1/buffers/", "/query"
_NAME = re.compile(NAME_PATTERN)


class QueryFastLane:
    def __init__(self, app: ASGIApp, state: Any, route: Any) -> None:
        self.app = app
        self.state = state  # the FastAPI app's state: settings, keyring, engine
        self.route = route  # the query route, for the metrics' route label

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        name = _query_buffer(scope)
        if name is None:
            await self.app(scope, receive, send)
            return
        scope["route"] = self.route
        request = Request(scope, receive)  # scope["app"] is the FastAPI app (Starlette sets it)
        try:
            principal = authenticate(request, "agent")
            ctx = Context(await get_engine(request), self.state.settings, principal)
            response = await query(request, name, ctx)
        except ApiError as exc:
            response = error_response(exc.status, exc.code, exc.message, exc.field, exc.headers)
        except EngineError as exc:
            response = error_response(exc.status, exc.code, exc.message, exc.field)
        except ValidationError as exc:
            response = validation_response(exc.errors())
        except Exception as exc:  # noqa: BLE001 - same contract as the app's catch-all handler
            log.exception("unhandled error")
            response = error_response(500, "internal", f"internal error: {type(exc).__name__}")
        await response(scope, receive, send)


def _query_buffer(scope: Scope) -> str | None:
    if scope["type"] != "http" or scope["method"] != "POST":
        return None
    path: str = scope["path"]
    if not (path.startswith(_PREFIX) and path.endswith(_SUFFIX)):
        return None
    name = path[len(_PREFIX) : -len(_SUFFIX)]
    return name if _NAME.fullmatch(name) else None
