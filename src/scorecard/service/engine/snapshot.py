"""Buffer snapshots: one self-describing file per buffer (msgpack, arrays as raw float32).

A trained buffer ships beside a checkpoint and is imported at deployment; ids, FIFO order,
labels, relabel history and counters all survive the round trip. Version 2 adds the entries'
positions; a version-1 file (none) still loads.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import msgpack
import numpy as np

from .. import codec
from ..schemas import BufferConfig
from .errors import InvalidInput

if TYPE_CHECKING:
    from .buffer import Buffer

FORMAT = "scorecard-buffer"
VERSION = 2  # written; READS are accepted
READS = (1, 2)


@dataclass
class Snapshot:
    config: BufferConfig
    created_at: float
    next_id: int
    inserted_total: int
    evicted_total: int
    relabeled_total: int
    queries_total: int
    ids: np.ndarray
    keys: np.ndarray
    actions: np.ndarray
    q: np.ndarray
    created_ats: np.ndarray
    advantages: list[float | None]
    sources: list[str]
    agent_ids: list[str | None]
    episode_ids: list[str | None]
    steps: list[int | None]
    states: list[np.ndarray | None]
    metas: list[str | None]
    positions: np.ndarray  # (n, 2) float64, NaN for none
    relabels: list[tuple[int, float, float, str, float, str]]


def dump(buffer: Buffer) -> bytes:
    """Serialise `buffer` (caller holds its write lock, so the cut is consistent)."""
    ids = buffer.index.ids_in_order()
    slots = buffer.index.slots_of(ids)
    records = [buffer.records[i] for i in ids]
    row = buffer.row
    doc: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "config": {
            "name": row.name, "dim": row.dim, "num_actions": row.num_actions,
            "capacity": row.capacity, "state_dim": row.state_dim,
        },
        "counters": {
            "created_at": row.created_at, "next_id": row.next_id, "inserted_total": row.inserted_total,
            "evicted_total": row.evicted_total, "relabeled_total": row.relabeled_total,
            "queries_total": buffer.queries_total,
        },
        "entries": {
            "id": np.asarray(ids, np.int64),
            "key": buffer.index.keys[slots],
            "action": buffer.index.actions[slots],
            "q": buffer.index.q[slots],
            "created_at": [r.created_at for r in records],
            "advantage": [r.advantage for r in records],
            "source": [r.source for r in records],
            "agent_id": [r.agent_id for r in records],
            "episode_id": [r.episode_id for r in records],
            "step": [r.step for r in records],
            "state": [r.state for r in records],
            "meta": [r.meta for r in records],
            # Plain floats, not an array: the codec's arrays are float32.
            "position": [buffer.index.position(int(s)) for s in slots],
        },
        "relabels": [
            [entry_id, h.old_q, h.new_q, h.who, h.at, h.reason]
            for entry_id, r in zip(ids, records)
            for h in r.history
        ],
    }  # fmt: skip
    return codec.packb(doc)


def peek_name(data: bytes) -> str:
    """The name a snapshot was exported under, read without decoding its entries (a shard proxy
    routes an import by it before the body is read in full)."""
    unpacker = msgpack.Unpacker(io.BytesIO(data), raw=False)
    try:
        for _ in range(unpacker.read_map_header()):
            if unpacker.unpack() == "config":
                name = unpacker.unpack().get("name")
                if isinstance(name, str):
                    return name
                break
            unpacker.skip()
    except (msgpack.UnpackException, ValueError, AttributeError) as exc:
        raise InvalidInput(f"not a buffer snapshot: {exc}", field="file") from None
    raise InvalidInput("not a buffer snapshot (no config name)", field="file")


def load(data: bytes) -> Snapshot:
    try:
        doc = codec.unpackb(data)
    except codec.DecodeError as exc:
        raise InvalidInput(f"not a buffer snapshot: {exc}", field="file") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InvalidInput("not a buffer snapshot (missing format marker)", field="file")
    if doc.get("version") not in READS or isinstance(doc.get("version"), bool):
        raise InvalidInput(f"snapshot version {doc.get('version')!r}; this build reads {' and '.join(map(str, READS))}",
                           "file")  # fmt: skip
    try:
        config = BufferConfig.model_validate(doc["config"])
        counters = doc["counters"]
        e = doc["entries"]
        n = len(e["id"])
        ids = np.asarray(e["id"], np.int64).reshape(n)
        keys = np.asarray(e["key"], np.float32).reshape(n, config.dim)
        snap = Snapshot(
            config=config,
            created_at=float(counters["created_at"]),
            next_id=int(counters["next_id"]),
            inserted_total=int(counters["inserted_total"]),
            evicted_total=int(counters["evicted_total"]),
            relabeled_total=int(counters["relabeled_total"]),
            queries_total=int(counters["queries_total"]),
            ids=ids,
            keys=keys,
            actions=np.asarray(e["action"], np.int64).reshape(n),
            q=np.asarray(e["q"], np.float32).reshape(n),
            created_ats=np.asarray(e["created_at"], np.float64).reshape(n),
            advantages=list(e["advantage"]),
            sources=list(e["source"]),
            agent_ids=list(e["agent_id"]),
            episode_ids=list(e["episode_id"]),
            steps=list(e["step"]),
            states=[None if s is None else np.asarray(s, np.float32) for s in e["state"]],
            metas=list(e["meta"]),
            positions=_positions(e.get("position"), n),
            relabels=[tuple(r) for r in doc["relabels"]],
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidInput(f"corrupt buffer snapshot: {exc!r}", field="file") from None
    columns = (snap.advantages, snap.sources, snap.agent_ids, snap.episode_ids, snap.steps, snap.states, snap.metas)
    if any(len(c) != n for c in columns):
        raise InvalidInput("corrupt buffer snapshot: columns differ in length", field="file")
    if n > config.capacity or (n > 1 and np.any(np.diff(ids) <= 0)) or (n and ids[-1] >= snap.next_id):
        raise InvalidInput("corrupt buffer snapshot: ids not increasing or over capacity", field="file")
    if not np.isfinite(keys).all() or np.any((snap.actions < 0) | (snap.actions >= config.num_actions)):
        raise InvalidInput("corrupt buffer snapshot: keys or actions out of range", field="file")
    if np.any(~np.isfinite(snap.q) | (np.abs(snap.q) > 1.0)):
        raise InvalidInput("corrupt buffer snapshot: q outside [-1, 1]", field="file")
    if np.isinf(snap.positions).any() or (np.isnan(snap.positions[:, 0]) != np.isnan(snap.positions[:, 1])).any():
        raise InvalidInput("corrupt buffer snapshot: positions not finite", field="file")
    return snap


def _positions(column: Any, n: int) -> np.ndarray:
    """(n, 2) float64 from one [x, y] or None per entry; a version-1 snapshot has no column."""
    out = np.full((n, 2), np.nan)
    if column is None:
        return out
    if len(column) != n:
        raise ValueError("position column differs in length")
    for i, p in enumerate(column):
        if p is not None:
            out[i] = np.asarray(p, np.float64).reshape(2)
    return out
