"""The operations of the memory API, described once for HTTP and implemented once in-process.

`HTTPOps` turns each operation into a `Call`; `EmbeddedOps` runs it on a `MemoryEngine` in this
process. Both take and return the same types, so the client facade does not care which it has.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import numpy as np

from scorecard.service.engine import EngineError, EntryBatch, MemoryEngine
from scorecard.service.schemas import (
    BufferConfig,
    BufferList,
    BufferStats,
    Entry,
    EntryPage,
    RekeyResponse,
    StoreResponse,
)

from ._exceptions import error_for_status
from ._http import Call
from .types import Retrieval

Columns = dict[str, Any]  # keys, actions, q, advantages, sources, agent_ids, episode_ids, steps, states, metas


def _columns_payload(cols: Columns) -> dict[str, Any]:
    """Columns -> the wire's columnar form (one key matrix, one state matrix or none)."""
    payload: dict[str, Any] = {
        "key": np.ascontiguousarray(cols["keys"], np.float32),
        "action": np.asarray(cols["actions"]).tolist(),
        "q": np.asarray(cols["q"], dtype=np.float64).tolist(),
    }
    if cols.get("states") is not None:  # `_store_columns` gives a (B, state_dim) array or None
        payload["state"] = np.ascontiguousarray(cols["states"], np.float32)
    for wire, name in (("advantage", "advantages"), ("source", "sources"), ("agent_id", "agent_ids"),
                       ("episode_id", "episode_ids"), ("step", "steps"), ("meta", "metas")):  # fmt: skip
        value = cols.get(name)
        if value is not None:
            payload[wire] = value if isinstance(value, str) else [
                v.item() if isinstance(v, np.generic) else v for v in value]
    return payload


class HTTPOps:
    @staticmethod
    def health() -> Call:
        return Call("GET", "/healthz", safe=True)

    @staticmethod
    def ready() -> Call:
        return Call("GET", "/readyz", safe=True)

    @staticmethod
    def create_buffer(config: BufferConfig) -> Call:
        return Call("POST", "/v1/buffers", payload=config.model_dump(), safe=True, parse=BufferStats.model_validate)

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
    def query(name: str, queries: np.ndarray, k: int, tau: float, include_keys: bool, include_states: bool) -> Call:
        payload: dict[str, Any] = {"queries": queries, "k": k, "tau": tau}
        if include_keys:
            payload["include_keys"] = True
        if include_states:
            payload["include_states"] = True
        return Call("POST", f"/v1/buffers/{name}/query", payload=payload, safe=True,
                    parse=Retrieval.from_payload)

    @staticmethod
    def list_entries(name: str, params: dict[str, Any]) -> Call:
        params = {k: v for k, v in params.items() if v is not None}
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
        return Call("POST", "/v1/buffers/import", content=data, params=params, parse=BufferStats.model_validate)


# -- embedded ---------------------------------------------------------------------------------

_engines: dict[str, tuple[MemoryEngine, int]] = {}
_engines_lock = threading.Lock()


def open_engine(path: Path | None, durability: str, blas_threads: int | None) -> MemoryEngine:
    """One engine per directory per process, shared by every client opened on it."""
    if path is None:
        return MemoryEngine(None, durability, blas_threads)  # type: ignore[arg-type]
    key = str(path.resolve())
    with _engines_lock:
        engine, refs = _engines.get(key, (None, 0))
        if engine is None:
            engine = MemoryEngine(path, durability, blas_threads)  # type: ignore[arg-type]
        _engines[key] = (engine, refs + 1)
        return engine


def release_engine(engine: MemoryEngine) -> None:
    if engine.data_dir is None:
        engine.close()
        return
    key = str(engine.data_dir.resolve())
    with _engines_lock:
        _, refs = _engines.get(key, (engine, 1))
        if refs <= 1:
            _engines.pop(key, None)
            engine.close()
        else:
            _engines[key] = (engine, refs - 1)


def _mapped(exc: EngineError) -> Exception:
    return error_for_status(exc.status, exc.code, exc.message, exc.field)


class EmbeddedOps:
    """The same operations on an in-process engine (no HTTP, no serialisation)."""

    def __init__(self, engine: MemoryEngine, actor: str) -> None:
        self.engine = engine
        self.actor = actor

    def run(self, op: str, *args: Any) -> Any:
        try:
            return getattr(self, f"_{op}")(*args)
        except EngineError as exc:
            raise _mapped(exc) from None

    def _health(self) -> dict[str, Any]:
        return {"status": "ok", "version": "embedded"}

    def _ready(self) -> dict[str, Any]:
        return {"status": "ready" if self.engine.ready else "loading", "buffers": len(self.engine.buffers())}

    def _create_buffer(self, config: BufferConfig) -> BufferStats:
        buffer, _ = self.engine.create_buffer(config)
        return BufferStats.model_validate(buffer.stats())

    def _list_buffers(self) -> list[BufferStats]:
        return [BufferStats.model_validate(b.stats()) for b in self.engine.buffers()]

    def _get_buffer(self, name: str) -> BufferStats:
        return BufferStats.model_validate(self.engine.buffer(name).stats())

    def _delete_buffer(self, name: str) -> None:
        self.engine.delete_buffer(name)

    def _store(self, name: str, cols: Columns, idempotency_key: str) -> StoreResponse:
        batch = EntryBatch.from_columns(**cols)
        outcome = self.engine.buffer(name).store_batch(batch, idempotency_key)
        return StoreResponse.model_construct(ids=outcome.ids, evicted=outcome.evicted, replayed=outcome.replayed)

    def _query(self, name: str, queries: np.ndarray, k: int, tau: float, include_keys: bool,
               include_states: bool) -> Retrieval:  # fmt: skip
        out = self.engine.buffer(name).query(queries, k, tau, include_keys, include_states)
        r = out.result
        return Retrieval(
            ids=r.ids, similarities=r.similarities, weights=r.weights, actions=r.actions, q=r.q,
            pooled_key=r.pooled_key, pooled_action_hist=r.pooled_action_hist, pooled_q=r.pooled_q,
            keys=out.keys, states=out.states,
        )  # fmt: skip

    def _list_entries(self, name: str, params: dict[str, Any]) -> EntryPage:
        entries, cursor = self.engine.buffer(name).list_entries(**params)
        return EntryPage(entries=[Entry.model_validate(e) for e in entries], next_cursor=cursor)

    def _get_entry(self, name: str, entry_id: int) -> Entry:
        return Entry.model_validate(self.engine.buffer(name).entry(int(entry_id)))

    def _delete_entry(self, name: str, entry_id: int) -> None:
        self.engine.buffer(name).delete_entry(int(entry_id))

    def _relabel(self, name: str, entry_id: int, q: float, reason: str) -> Entry:
        return Entry.model_validate(self.engine.buffer(name).relabel(int(entry_id), q, reason, self.actor))

    def _rekey(self, name: str, ids: list[int], keys: np.ndarray) -> RekeyResponse:
        return RekeyResponse(updated=self.engine.buffer(name).rekey(ids, keys))

    def _export_buffer(self, name: str) -> bytes:
        return self.engine.export_buffer(name)

    def _import_buffer(self, data: bytes, name: str | None, replace: bool) -> BufferStats:
        return BufferStats.model_validate(self.engine.import_buffer(data, name, replace).stats())
