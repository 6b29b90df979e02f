"""The embedded backends: the same operations on a `MemoryEngine` in this process (no HTTP, no
serialisation), with the engine's errors raised as the SDK's exceptions, as over HTTP."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from scorecard.service.engine import EngineError, EntryBatch, MemoryEngine
from scorecard.service.schemas import BufferConfig, BufferStats, Entry, EntryPage, RekeyResponse, StoreResponse

from ._backend import Columns, EntryFilters, Near
from ._exceptions import error_for_status
from .types import Retrieval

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


@contextmanager
def _as_sdk_errors() -> Iterator[None]:
    try:
        yield
    except EngineError as exc:
        raise error_for_status(exc.status, exc.code, exc.message, exc.field) from None


class EmbeddedBackend:
    """`Backend` on an engine in this process; `close` releases the engine (shared per directory)."""

    def __init__(self, engine: MemoryEngine, actor: str) -> None:
        self.engine = engine
        self.actor = actor  # who relabels, in the entries' audit history

    def health(self) -> dict[str, Any]:
        return {"status": "ok", "version": "embedded"}

    def ready(self) -> dict[str, Any]:
        return {"status": "ready" if self.engine.ready else "loading", "buffers": len(self.engine.buffers())}

    def create_buffer(self, config: BufferConfig) -> BufferStats:
        with _as_sdk_errors():
            buffer, _ = self.engine.create_buffer(config)
            return BufferStats.model_validate(buffer.stats())

    def list_buffers(self) -> list[BufferStats]:
        return [BufferStats.model_validate(b.stats()) for b in self.engine.buffers()]

    def get_buffer(self, name: str) -> BufferStats:
        with _as_sdk_errors():
            return BufferStats.model_validate(self.engine.buffer(name).stats())

    def delete_buffer(self, name: str) -> None:
        with _as_sdk_errors():
            self.engine.delete_buffer(name)

    def store(self, name: str, columns: Columns, idempotency_key: str) -> StoreResponse:
        with _as_sdk_errors():
            batch = EntryBatch.from_columns(**columns)
            outcome = self.engine.buffer(name).store_batch(batch, idempotency_key)
        return StoreResponse.model_construct(ids=outcome.ids, evicted=outcome.evicted, replayed=outcome.replayed)

    def query(self, name: str, queries: np.ndarray, k: int, tau: float, include_keys: bool,
              include_states: bool, near: Near | None = None) -> Retrieval:  # fmt: skip
        positions, radius = (None, None) if near is None else near
        with _as_sdk_errors():
            out = self.engine.buffer(name).query(queries, k, tau, include_keys, include_states, positions, radius)
        r = out.result
        return Retrieval(
            ids=r.ids, similarities=r.similarities, weights=r.weights, actions=r.actions, q=r.q,
            pooled_key=r.pooled_key, pooled_action_hist=r.pooled_action_hist, pooled_q=r.pooled_q,
            keys=out.keys, states=out.states, found=r.found,  # type: ignore[arg-type]  # None: k for every row
        )  # fmt: skip

    def list_entries(self, name: str, filters: EntryFilters) -> EntryPage:
        with _as_sdk_errors():
            entries, cursor = self.engine.buffer(name).list_entries(**filters)
        return EntryPage(entries=[Entry.model_validate(e) for e in entries], next_cursor=cursor)

    def get_entry(self, name: str, entry_id: int) -> Entry:
        with _as_sdk_errors():
            return Entry.model_validate(self.engine.buffer(name).entry(int(entry_id)))

    def delete_entry(self, name: str, entry_id: int) -> None:
        with _as_sdk_errors():
            self.engine.buffer(name).delete_entry(int(entry_id))

    def relabel(self, name: str, entry_id: int, q: float, reason: str) -> Entry:
        with _as_sdk_errors():
            return Entry.model_validate(self.engine.buffer(name).relabel(int(entry_id), q, reason, self.actor))

    def rekey(self, name: str, ids: list[int], keys: np.ndarray) -> RekeyResponse:
        with _as_sdk_errors():
            return RekeyResponse(updated=self.engine.buffer(name).rekey(ids, keys))

    def export_buffer(self, name: str) -> bytes:
        with _as_sdk_errors():
            return self.engine.export_buffer(name)

    def import_buffer(self, data: bytes, name: str | None, replace: bool) -> BufferStats:
        with _as_sdk_errors():
            return BufferStats.model_validate(self.engine.import_buffer(data, name, replace).stats())

    def close(self) -> None:
        release_engine(self.engine)


class AsyncEmbeddedBackend:
    """`AsyncBackend` on an engine in this process. Reads and queries run inline (sub-millisecond:
    a thread hop would cost more); writes, which wait for fsync, run in a worker thread."""

    def __init__(self, engine: MemoryEngine, actor: str) -> None:
        self._sync = EmbeddedBackend(engine, actor)

    @property
    def engine(self) -> MemoryEngine:
        return self._sync.engine

    async def health(self) -> dict[str, Any]:
        return self._sync.health()

    async def ready(self) -> dict[str, Any]:
        return self._sync.ready()

    async def create_buffer(self, config: BufferConfig) -> BufferStats:
        return await asyncio.to_thread(self._sync.create_buffer, config)

    async def list_buffers(self) -> list[BufferStats]:
        return self._sync.list_buffers()

    async def get_buffer(self, name: str) -> BufferStats:
        return self._sync.get_buffer(name)

    async def delete_buffer(self, name: str) -> None:
        await asyncio.to_thread(self._sync.delete_buffer, name)

    async def store(self, name: str, columns: Columns, idempotency_key: str) -> StoreResponse:
        return await asyncio.to_thread(self._sync.store, name, columns, idempotency_key)

    async def query(self, name: str, queries: np.ndarray, k: int, tau: float, include_keys: bool,
                    include_states: bool, near: Near | None = None) -> Retrieval:  # fmt: skip
        return self._sync.query(name, queries, k, tau, include_keys, include_states, near)

    async def list_entries(self, name: str, filters: EntryFilters) -> EntryPage:
        return await asyncio.to_thread(self._sync.list_entries, name, filters)

    async def get_entry(self, name: str, entry_id: int) -> Entry:
        return self._sync.get_entry(name, entry_id)

    async def delete_entry(self, name: str, entry_id: int) -> None:
        await asyncio.to_thread(self._sync.delete_entry, name, entry_id)

    async def relabel(self, name: str, entry_id: int, q: float, reason: str) -> Entry:
        return await asyncio.to_thread(self._sync.relabel, name, entry_id, q, reason)

    async def rekey(self, name: str, ids: list[int], keys: np.ndarray) -> RekeyResponse:
        return await asyncio.to_thread(self._sync.rekey, name, ids, keys)

    async def export_buffer(self, name: str) -> bytes:
        return await asyncio.to_thread(self._sync.export_buffer, name)

    async def import_buffer(self, data: bytes, name: str | None, replace: bool) -> BufferStats:
        return await asyncio.to_thread(self._sync.import_buffer, data, name, replace)

    async def close(self) -> None:
        self._sync.close()
