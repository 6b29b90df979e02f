"""The HTTP backends: each operation described once as a `Call` (`HTTPOps`), sent by the sync
or the async transport (`_http.py`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from scorecard.service.schemas import (
    BUFFER_HEADER,
    BufferConfig,
    BufferList,
    BufferStats,
    Entry,
    EntryPage,
    RekeyResponse,
    StoreResponse,
)

from ._backend import Columns, EntryFilters, Near
from ._exceptions import InvalidInputError
from ._http import AsyncHTTPTransport, Call, HTTPTransport
from .types import Retrieval


def _columns_payload(cols: Columns | dict[str, Any]) -> dict[str, Any]:
    """Columns -> the wire's columnar form (one key matrix, one state matrix or none)."""
    payload: dict[str, Any] = {
        "key": np.ascontiguousarray(cols["keys"], np.float32),
        "action": np.asarray(cols["actions"]).tolist(),
        "q": np.asarray(cols["q"], dtype=np.float64).tolist(),
    }
    if cols.get("states") is not None:  # `_store_columns` gives a (B, state_dim) array or None
        if not isinstance(cols["states"], np.ndarray):  # `store_entries` with a state on some entries only
            raise InvalidInputError("over HTTP the SDK stores states for every entry of a batch or for none; "
                                    "store those with a state and those without in separate calls",
                                    status_code=422, code="invalid_input", field="entries.state")  # fmt: skip
        payload["state"] = np.ascontiguousarray(cols["states"], np.float32)
    if cols.get("positions") is not None:  # plain floats: the wire's arrays are float32, positions float64
        payload["position"] = _position_rows(cols["positions"])
    for wire, name in (("advantage", "advantages"), ("source", "sources"), ("agent_id", "agent_ids"),
                       ("episode_id", "episode_ids"), ("step", "steps"), ("meta", "metas")):  # fmt: skip
        value: Any = cols.get(name)
        if value is not None:
            payload[wire] = (
                value if isinstance(value, str) else [v.item() if isinstance(v, np.generic) else v for v in value]
            )
    return payload


def _position_rows(positions: Any) -> list[Any]:
    if isinstance(positions, np.ndarray):
        return positions.tolist()
    return [p.tolist() if isinstance(p, np.ndarray) else p for p in positions]


def _routed_to(buffer: str) -> dict[str, str]:
    """The two calls whose path names no buffer say which one they act on: a shard proxy routes
    them by it (docs/sharding.md); a server on its own only checks it against the body."""
    return {BUFFER_HEADER: buffer}


def _snapshot_name(data: bytes) -> str | None:
    from scorecard.service.engine.errors import InvalidInput  # on import only
    from scorecard.service.engine.snapshot import peek_name

    try:
        return peek_name(data)
    except InvalidInput:  # not a snapshot: the server says so, with its own error
        return None


class HTTPOps:
    """The request of each operation, and how its answer is read."""

    @staticmethod
    def health() -> Call:
        return Call("GET", "/healthz", safe=True)

    @staticmethod
    def ready() -> Call:
        return Call("GET", "/readyz", safe=True)

    @staticmethod
    def create_buffer(config: BufferConfig) -> Call:
        return Call("POST", "/v1/buffers", payload=config.model_dump(), safe=True, parse=BufferStats.model_validate,
                    headers=_routed_to(config.name))  # fmt: skip

    @staticmethod
    def list_buffers() -> Call:
        return Call("GET", "/v1/buffers", safe=True, parse=lambda d: BufferList.model_validate(d).buffers)

    @staticmethod
    def get_buffer(name: str) -> Call:
        return Call("GET", f"/v1/buffers/{name}", safe=True, parse=BufferStats.model_validate)

    @staticmethod
    def delete_buffer(name: str) -> Call:
        return Call("DELETE", f"/v1/buffers/{name}")

    @staticmethod
    def store(name: str, cols: Columns, idempotency_key: str) -> Call:
        # Columns, not a list of entry objects: one key matrix to encode and decode.
        payload = {"columns": _columns_payload(cols), "idempotency_key": idempotency_key}
        return Call("POST", f"/v1/buffers/{name}/entries", payload=payload, safe=True,
                    parse=StoreResponse.model_validate)  # fmt: skip

    @staticmethod
    def query(name: str, queries: np.ndarray, k: int, tau: float, include_keys: bool, include_states: bool,
              near: Near | None = None) -> Call:  # fmt: skip
        payload: dict[str, Any] = {"queries": queries, "k": k, "tau": tau}
        if include_keys:
            payload["include_keys"] = True
        if include_states:
            payload["include_states"] = True
        if near is not None:
            payload["near"] = {"positions": _position_rows(np.asarray(near[0], np.float64)), "radius": near[1]}
        return Call("POST", f"/v1/buffers/{name}/query", payload=payload, safe=True, parse=Retrieval.from_payload)

    @staticmethod
    def list_entries(name: str, filters: EntryFilters) -> Call:
        params = {k: v for k, v in filters.items() if v is not None}
        return Call("GET", f"/v1/buffers/{name}/entries", params=params, safe=True, parse=EntryPage.model_validate)

    @staticmethod
    def get_entry(name: str, entry_id: int) -> Call:
        return Call("GET", f"/v1/buffers/{name}/entries/{int(entry_id)}", safe=True, parse=Entry.model_validate)

    @staticmethod
    def delete_entry(name: str, entry_id: int) -> Call:
        return Call("DELETE", f"/v1/buffers/{name}/entries/{int(entry_id)}")

    @staticmethod
    def relabel(name: str, entry_id: int, q: float, reason: str) -> Call:
        return Call("PATCH", f"/v1/buffers/{name}/entries/{int(entry_id)}", payload={"q": q, "reason": reason},
                    parse=Entry.model_validate)  # fmt: skip

    @staticmethod
    def rekey(name: str, ids: list[int], keys: np.ndarray) -> Call:
        return Call("POST", f"/v1/buffers/{name}/rekey", payload={"ids": ids, "keys": keys}, safe=True,
                    parse=RekeyResponse.model_validate)  # fmt: skip

    @staticmethod
    def export_buffer(name: str) -> Call:
        return Call("GET", f"/v1/buffers/{name}/export", safe=True, raw=True)

    @staticmethod
    def import_buffer(data: bytes, name: str | None, replace: bool) -> Call:
        params: dict[str, Any] = {"replace": "true" if replace else "false"}
        if name is not None:
            params["name"] = name
        target = name if name is not None else _snapshot_name(data)
        return Call("POST", "/v1/buffers/import", content=data, params=params, parse=BufferStats.model_validate,
                    headers=None if target is None else _routed_to(target))  # fmt: skip


class HTTPBackend:
    """`Backend` over HTTP: a keep-alive pool of http.client connections, with retries."""

    def __init__(self, transport: HTTPTransport) -> None:
        self._transport = transport

    def health(self) -> dict[str, Any]:
        return self._transport.send(HTTPOps.health())

    def ready(self) -> dict[str, Any]:
        return self._transport.send(HTTPOps.ready())

    def create_buffer(self, config: BufferConfig) -> BufferStats:
        return self._transport.send(HTTPOps.create_buffer(config))

    def list_buffers(self) -> list[BufferStats]:
        return self._transport.send(HTTPOps.list_buffers())

    def get_buffer(self, name: str) -> BufferStats:
        return self._transport.send(HTTPOps.get_buffer(name))

    def delete_buffer(self, name: str) -> None:
        self._transport.send(HTTPOps.delete_buffer(name))

    def store(self, name: str, columns: Columns, idempotency_key: str) -> StoreResponse:
        return self._transport.send(HTTPOps.store(name, columns, idempotency_key))

    def query(self, name: str, queries: np.ndarray, k: int, tau: float, include_keys: bool,
              include_states: bool, near: Near | None = None) -> Retrieval:  # fmt: skip
        return self._transport.send(HTTPOps.query(name, queries, k, tau, include_keys, include_states, near))

    def list_entries(self, name: str, filters: EntryFilters) -> EntryPage:
        return self._transport.send(HTTPOps.list_entries(name, filters))

    def get_entry(self, name: str, entry_id: int) -> Entry:
        return self._transport.send(HTTPOps.get_entry(name, entry_id))

    def delete_entry(self, name: str, entry_id: int) -> None:
        self._transport.send(HTTPOps.delete_entry(name, entry_id))

    def relabel(self, name: str, entry_id: int, q: float, reason: str) -> Entry:
        return self._transport.send(HTTPOps.relabel(name, entry_id, q, reason))

    def rekey(self, name: str, ids: list[int], keys: np.ndarray) -> RekeyResponse:
        return self._transport.send(HTTPOps.rekey(name, ids, keys))

    def export_buffer(self, name: str) -> bytes:
        return self._transport.send(HTTPOps.export_buffer(name))

    def import_buffer(self, data: bytes, name: str | None, replace: bool) -> BufferStats:
        return self._transport.send(HTTPOps.import_buffer(data, name, replace))

    def close(self) -> None:
        self._transport.close()


class AsyncHTTPBackend:
    """`AsyncBackend` over HTTP: the same calls over an aiohttp session."""

    def __init__(self, transport: AsyncHTTPTransport) -> None:
        self._transport = transport

    async def health(self) -> dict[str, Any]:
        return await self._transport.send(HTTPOps.health())

    async def ready(self) -> dict[str, Any]:
        return await self._transport.send(HTTPOps.ready())

    async def create_buffer(self, config: BufferConfig) -> BufferStats:
        return await self._transport.send(HTTPOps.create_buffer(config))

    async def list_buffers(self) -> list[BufferStats]:
        return await self._transport.send(HTTPOps.list_buffers())

    async def get_buffer(self, name: str) -> BufferStats:
        return await self._transport.send(HTTPOps.get_buffer(name))

    async def delete_buffer(self, name: str) -> None:
        await self._transport.send(HTTPOps.delete_buffer(name))

    async def store(self, name: str, columns: Columns, idempotency_key: str) -> StoreResponse:
        return await self._transport.send(HTTPOps.store(name, columns, idempotency_key))

    async def query(self, name: str, queries: np.ndarray, k: int, tau: float, include_keys: bool,
                    include_states: bool, near: Near | None = None) -> Retrieval:  # fmt: skip
        return await self._transport.send(HTTPOps.query(name, queries, k, tau, include_keys, include_states, near))

    async def list_entries(self, name: str, filters: EntryFilters) -> EntryPage:
        return await self._transport.send(HTTPOps.list_entries(name, filters))

    async def get_entry(self, name: str, entry_id: int) -> Entry:
        return await self._transport.send(HTTPOps.get_entry(name, entry_id))

    async def delete_entry(self, name: str, entry_id: int) -> None:
        await self._transport.send(HTTPOps.delete_entry(name, entry_id))

    async def relabel(self, name: str, entry_id: int, q: float, reason: str) -> Entry:
        return await self._transport.send(HTTPOps.relabel(name, entry_id, q, reason))

    async def rekey(self, name: str, ids: list[int], keys: np.ndarray) -> RekeyResponse:
        return await self._transport.send(HTTPOps.rekey(name, ids, keys))

    async def export_buffer(self, name: str) -> bytes:
        return await self._transport.send(HTTPOps.export_buffer(name))

    async def import_buffer(self, data: bytes, name: str | None, replace: bool) -> BufferStats:
        return await self._transport.send(HTTPOps.import_buffer(data, name, replace))

    async def close(self) -> None:
        await self._transport.close()
