"""`MemoryClient` and `AsyncMemoryClient`: one interface, two backends chosen by address.

    http://host:port         the memory service over HTTP (msgpack by default)
    embedded:PATH            the same engine in this process, persistent under PATH
    memory://                the same engine in this process, in memory only

Code that uses memory does not change between them. The address and API key default to the
SCORECARD_MEMORY and SCORECARD_API_KEY environment variables.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import AsyncIterator, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from scorecard.service.config import DEFAULT_PORT
from scorecard.service.schemas import BufferConfig, BufferStats, Entry, EntryIn, EntryPage, RekeyResponse, StoreResponse

from ._arrays import to_numpy, to_numpy_or_none
from ._backend import AsyncBackend, Backend, Columns, EntryFilters, Near
from ._embedded import AsyncEmbeddedBackend, EmbeddedBackend, open_engine
from ._exceptions import InvalidInputError
from ._http import AsyncHTTPTransport, HTTPTransport, RetryPolicy
from ._http_backend import AsyncHTTPBackend, HTTPBackend
from .types import Retrieval

DEFAULT_ADDRESS = f"http://127.0.0.1:{DEFAULT_PORT}"
ENV_ADDRESS = "SCORECARD_MEMORY"
ENV_API_KEY = "SCORECARD_API_KEY"


def parse_address(address: str | os.PathLike[str] | None) -> tuple[str, Any]:
    """-> ("http", base_url) or ("embedded", Path | None)."""
    text = os.fspath(address) if address is not None else os.environ.get(ENV_ADDRESS, DEFAULT_ADDRESS)
    if text.startswith(("http://", "https://")):
        return "http", text.rstrip("/")
    if text in ("memory://", "memory:", ":memory:", "embedded::memory:"):
        return "embedded", None
    for prefix in ("embedded://", "embedded:"):
        if text.startswith(prefix):
            path = text[len(prefix) :]
            if not path:
                raise ValueError(f"memory address {text!r} names no directory (use memory:// for in-memory)")
            return "embedded", Path(path)
    raise ValueError(f"memory address {text!r}: expected http(s)://host:port, embedded:PATH or memory://")


def _store_columns(
    keys: Any, actions: Any, q: Any, advantages: Any, sources: Sequence[str] | str,
    agent_ids: Sequence[str | None] | str | None, episode_ids: Sequence[str | None] | str | None,
    steps: Any, states: Any, metas: Sequence[dict[str, Any] | None] | None, positions: Any = None,
) -> Columns:  # fmt: skip
    keys_arr = to_numpy(keys)
    if keys_arr.ndim == 1:
        keys_arr = keys_arr[None, :]
    actions_arr = np.asarray(to_numpy(actions, None)).reshape(-1)
    q_arr = to_numpy(q, np.float64).reshape(-1)
    states_arr = to_numpy_or_none(states)
    if states_arr is not None and states_arr.ndim == 1:
        states_arr = states_arr[None, :]
    adv = None if advantages is None else to_numpy(advantages, np.float64).reshape(-1).tolist()
    step_list = None if steps is None else [None if s is None else int(s) for s in np.asarray(steps).reshape(-1)]
    return {
        "keys": keys_arr, "actions": actions_arr, "q": q_arr, "advantages": adv, "sources": sources,
        "agent_ids": agent_ids, "episode_ids": episode_ids, "steps": step_list,
        "states": states_arr, "metas": metas, "positions": _positions(positions),
    }  # fmt: skip


def _positions(value: Any) -> Any:
    """(B, 2) float64, or the rows as given when some are None or not numbers: the engine (or the
    service) checks each row and names it."""
    if value is None:
        return None
    if isinstance(value, (list, tuple)) and any(p is None for p in value):
        return [p.detach().cpu().numpy() if hasattr(p, "detach") else p for p in value]
    try:
        array = to_numpy(value, np.float64)
    except (TypeError, ValueError):
        return list(value)
    return array[None, :] if array.ndim == 1 else array


def _near(positions: Any, radius: Any, rows: int) -> Near | None:
    """A query's `near` filter; the engine (or the service) checks it and names the field."""
    if positions is None and radius is None:
        return None
    if positions is None or radius is None:
        missing = "near.positions" if positions is None else "near.radius"
        raise InvalidInputError(f"a near query needs both positions and radius; {missing} is missing",
                                status_code=422, code="invalid_input", field=missing)  # fmt: skip
    try:
        array = to_numpy(positions, np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"expected (B, 2) numbers ({exc})", status_code=422, code="invalid_input",
                                field="near.positions") from None  # fmt: skip
    if array.ndim == 1 and rows == 1:
        array = array[None, :]
    return array, radius.item() if isinstance(radius, np.generic) else radius


def _columns_from_entries(entries: Sequence[EntryIn | dict[str, Any]]) -> Columns:
    models = [e if isinstance(e, EntryIn) else EntryIn.model_validate(e) for e in entries]
    if not models:
        raise ValueError("store_entries needs at least one entry")
    dims = {m.key.shape[0] for m in models}
    if len(dims) > 1:
        raise ValueError(f"entries have keys of different sizes: {sorted(dims)}")
    return {
        "keys": np.stack([m.key for m in models]), "actions": np.asarray([m.action for m in models]),
        "q": np.asarray([m.q for m in models], np.float64), "advantages": [m.advantage for m in models],
        "sources": [m.source for m in models], "agent_ids": [m.agent_id for m in models],
        "episode_ids": [m.episode_id for m in models], "steps": [m.step for m in models],
        "states": _entry_states([m.state for m in models]), "metas": [m.meta for m in models],
        "positions": [m.position for m in models] if any(m.position is not None for m in models) else None,
    }  # fmt: skip


def _entry_states(states: list[np.ndarray | None]) -> Any:
    """None when no entry has a state, one (B, state_dim) matrix when all do (what the wire's
    columns carry); the rows as they are otherwise (the embedded engine takes them)."""
    if all(s is None for s in states):
        return None
    present = [s for s in states if s is not None]
    if len(present) == len(states) and len({s.shape for s in present}) == 1:
        return np.stack(present)
    return states


def _query_matrix(queries: Any) -> np.ndarray:
    array = to_numpy(queries)
    return array[None, :] if array.ndim == 1 else array


def _entry_params(after: int | None, limit: int, source: str | None, agent_id: str | None, episode_id: str | None,
                  q_min: float | None, q_max: float | None) -> EntryFilters:  # fmt: skip
    return {"after": after, "limit": limit, "source": source, "agent_id": agent_id, "episode_id": episode_id,
            "q_min": q_min, "q_max": q_max}  # fmt: skip


class _Base:
    def __init__(self, address: str | os.PathLike[str] | None, api_key: str | None) -> None:
        self.kind, self._target = parse_address(address)
        target = self._target
        self.address = target if self.kind == "http" else (f"embedded:{target}" if target else "memory://")
        self._api_key = api_key if api_key is not None else os.environ.get(ENV_API_KEY)
        self._closed = False

    @property
    def is_embedded(self) -> bool:
        return self.kind == "embedded" and not self._closed

    def _closed_error(self) -> RuntimeError:
        return RuntimeError(f"{self!r} is closed")

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.address!r})"


class MemoryClient(_Base):
    """Synchronous client. Use as a context manager, or call close()."""

    def __init__(self, address: str | os.PathLike[str] | None = None, *, api_key: str | None = None,
                 timeout: float = 10.0, max_retries: int = 2, binary: bool = True, durability: str = "full",
                 blas_threads: int | None = 1, actor: str = "local") -> None:  # fmt: skip
        super().__init__(address, api_key)
        self._backend_: Backend
        if self.kind == "embedded":
            self._backend_ = EmbeddedBackend(open_engine(self._target, durability, blas_threads), actor)
        else:
            retry = RetryPolicy(max_retries=max_retries)
            self._backend_ = HTTPBackend(HTTPTransport(self._target, self._api_key, timeout, retry, binary))

    @property
    def _backend(self) -> Backend:
        if self._closed:
            raise self._closed_error()
        return self._backend_

    # -- service ---------------------------------------------------------------------------------

    def health(self) -> dict[str, Any]:
        return self._backend.health()

    def ready(self) -> dict[str, Any]:
        return self._backend.ready()

    # -- buffers ---------------------------------------------------------------------------------

    def create_buffer(self, name: str, dim: int, num_actions: int, capacity: int = 512,
                      state_dim: int | None = None) -> BufferStats:  # fmt: skip
        """Create a buffer, or return the existing one if its config is identical (ConflictError if not)."""
        config = BufferConfig(name=name, dim=dim, num_actions=num_actions, capacity=capacity, state_dim=state_dim)
        return self._backend.create_buffer(config)

    def list_buffers(self) -> list[BufferStats]:
        return self._backend.list_buffers()

    def get_buffer(self, name: str) -> BufferStats:
        return self._backend.get_buffer(name)

    def delete_buffer(self, name: str) -> None:
        self._backend.delete_buffer(name)

    # -- entries ---------------------------------------------------------------------------------

    def store(self, name: str, keys: Any, actions: Any, q: Any, *, advantages: Any = None,
              sources: Sequence[str] | str = "train", agent_ids: Sequence[str | None] | str | None = None,
              episode_ids: Sequence[str | None] | str | None = None, steps: Any = None, states: Any = None,
              metas: Sequence[dict[str, Any] | None] | None = None, positions: Any = None,
              idempotency_key: str | None = None) -> StoreResponse:  # fmt: skip
        """Store a batch atomically (columns: one row per entry; a str broadcasts to all rows).

        `positions`: (B, 2) [x, y] in the site map's frame, metres, or one [x, y] or None per row
        (None: that entry has no position, and a `near` query never finds it).

        A retry of the same call (same idempotency key, generated when not given) never
        inserts twice, so it is retried safely after a lost answer.
        """
        cols = _store_columns(keys, actions, q, advantages, sources, agent_ids, episode_ids, steps, states, metas,
                              positions)  # fmt: skip
        return self._backend.store(name, cols, idempotency_key or uuid.uuid4().hex)

    def store_entries(self, name: str, entries: Sequence[EntryIn | dict[str, Any]],
                      idempotency_key: str | None = None) -> StoreResponse:  # fmt: skip
        return self._backend.store(name, _columns_from_entries(entries), idempotency_key or uuid.uuid4().hex)

    def query(self, name: str, queries: Any, k: int = 5, tau: float = 1.0, *, include_keys: bool = False,
              include_states: bool = False, near: Any = None, radius: float | None = None) -> Retrieval:  # fmt: skip
        """Top-K cosine retrieval for a batch of queries (B, dim) or one query (dim,).

        `near` ((B, 2) positions, one per query; (2,) for one query) with `radius` (metres): each
        row only among the entries stored with a position within `radius` of its own. Rows may
        then find fewer than k: see `Retrieval.found`.
        """
        matrix = _query_matrix(queries)
        return self._backend.query(name, matrix, k, tau, include_keys, include_states,
                                   _near(near, radius, matrix.shape[0]))  # fmt: skip

    def list_entries(self, name: str, *, after: int | None = None, limit: int = 100, source: str | None = None,
                     agent_id: str | None = None, episode_id: str | None = None, q_min: float | None = None,
                     q_max: float | None = None) -> EntryPage:  # fmt: skip
        filters = _entry_params(after, limit, source, agent_id, episode_id, q_min, q_max)
        return self._backend.list_entries(name, filters)

    def iter_entries(self, name: str, *, page_size: int = 500, **filters: Any) -> Iterator[Entry]:
        after = None
        while True:
            page = self.list_entries(name, after=after, limit=page_size, **filters)
            yield from page.entries
            if page.next_cursor is None:
                return
            after = page.next_cursor

    def get_entry(self, name: str, entry_id: int) -> Entry:
        return self._backend.get_entry(name, entry_id)

    def delete_entry(self, name: str, entry_id: int) -> None:
        self._backend.delete_entry(name, entry_id)

    def relabel(self, name: str, entry_id: int, q: float, reason: str = "") -> Entry:
        """Override an entry's label (curator); the next query sees it."""
        return self._backend.relabel(name, entry_id, float(q), reason)

    def rekey(self, name: str, ids: Sequence[int], keys: Any) -> RekeyResponse:
        """Replace the keys of `ids` in one atomic batch (after the projection f_c changed)."""
        return self._backend.rekey(name, [int(i) for i in ids], _query_matrix(keys))

    # -- snapshots -------------------------------------------------------------------------------

    def export_buffer(self, name: str, path: str | os.PathLike[str] | None = None) -> bytes:
        data = self._backend.export_buffer(name)
        if path is not None:
            Path(path).write_bytes(data)
        return data

    def import_buffer(self, source: bytes | str | os.PathLike[str], name: str | None = None,
                      replace: bool = False) -> BufferStats:  # fmt: skip
        data = source if isinstance(source, bytes) else Path(source).read_bytes()
        return self._backend.import_buffer(data, name, replace)

    # -- lifecycle -------------------------------------------------------------------------------

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._backend_.close()

    def __enter__(self) -> MemoryClient:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class AsyncMemoryClient(_Base):
    """Asynchronous client with the same methods as MemoryClient (awaitable)."""

    def __init__(self, address: str | os.PathLike[str] | None = None, *, api_key: str | None = None,
                 timeout: float = 10.0, max_retries: int = 2, binary: bool = True, durability: str = "full",
                 blas_threads: int | None = 1, actor: str = "local") -> None:  # fmt: skip
        super().__init__(address, api_key)
        self._backend_: AsyncBackend
        if self.kind == "embedded":
            self._backend_ = AsyncEmbeddedBackend(open_engine(self._target, durability, blas_threads), actor)
        else:
            retry = RetryPolicy(max_retries=max_retries)
            self._backend_ = AsyncHTTPBackend(AsyncHTTPTransport(self._target, self._api_key, timeout, retry, binary))

    @property
    def _backend(self) -> AsyncBackend:
        if self._closed:
            raise self._closed_error()
        return self._backend_

    async def health(self) -> dict[str, Any]:
        return await self._backend.health()

    async def ready(self) -> dict[str, Any]:
        return await self._backend.ready()

    async def create_buffer(self, name: str, dim: int, num_actions: int, capacity: int = 512,
                            state_dim: int | None = None) -> BufferStats:  # fmt: skip
        config = BufferConfig(name=name, dim=dim, num_actions=num_actions, capacity=capacity, state_dim=state_dim)
        return await self._backend.create_buffer(config)

    async def list_buffers(self) -> list[BufferStats]:
        return await self._backend.list_buffers()

    async def get_buffer(self, name: str) -> BufferStats:
        return await self._backend.get_buffer(name)

    async def delete_buffer(self, name: str) -> None:
        await self._backend.delete_buffer(name)

    async def store(self, name: str, keys: Any, actions: Any, q: Any, *, advantages: Any = None,
                    sources: Sequence[str] | str = "train", agent_ids: Sequence[str | None] | str | None = None,
                    episode_ids: Sequence[str | None] | str | None = None, steps: Any = None, states: Any = None,
                    metas: Sequence[dict[str, Any] | None] | None = None, positions: Any = None,
                    idempotency_key: str | None = None) -> StoreResponse:  # fmt: skip
        cols = _store_columns(keys, actions, q, advantages, sources, agent_ids, episode_ids, steps, states, metas,
                              positions)  # fmt: skip
        return await self._backend.store(name, cols, idempotency_key or uuid.uuid4().hex)

    async def store_entries(self, name: str, entries: Sequence[EntryIn | dict[str, Any]],
                            idempotency_key: str | None = None) -> StoreResponse:  # fmt: skip
        return await self._backend.store(name, _columns_from_entries(entries), idempotency_key or uuid.uuid4().hex)

    async def query(self, name: str, queries: Any, k: int = 5, tau: float = 1.0, *, include_keys: bool = False,
                    include_states: bool = False, near: Any = None,
                    radius: float | None = None) -> Retrieval:  # fmt: skip
        matrix = _query_matrix(queries)
        return await self._backend.query(name, matrix, k, tau, include_keys, include_states,
                                         _near(near, radius, matrix.shape[0]))  # fmt: skip

    async def list_entries(self, name: str, *, after: int | None = None, limit: int = 100,
                           source: str | None = None, agent_id: str | None = None, episode_id: str | None = None,
                           q_min: float | None = None, q_max: float | None = None) -> EntryPage:  # fmt: skip
        params = _entry_params(after, limit, source, agent_id, episode_id, q_min, q_max)
        return await self._backend.list_entries(name, params)

    async def iter_entries(self, name: str, *, page_size: int = 500, **filters: Any) -> AsyncIterator[Entry]:
        after = None
        while True:
            page = await self.list_entries(name, after=after, limit=page_size, **filters)
            for entry in page.entries:
                yield entry
            if page.next_cursor is None:
                return
            after = page.next_cursor

    async def get_entry(self, name: str, entry_id: int) -> Entry:
        return await self._backend.get_entry(name, entry_id)

    async def delete_entry(self, name: str, entry_id: int) -> None:
        await self._backend.delete_entry(name, entry_id)

    async def relabel(self, name: str, entry_id: int, q: float, reason: str = "") -> Entry:
        return await self._backend.relabel(name, entry_id, float(q), reason)

    async def rekey(self, name: str, ids: Sequence[int], keys: Any) -> RekeyResponse:
        return await self._backend.rekey(name, [int(i) for i in ids], _query_matrix(keys))

    async def export_buffer(self, name: str, path: str | os.PathLike[str] | None = None) -> bytes:
        data = await self._backend.export_buffer(name)
        if path is not None:
            Path(path).write_bytes(data)
        return data

    async def import_buffer(self, source: bytes | str | os.PathLike[str], name: str | None = None,
                            replace: bool = False) -> BufferStats:  # fmt: skip
        data = source if isinstance(source, bytes) else Path(source).read_bytes()
        return await self._backend.import_buffer(data, name, replace)

    async def close(self) -> None:
        if not self._closed:
            self._closed = True
            await self._backend_.close()

    async def __aenter__(self) -> AsyncMemoryClient:
        return self

    async def __aexit__(self, *exc: Any) -> None:
        await self.close()
