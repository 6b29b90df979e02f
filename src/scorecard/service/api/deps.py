"""Dependencies: the engine, the settings and the caller's role, injected into routes.

All are `async def`: FastAPI runs a plain `def` dependency in a worker thread, which costs more
than the whole query it guards.
"""

from __future__ import annotations

from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from typing import Any

from fastapi import Request

from ..auth import ANONYMOUS_ADMIN, Keyring, Principal
from ..config import Settings
from ..engine import MemoryEngine
from ..engine.errors import NotReady
from ..schemas import Role
from .errors import ApiError


async def get_engine(request: Request) -> MemoryEngine:
    engine = request.app.state.engine
    if engine is None or not engine.ready:
        raise NotReady("the store is not open yet")
    return engine


def _presented_key(request: Request) -> str | None:
    auth = request.headers.get("authorization")
    if auth:
        scheme, _, token = auth.partition(" ")
        if scheme.lower() == "bearer" and token.strip():
            return token.strip()
    return request.headers.get("x-api-key")


@dataclass(frozen=True)
class Context:
    """Everything a route needs, resolved by one dependency (each dependency costs per request)."""

    engine: MemoryEngine
    settings: Settings
    principal: Principal


def authenticate(request: Request, role: Role) -> Principal:
    """401 without a known key, 403 with a key of too low a role."""
    keyring: Keyring = request.app.state.keyring
    if keyring.empty:
        return ANONYMOUS_ADMIN
    presented = _presented_key(request)
    if presented is None:
        raise ApiError(401, "unauthenticated", "missing API key (Authorization: Bearer <key> or X-API-Key)",
                       headers={"WWW-Authenticate": "Bearer"})  # fmt: skip
    principal = keyring.authenticate(presented)
    if principal is None:
        raise ApiError(401, "unauthenticated", "unknown API key", headers={"WWW-Authenticate": "Bearer"})
    if not principal.allows(role):
        raise ApiError(403, "forbidden", f"key {principal.name!r} has role {principal.role!r}; this needs {role!r}")
    return principal


def context(role: Role) -> Callable[[Request], Coroutine[Any, Any, Context]]:
    async def dependency(request: Request) -> Context:
        principal = authenticate(request, role)  # auth first: no hints about the store to strangers
        return Context(await get_engine(request), request.app.state.settings, principal)

    return dependency
