"""The memory engine: all buffers of one data directory, behind a small domain API.

The HTTP layer (``scorecard.service.api``) and the embedded client backend both drive this
class; neither knows about the other.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from ..schemas import BufferConfig
from . import snapshot, topk
from .blas import limit_blas_threads
from .buffer import Buffer
from .errors import Conflict, InvalidInput, NotFound
from .store import BufferRow, Durability, SqliteStore, to_blob


class MemoryEngine:
    """Opens (or creates) the store under `data_dir`, or a purely in-memory one when None."""

    def __init__(
        self,
        data_dir: str | Path | None = None,
        durability: Durability = "full",
        blas_threads: int | None = 1,
        load: bool = True,
    ) -> None:
        """Open (and lock) the store at once; rebuild the indexes now, or later with `load()`."""
        if blas_threads is not None:
            limit_blas_threads(blas_threads)
        topk.warm_up()  # compile the search kernel now, not in the first request
        self.data_dir = None if data_dir is None else Path(data_dir)
        self.store = SqliteStore(self.data_dir, durability)
        self._buffers: dict[str, Buffer] = {}
        self._lock = threading.Lock()
        self.ready = False
        if load:
            self.load()

    def load(self) -> None:
        """Read every buffer into memory; the engine serves nothing until this is done."""
        buffers = {}
        for row in self.store.load_buffers():
            buffer = Buffer(row, self.store)
            buffer.load()
            buffers[row.name] = buffer
        with self._lock:
            self._buffers = buffers
        self.ready = True

    # -- buffers -------------------------------------------------------------------------------

    def create_buffer(self, config: BufferConfig) -> tuple[Buffer, bool]:
        """Create `config.name`; idempotent for an identical config, Conflict otherwise."""
        with self._lock:
            existing = self._buffers.get(config.name)
            if existing is not None:
                current = _config_of(existing.row)
                if current != config:
                    raise Conflict(
                        f"buffer {config.name!r} exists with a different config: "
                        f"{current.model_dump()} (asked {config.model_dump()})",
                        field="name",
                    )
                return existing, False
            row = BufferRow(
                name=config.name, dim=config.dim, num_actions=config.num_actions, capacity=config.capacity,
                state_dim=config.state_dim, created_at=time.time(), next_id=1, inserted_total=0,
                evicted_total=0, relabeled_total=0, queries_total=0,
            )  # fmt: skip
            with self.store.transaction() as conn:
                SqliteStore.insert_buffer(conn, row)
            buffer = Buffer(row, self.store)
            self._buffers[config.name] = buffer
            return buffer, True

    def buffer(self, name: str) -> Buffer:
        buffer = self._buffers.get(name)
        if buffer is None:
            raise NotFound(f"no buffer named {name!r}", field="name")
        return buffer

    def buffers(self) -> list[Buffer]:
        with self._lock:
            return sorted(self._buffers.values(), key=lambda b: b.name)

    def delete_buffer(self, name: str) -> None:
        with self._lock:
            buffer = self.buffer(name)
            with buffer._write_lock:
                with self.store.transaction() as conn:
                    SqliteStore.delete_buffer(conn, name)
                buffer.deleted = True
                del self._buffers[name]

    # -- snapshots -----------------------------------------------------------------------------

    def export_buffer(self, name: str) -> bytes:
        buffer = self.buffer(name)
        with buffer._write_lock:  # a consistent cut: no writer runs while we copy
            return snapshot.dump(buffer)

    def import_buffer(self, data: bytes, name: str | None = None, replace: bool = False) -> Buffer:
        """Load a snapshot as buffer `name` (default: the name it was exported under)."""
        snap = snapshot.load(data)
        config = snap.config if name is None else snap.config.model_copy(update={"name": name})
        try:
            config = BufferConfig.model_validate(config.model_dump())
        except ValueError as exc:
            raise InvalidInput(f"invalid buffer name {name!r}: {exc}", field="name") from None
        with self._lock:
            old = self._buffers.get(config.name)
            if old is not None and not replace:
                raise Conflict(f"buffer {config.name!r} exists; import with replace=true to overwrite", "name")
            row = BufferRow(
                name=config.name, dim=config.dim, num_actions=config.num_actions, capacity=config.capacity,
                state_dim=config.state_dim, created_at=snap.created_at, next_id=snap.next_id,
                inserted_total=snap.inserted_total, evicted_total=snap.evicted_total,
                relabeled_total=snap.relabeled_total, queries_total=snap.queries_total,
            )  # fmt: skip
            positions = [[None if c != c else c for c in p] for p in snap.positions.tolist()]  # NaN: NULL
            rows = [
                (
                    int(snap.ids[i]), to_blob(snap.keys[i]), int(snap.actions[i]), float(snap.q[i]),
                    snap.advantages[i], snap.sources[i], snap.agent_ids[i], snap.episode_ids[i], snap.steps[i],
                    None if (state := snap.states[i]) is None else to_blob(state), snap.metas[i],
                    float(snap.created_ats[i]), *positions[i],
                )
                for i in range(len(snap.ids))
            ]  # fmt: skip
            if old is not None:
                old._write_lock.acquire()
            try:
                with self.store.transaction() as conn:
                    if old is not None:
                        SqliteStore.delete_buffer(conn, config.name)
                    SqliteStore.insert_buffer(conn, row)
                    SqliteStore.insert_entries(conn, config.name, rows)
                    for rel in snap.relabels:
                        SqliteStore.relabel(conn, config.name, *rel)
                    # relabel() also rewrote q to each change in turn; restore the exported labels
                    conn.executemany(
                        "UPDATE entries SET q=? WHERE buffer=? AND id=?",
                        [(float(snap.q[i]), config.name, int(snap.ids[i])) for i in range(len(snap.ids))],
                    )
                if old is not None:
                    old.deleted = True
            finally:
                if old is not None:
                    old._write_lock.release()
            buffer = Buffer(row, self.store)
            buffer.load()
            self._buffers[config.name] = buffer
            return buffer

    # -- lifecycle -----------------------------------------------------------------------------

    def flush(self) -> None:
        for buffer in self.buffers():
            buffer.flush_counters()

    def close(self) -> None:
        self.flush()
        self.store.close()
        self.ready = False

    def __enter__(self) -> MemoryEngine:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _config_of(row: BufferRow) -> BufferConfig:
    return BufferConfig(
        name=row.name, dim=row.dim, num_actions=row.num_actions, capacity=row.capacity, state_dim=row.state_dim
    )
