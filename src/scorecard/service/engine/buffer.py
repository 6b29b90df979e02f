"""One named FIFO scorecard buffer: validation, durable writes, in-memory reads.

Write path: validate -> SQLite transaction (commit = acknowledged) -> apply to memory.
Writers are serialised by ``_write_lock``; readers share ``_rw`` (a readers-writer lock), which
a writer takes exclusively just for the in-memory apply, never across a disk sync. So a query
never waits for an fsync, never sees half a batch, and queries run in parallel.
"""

from __future__ import annotations

import json
import threading
import time
from collections import Counter, OrderedDict
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..schemas import MAX_K, MAX_PAGE_LIMIT, MAX_QUERY_BATCH, MAX_STORE_BATCH, Q_HISTOGRAM_BINS
from .batch import EntryBatch, float_matrix
from .errors import InvalidInput, NotFound
from .index import SearchResult, VectorIndex
from .rwlock import RWLock
from .store import BufferRow, EntryRow, SqliteStore, from_blob, split_blobs, to_blob

IDEMPOTENCY_KEEP = 10_000  # remembered store answers per buffer


@dataclass(slots=True)
class RelabelRecord:
    old_q: float
    new_q: float
    who: str
    at: float
    reason: str


@dataclass(slots=True)
class EntryRecord:
    """What an entry carries besides the searchable key, action and q (those live in the index)."""

    advantage: float | None
    source: str
    agent_id: str | None
    episode_id: str | None
    step: int | None
    state: np.ndarray | None
    meta: str | None
    created_at: float
    history: list[RelabelRecord] = field(default_factory=list)


@dataclass(frozen=True)
class StoreOutcome:
    ids: list[int]
    evicted: list[int]
    replayed: bool = False


@dataclass(frozen=True)
class QueryOutcome:
    result: SearchResult
    keys: np.ndarray | None  # (B, k_eff, dim)
    states: np.ndarray | None  # (B, k_eff, state_dim), zeros where an entry has no state


class Buffer:
    def __init__(self, row: BufferRow, store: SqliteStore) -> None:
        self.row = row
        self.store = store
        self.index = VectorIndex(row.dim, row.num_actions, row.capacity)
        self.records: dict[int, EntryRecord] = {}
        self.by_source: Counter[str] = Counter()
        self.by_agent: Counter[str] = Counter()
        self._state_lengths: Counter[int] = Counter()  # entries per stored state length
        self.queries_total = row.queries_total
        self.deleted = False
        self._idempotency: OrderedDict[str, StoreOutcome] = OrderedDict()
        self._rw = RWLock()
        self._write_lock = threading.Lock()
        self._count_lock = threading.Lock()

    # -- loading -------------------------------------------------------------------------------

    def load(self) -> None:
        rows = self.store.load_entries(self.row.name)
        if rows:
            self._apply_insert(rows)
        for entry_id, old_q, new_q, who, at, reason in self.store.load_relabels(self.row.name):
            if entry_id in self.records:
                self.records[entry_id].history.append(RelabelRecord(old_q, new_q, who, at, reason))
        for key, response in self.store.load_idempotency(self.row.name):
            self._idempotency[key] = StoreOutcome(**json.loads(response), replayed=True)

    # -- properties ----------------------------------------------------------------------------

    @property
    def name(self) -> str:
        return self.row.name

    @property
    def state_dim(self) -> int | None:
        if self.row.state_dim is not None:
            return self.row.state_dim
        # Stored states all share one length (store_batch enforces it); counted, not scanned,
        # since every store asks.
        return next(iter(self._state_lengths), None)

    def _check_alive(self) -> None:
        if self.deleted:
            raise NotFound(f"buffer {self.row.name!r} was deleted", field="name")

    # -- store ---------------------------------------------------------------------------------

    def store_batch(self, batch: EntryBatch, idempotency_key: str | None = None) -> StoreOutcome:
        batch.validate(self.row.dim, self.row.num_actions, self.row.state_dim)
        with self._write_lock:
            self._check_alive()
            if idempotency_key is not None and idempotency_key in self._idempotency:
                return self._idempotency[idempotency_key]
            stored_state_dim = self.state_dim
            for i, s in enumerate(batch.states):
                if s is not None and stored_state_dim is not None and s.shape[0] != stored_state_dim:
                    raise InvalidInput(
                        f"state has {s.shape[0]} values, stored states have {stored_state_dim}", f"entries[{i}].state"
                    )
            n = len(batch)
            cap = self.row.capacity
            first = self.row.next_id
            ids = list(range(first, first + n))
            skip = max(0, n - cap)  # a batch larger than the buffer keeps only its newest `cap`
            evict_old = self.index.eviction_plan(n - skip)
            now = time.time()
            # Column-wise conversions, one call each: per-entry numpy calls cost more than SQLite.
            key_blobs = split_blobs(batch.keys)
            actions, q = batch.actions.tolist(), batch.q.tolist()
            # None for NaN (no position): SQLite NULL
            pos = [[None if c != c else c for c in row] for row in batch.positions.tolist()]
            rows: list[EntryRow] = [
                (
                    ids[i], key_blobs[i], actions[i], q[i], batch.advantages[i],
                    batch.sources[i], batch.agent_ids[i], batch.episode_ids[i], batch.steps[i],
                    None if (state := batch.states[i]) is None else to_blob(state), batch.metas[i], now,
                    pos[i][0], pos[i][1],
                )
                for i in range(skip, n)
            ]  # fmt: skip
            outcome = StoreOutcome(ids=ids, evicted=evict_old + ids[:skip])
            counters = replace(
                self.row,
                next_id=first + n,
                inserted_total=self.row.inserted_total + n,
                evicted_total=self.row.evicted_total + len(outcome.evicted),
                queries_total=self.queries_total,
            )
            with self.store.transaction() as conn:
                if evict_old:
                    SqliteStore.delete_entries(conn, self.name, evict_old)
                SqliteStore.insert_entries(conn, self.name, rows)
                SqliteStore.save_counters(conn, counters)
                if idempotency_key is not None:
                    answer = json.dumps({"ids": outcome.ids, "evicted": outcome.evicted})
                    SqliteStore.put_idempotency(conn, self.name, idempotency_key, answer, now)
                    if len(self._idempotency) >= IDEMPOTENCY_KEEP:
                        SqliteStore.prune_idempotency(conn, self.name, IDEMPOTENCY_KEEP - 1)
            # Committed: from here on nothing may fail.
            with self._rw.write():
                if evict_old:
                    self._apply_remove(evict_old)
                self._apply_insert(
                    rows, keys=batch.keys[skip:], states=batch.states[skip:], positions=batch.positions[skip:]
                )
                self.row = counters
            if idempotency_key is not None:
                self._idempotency[idempotency_key] = replace(outcome, replayed=True)
                while len(self._idempotency) > IDEMPOTENCY_KEEP:
                    self._idempotency.popitem(last=False)
            return outcome

    def _apply_insert(
        self,
        rows: list[EntryRow],
        keys: np.ndarray | None = None,
        states: list[np.ndarray | None] | None = None,
        positions: np.ndarray | None = None,
    ) -> None:
        if keys is None:
            keys = np.stack([from_blob(r[1]) for r in rows])
        if positions is None:  # NULL (None) becomes NaN: no position
            positions = np.array([(r[12], r[13]) for r in rows], np.float64)
        ids = np.fromiter((r[0] for r in rows), np.int64, len(rows))
        actions = np.fromiter((r[2] for r in rows), np.int64, len(rows))
        q = np.fromiter((r[3] for r in rows), np.float32, len(rows))
        self.index.add(ids, keys, actions, q, positions)
        for i, r in enumerate(rows):
            state = states[i] if states is not None else (None if r[9] is None else from_blob(r[9]))
            self.records[r[0]] = EntryRecord(
                advantage=r[4], source=r[5], agent_id=r[6], episode_id=r[7], step=r[8],
                state=state, meta=r[10], created_at=r[11],
            )  # fmt: skip
            self.by_source[r[5]] += 1
            if state is not None:
                self._state_lengths[int(state.shape[0])] += 1
            if r[6] is not None:
                self.by_agent[r[6]] += 1

    def _apply_remove(self, ids: list[int]) -> None:
        self.index.remove(ids)
        for entry_id in ids:
            record = self.records.pop(entry_id)
            _decrement(self.by_source, record.source)
            if record.state is not None:
                _decrement(self._state_lengths, int(record.state.shape[0]))
            if record.agent_id is not None:
                _decrement(self.by_agent, record.agent_id)

    # -- query ---------------------------------------------------------------------------------

    def query(
        self,
        queries: Any,
        k: int = 5,
        tau: float = 1.0,
        include_keys: bool = False,
        include_states: bool = False,
        near_positions: Any = None,
        near_radius: Any = None,
    ) -> QueryOutcome:
        """Top-k per query row; with `near_positions` ((B, 2)) and `near_radius`, each row only
        among the entries whose position lies within the radius of its own."""
        q = _query_matrix(queries, self.row.dim)
        if not (isinstance(k, (int, np.integer)) and 1 <= k <= MAX_K):
            raise InvalidInput(f"k must be an integer in [1, {MAX_K}], got {k!r}", field="k")
        if not (np.isfinite(tau) and tau > 0):
            raise InvalidInput(f"tau must be a positive finite number, got {tau!r}", field="tau")
        near = None
        if near_positions is not None or near_radius is not None:
            near = _near_filter(near_positions, near_radius, q.shape[0])
        with self._rw.read():
            self._check_alive()
            result = self.index.search(q, int(k), float(tau), near)
            keys = self.index.keys[result.slots] if include_keys else None
            if keys is not None and result.found is not None:
                keys[result.ids < 0] = 0.0  # padding gathered slot 0
            states = self._gather_states(result.ids) if include_states else None
        with self._count_lock:
            self.queries_total += q.shape[0]
        return QueryOutcome(result, keys, states)

    def _gather_states(self, ids: np.ndarray) -> np.ndarray | None:
        state_dim = self.state_dim
        if state_dim is None:
            return None
        out = np.zeros((*ids.shape, state_dim), np.float32)
        for pos, entry_id in np.ndenumerate(ids):
            if entry_id < 0:  # padding of a row that found fewer
                continue
            state = self.records[int(entry_id)].state
            if state is not None:
                out[pos] = state
        return out

    # -- curation ------------------------------------------------------------------------------

    def entry(self, entry_id: int) -> dict[str, Any]:
        with self._rw.read():
            self._check_alive()
            if entry_id not in self.records:
                raise NotFound(f"no entry {entry_id} in buffer {self.name!r}", field="id")
            return self._entry_dict(entry_id)

    def _entry_dict(self, entry_id: int) -> dict[str, Any]:
        record = self.records[entry_id]
        slot = self.index.slot(entry_id)
        return {
            "id": entry_id,
            "key": self.index.keys[slot].copy(),
            "action": int(self.index.actions[slot]),
            "q": float(self.index.q[slot]),
            "advantage": record.advantage,
            "source": record.source,
            "agent_id": record.agent_id,
            "episode_id": record.episode_id,
            "step": record.step,
            "state": None if record.state is None else record.state.copy(),
            "position": self.index.position(slot),
            "meta": None if record.meta is None else json.loads(record.meta),
            "created_at": record.created_at,
            "history": [
                {"old_q": h.old_q, "new_q": h.new_q, "who": h.who, "at": h.at, "reason": h.reason}
                for h in record.history
            ],
        }

    def list_entries(
        self,
        after: int | None = None,
        limit: int = 100,
        source: str | None = None,
        agent_id: str | None = None,
        episode_id: str | None = None,
        q_min: float | None = None,
        q_max: float | None = None,
    ) -> tuple[list[dict[str, Any]], int | None]:
        if not 1 <= limit <= MAX_PAGE_LIMIT:
            raise InvalidInput(f"limit must be in [1, {MAX_PAGE_LIMIT}], got {limit}", field="limit")
        for name, bound in (("q_min", q_min), ("q_max", q_max)):
            if bound is not None and not np.isfinite(bound):
                raise InvalidInput(f"{name} must be finite", field=name)
        out: list[dict[str, Any]] = []
        next_cursor = None
        with self._rw.read():
            self._check_alive()
            for entry_id in self.index.ids_in_order():
                if after is not None and entry_id <= after:
                    continue
                record = self.records[entry_id]
                if source is not None and record.source != source:
                    continue
                if agent_id is not None and record.agent_id != agent_id:
                    continue
                if episode_id is not None and record.episode_id != episode_id:
                    continue
                q = float(self.index.q[self.index.slot(entry_id)])
                if (q_min is not None and q < q_min) or (q_max is not None and q > q_max):
                    continue
                if len(out) == limit:
                    next_cursor = out[-1]["id"]
                    break
                out.append(self._entry_dict(entry_id))
        return out, next_cursor

    def relabel(self, entry_id: int, q: float, reason: str = "", who: str = "anonymous") -> dict[str, Any]:
        if not (np.isfinite(q) and -1.0 <= q <= 1.0):
            raise InvalidInput(f"q {q!r} is outside [-1, 1]", field="q")
        with self._write_lock:
            self._check_alive()
            if entry_id not in self.records:
                raise NotFound(f"no entry {entry_id} in buffer {self.name!r}", field="id")
            old_q = float(self.index.q[self.index.slot(entry_id)])
            at = time.time()
            counters = replace(self.row, relabeled_total=self.row.relabeled_total + 1, queries_total=self.queries_total)
            with self.store.transaction() as conn:
                SqliteStore.relabel(conn, self.name, entry_id, old_q, float(q), who, at, reason)
                SqliteStore.save_counters(conn, counters)
            with self._rw.write():
                self.index.set_q(entry_id, float(q))
                self.records[entry_id].history.append(RelabelRecord(old_q, float(q), who, at, reason))
                self.row = counters
                return self._entry_dict(entry_id)

    def delete_entry(self, entry_id: int) -> None:
        with self._write_lock:
            self._check_alive()
            if entry_id not in self.records:
                raise NotFound(f"no entry {entry_id} in buffer {self.name!r}", field="id")
            with self.store.transaction() as conn:
                SqliteStore.delete_entries(conn, self.name, [entry_id])
            with self._rw.write():
                self._apply_remove([entry_id])

    def rekey(self, ids: list[int], keys: Any) -> int:
        """Replace the keys of `ids` atomically (all or none)."""
        if not ids:
            raise InvalidInput("rekey needs at least one id", field="ids")
        if len(ids) > MAX_STORE_BATCH:
            raise InvalidInput(f"{len(ids)} ids in one rekey; the limit is {MAX_STORE_BATCH}", field="ids")
        if len(set(ids)) != len(ids):
            raise InvalidInput("ids must be unique", field="ids")
        matrix = _query_matrix(keys, self.row.dim, field="keys")
        if matrix.shape[0] != len(ids):
            raise InvalidInput(f"{matrix.shape[0]} keys for {len(ids)} ids", field="keys")
        with self._write_lock:
            self._check_alive()
            missing = [i for i in ids if i not in self.records]
            if missing:
                raise NotFound(f"no entries {missing[:10]} in buffer {self.name!r}; nothing was re-keyed", "ids")
            with self.store.transaction() as conn:
                SqliteStore.update_keys(conn, self.name, ids, matrix)
            with self._rw.write():
                self.index.set_keys(self.index.slots_of(ids), matrix)
        return len(ids)

    # -- stats ---------------------------------------------------------------------------------

    def stats(self) -> dict[str, Any]:
        with self._rw.read():
            live = self.index.q[self.index.ids >= 0]
            counts, edges = np.histogram(live.astype(np.float64), bins=Q_HISTOGRAM_BINS, range=(-1.0, 1.0))
            return {
                "name": self.row.name,
                "dim": self.row.dim,
                "num_actions": self.row.num_actions,
                "capacity": self.row.capacity,
                "state_dim": self.row.state_dim,
                "size": self.index.size,
                "inserted_total": self.row.inserted_total,
                "evicted_total": self.row.evicted_total,
                "relabeled_total": self.row.relabeled_total,
                "queries_total": self.queries_total,
                "oldest_id": self.index.oldest(),
                "newest_id": self.index.newest(),
                "q_histogram": {"edges": [round(float(e), 6) for e in edges], "counts": counts.tolist()},
                "by_source": dict(self.by_source),
                "by_agent": dict(self.by_agent),
            }

    def flush_counters(self) -> None:
        """Persist queries_total (kept in memory on the hot path)."""
        with self._write_lock:
            if self.deleted or self.queries_total == self.row.queries_total:
                return
            counters = replace(self.row, queries_total=self.queries_total)
            with self.store.transaction() as conn:
                SqliteStore.save_counters(conn, counters)
            self.row = counters


def _decrement(counter: Counter[Any], key: Any) -> None:
    counter[key] -= 1
    if counter[key] <= 0:
        del counter[key]


def _near_filter(positions: Any, radius: Any, rows: int) -> tuple[np.ndarray, float]:
    """A `near` filter checked against a batch of `rows` queries: ((rows, 2) float64, radius)."""
    if positions is None:
        raise InvalidInput("a near filter needs positions, one [x, y] per query", field="near.positions")
    if radius is None:
        raise InvalidInput("a near filter needs a radius", field="near.radius")
    if isinstance(radius, (bool, np.bool_)) or not isinstance(radius, (int, float, np.integer, np.floating)):
        raise InvalidInput(f"radius must be a number, got {type(radius).__name__}", field="near.radius")
    if not (np.isfinite(radius) and radius > 0):
        raise InvalidInput(f"radius must be a positive finite number of metres, got {radius!r}", field="near.radius")
    try:
        array = np.asarray(positions, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"expected (B, 2) numbers ({exc})", field="near.positions") from None
    if array.ndim == 1 and array.shape == (2,):
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != 2:
        raise InvalidInput(f"expected one [x, y] per query, shape (B, 2), got shape {array.shape}",
                           field="near.positions")  # fmt: skip
    if array.shape[0] != rows:
        raise InvalidInput(f"{array.shape[0]} positions for {rows} queries; give one per query", "near.positions")
    if not np.isfinite(array).all():
        raise InvalidInput("contains NaN or infinite values", field="near.positions")
    return np.ascontiguousarray(array), float(radius)


def _query_matrix(value: Any, dim: int, field: str = "queries") -> np.ndarray:
    array = float_matrix(value, field)
    if array.shape[0] == 0:
        raise InvalidInput(f"expected a non-empty list of vectors, got shape {array.shape}", field=field)
    if array.shape[0] > MAX_QUERY_BATCH and field == "queries":
        raise InvalidInput(f"{array.shape[0]} queries in one batch; the limit is {MAX_QUERY_BATCH}", field=field)
    if array.shape[1] != dim:
        raise InvalidInput(f"vectors have {array.shape[1]} values, the buffer's dim is {dim}", field=field)
    if not np.isfinite(array).all():
        raise InvalidInput("contains NaN or infinite values", field=field)
    return array
