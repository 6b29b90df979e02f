"""SQLite persistence of buffers, entries, relabel history and idempotency records.

SQLite is the durable log; reads are served from memory (see ``buffer``), so this module only
writes during normal operation and reads everything once at start. WAL mode with
``synchronous=FULL`` makes every committed transaction survive a kill -9 (and a power cut);
``NORMAL`` survives a process crash but not a power cut, and is faster.
"""

from __future__ import annotations

import fcntl
import os
import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Literal

import numpy as np

SCHEMA_VERSION = 2  # 2: entries.pos_x, pos_y (a version-1 file is migrated on open)
DB_FILENAME = "scorecard.db"
LOCK_FILENAME = "scorecard.lock"
Durability = Literal["full", "normal", "off"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS buffers (
    name TEXT PRIMARY KEY,
    dim INTEGER NOT NULL,
    num_actions INTEGER NOT NULL,
    capacity INTEGER NOT NULL,
    state_dim INTEGER,
    created_at REAL NOT NULL,
    next_id INTEGER NOT NULL,
    inserted_total INTEGER NOT NULL DEFAULT 0,
    evicted_total INTEGER NOT NULL DEFAULT 0,
    relabeled_total INTEGER NOT NULL DEFAULT 0,
    queries_total INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE IF NOT EXISTS entries (
    buffer TEXT NOT NULL,
    id INTEGER NOT NULL,
    key BLOB NOT NULL,
    action INTEGER NOT NULL,
    q REAL NOT NULL,
    advantage REAL,
    source TEXT NOT NULL,
    agent_id TEXT,
    episode_id TEXT,
    step INTEGER,
    state BLOB,
    meta TEXT,
    created_at REAL NOT NULL,
    pos_x REAL,
    pos_y REAL,
    PRIMARY KEY (buffer, id)
);
CREATE TABLE IF NOT EXISTS relabels (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    buffer TEXT NOT NULL,
    entry_id INTEGER NOT NULL,
    old_q REAL NOT NULL,
    new_q REAL NOT NULL,
    who TEXT NOT NULL,
    at REAL NOT NULL,
    reason TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS relabels_by_entry ON relabels (buffer, entry_id);
CREATE TABLE IF NOT EXISTS idempotency (
    buffer TEXT NOT NULL,
    key TEXT NOT NULL,
    response TEXT NOT NULL,
    at REAL NOT NULL,
    PRIMARY KEY (buffer, key)
);
"""


class StoreLockedError(RuntimeError):
    """Another process has this data directory open."""


def _lock_directory(directory: Path) -> IO[str]:
    """One process per data directory: two in-memory indexes over one file would diverge."""
    handle = open(directory / LOCK_FILENAME, "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        owner = handle.read().strip() or "unknown"
        handle.close()
        raise StoreLockedError(f"data directory {directory} is in use by another process (pid {owner})") from None
    handle.truncate(0)
    handle.write(str(os.getpid()))
    handle.flush()
    return handle


@dataclass
class BufferRow:
    name: str
    dim: int
    num_actions: int
    capacity: int
    state_dim: int | None
    created_at: float
    next_id: int
    inserted_total: int
    evicted_total: int
    relabeled_total: int
    queries_total: int


EntryRow = tuple[Any, ...]  # column order of ENTRY_COLUMNS
ENTRY_COLUMNS = (
    "id", "key", "action", "q", "advantage", "source", "agent_id",
    "episode_id", "step", "state", "meta", "created_at", "pos_x", "pos_y",
)  # fmt: skip
# Columns added after version 1, in order: (schema version, column, SQL type).
_ADDED_COLUMNS = ((2, "pos_x", "REAL"), (2, "pos_y", "REAL"))


def to_blob(vector: np.ndarray) -> bytes:
    return np.ascontiguousarray(vector, dtype="<f4").tobytes()


def split_blobs(matrix: np.ndarray) -> list[bytes]:
    """One blob per row of a 2-D array, from a single conversion (what `to_blob` gives per row)."""
    data = np.ascontiguousarray(matrix, dtype="<f4").tobytes()
    step = 4 * matrix.shape[1]
    return [data[i : i + step] for i in range(0, len(data), step)]


def from_blob(blob: bytes) -> np.ndarray:
    return np.frombuffer(blob, dtype="<f4").astype(np.float32)


class SqliteStore:
    """One database file under the data directory (or in memory when `directory` is None)."""

    def __init__(self, directory: Path | None, durability: Durability = "full") -> None:
        self.path = ":memory:" if directory is None else str(Path(directory) / DB_FILENAME)
        self._lock_file = None
        if directory is not None:
            Path(directory).mkdir(parents=True, exist_ok=True)
            self._lock_file = _lock_directory(Path(directory))
        # One connection, serialised by our own lock: writers are serialised anyway, and the
        # server never reads through SQLite after start.
        self._conn = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._lock = threading.RLock()
        self._conn.execute("PRAGMA journal_mode=WAL")
        self._conn.execute(f"PRAGMA synchronous={durability.upper()}")
        self._conn.execute("PRAGMA foreign_keys=OFF")
        self._conn.executescript(_SCHEMA)
        self._check_schema_version()

    def _check_schema_version(self) -> None:
        row = self._conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        if row is None:
            self._conn.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
        elif int(row[0]) > SCHEMA_VERSION or int(row[0]) < 1:
            raise RuntimeError(f"{self.path}: schema version {row[0]}, this build reads 1 to {SCHEMA_VERSION}")
        elif int(row[0]) < SCHEMA_VERSION:
            self._migrate(int(row[0]))

    def _migrate(self, version: int) -> None:
        """Bring an older file up to SCHEMA_VERSION in one transaction: a failure leaves it as it was."""
        with self.transaction() as conn:
            present = {r[1] for r in conn.execute("PRAGMA table_info(entries)")}
            for since, column, sql_type in _ADDED_COLUMNS:
                if since > version and column not in present:
                    conn.execute(f"ALTER TABLE entries ADD COLUMN {column} {sql_type}")
            conn.execute("UPDATE meta SET value=? WHERE key='schema_version'", (str(SCHEMA_VERSION),))

    def close(self) -> None:
        with self._lock:
            self._conn.close()
            if self._lock_file is not None:
                self._lock_file.close()  # releases the flock
                self._lock_file = None

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """BEGIN IMMEDIATE ... COMMIT; any exception rolls the whole batch back."""
        with self._lock:
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                yield self._conn
            except BaseException:
                self._conn.execute("ROLLBACK")
                raise
            self._conn.execute("COMMIT")

    # -- loading -------------------------------------------------------------------------------

    def load_buffers(self) -> list[BufferRow]:
        with self._lock:
            rows = self._conn.execute(
                "SELECT name, dim, num_actions, capacity, state_dim, created_at, next_id, inserted_total,"
                " evicted_total, relabeled_total, queries_total FROM buffers ORDER BY name"
            ).fetchall()
        return [BufferRow(*r) for r in rows]

    def load_entries(self, buffer: str) -> list[EntryRow]:
        with self._lock:
            return self._conn.execute(
                f"SELECT {', '.join(ENTRY_COLUMNS)} FROM entries WHERE buffer=? ORDER BY id", (buffer,)
            ).fetchall()

    def load_relabels(self, buffer: str) -> list[tuple[int, float, float, str, float, str]]:
        with self._lock:
            return self._conn.execute(
                "SELECT entry_id, old_q, new_q, who, at, reason FROM relabels WHERE buffer=? ORDER BY seq",
                (buffer,),
            ).fetchall()

    def load_idempotency(self, buffer: str) -> list[tuple[str, str]]:
        with self._lock:
            return self._conn.execute(
                "SELECT key, response FROM idempotency WHERE buffer=? ORDER BY at", (buffer,)
            ).fetchall()

    # -- writes (inside a transaction) ---------------------------------------------------------

    @staticmethod
    def insert_buffer(conn: sqlite3.Connection, row: BufferRow) -> None:
        conn.execute(
            "INSERT INTO buffers VALUES (?,?,?,?,?,?,?,?,?,?,?)",
            (
                row.name, row.dim, row.num_actions, row.capacity, row.state_dim, row.created_at,
                row.next_id, row.inserted_total, row.evicted_total, row.relabeled_total, row.queries_total,
            ),
        )  # fmt: skip

    @staticmethod
    def delete_buffer(conn: sqlite3.Connection, name: str) -> None:
        for table in ("entries", "relabels", "idempotency"):
            conn.execute(f"DELETE FROM {table} WHERE buffer=?", (name,))
        conn.execute("DELETE FROM buffers WHERE name=?", (name,))

    @staticmethod
    def save_counters(conn: sqlite3.Connection, row: BufferRow) -> None:
        conn.execute(
            "UPDATE buffers SET next_id=?, inserted_total=?, evicted_total=?, relabeled_total=?,"
            " queries_total=? WHERE name=?",
            (row.next_id, row.inserted_total, row.evicted_total, row.relabeled_total, row.queries_total, row.name),
        )

    @staticmethod
    def insert_entries(conn: sqlite3.Connection, buffer: str, rows: list[EntryRow]) -> None:
        conn.executemany(
            f"INSERT INTO entries (buffer, {', '.join(ENTRY_COLUMNS)}) VALUES (?{', ?' * len(ENTRY_COLUMNS)})",
            [(buffer, *r) for r in rows],
        )

    @staticmethod
    def delete_entries(conn: sqlite3.Connection, buffer: str, ids: list[int]) -> None:
        conn.executemany("DELETE FROM entries WHERE buffer=? AND id=?", [(buffer, i) for i in ids])
        conn.executemany("DELETE FROM relabels WHERE buffer=? AND entry_id=?", [(buffer, i) for i in ids])

    @staticmethod
    def relabel(
        conn: sqlite3.Connection,
        buffer: str,
        entry_id: int,
        old_q: float,
        new_q: float,
        who: str,
        at: float,
        reason: str,
    ) -> None:
        conn.execute("UPDATE entries SET q=? WHERE buffer=? AND id=?", (new_q, buffer, entry_id))
        conn.execute(
            "INSERT INTO relabels (buffer, entry_id, old_q, new_q, who, at, reason) VALUES (?,?,?,?,?,?,?)",
            (buffer, entry_id, old_q, new_q, who, at, reason),
        )

    @staticmethod
    def update_keys(conn: sqlite3.Connection, buffer: str, ids: list[int], keys: np.ndarray) -> None:
        conn.executemany(
            "UPDATE entries SET key=? WHERE buffer=? AND id=?",
            [(to_blob(k), buffer, i) for i, k in zip(ids, keys)],
        )

    @staticmethod
    def put_idempotency(conn: sqlite3.Connection, buffer: str, key: str, response: str, at: float) -> None:
        conn.execute("INSERT OR REPLACE INTO idempotency VALUES (?,?,?,?)", (buffer, key, response, at))

    @staticmethod
    def prune_idempotency(conn: sqlite3.Connection, buffer: str, keep: int) -> None:
        conn.execute(
            "DELETE FROM idempotency WHERE buffer=? AND key NOT IN"
            " (SELECT key FROM idempotency WHERE buffer=? ORDER BY at DESC LIMIT ?)",
            (buffer, buffer, keep),
        )
