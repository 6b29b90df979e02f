"""The engine with its SQLite store on real files: durability, atomicity, snapshots, locking."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scorecard.service.engine import Conflict, EntryBatch, InvalidInput, MemoryEngine, NotFound
from scorecard.service.engine.store import StoreLockedError
from scorecard.service.schemas import BufferConfig

DIM, ACTIONS = 8, 29


def batch(n: int, seed: int = 0, **kwargs) -> EntryBatch:
    rng = np.random.default_rng(seed)
    return EntryBatch.from_columns(
        rng.normal(size=(n, DIM)), rng.integers(0, ACTIONS, n), rng.uniform(-1, 1, n), **kwargs
    )


@pytest.fixture
def engine(tmp_path: Path):
    e = MemoryEngine(tmp_path / "store")
    yield e
    if e.ready:
        e.close()


def make(engine: MemoryEngine, name: str = "m", capacity: int = 16, **kw):
    buffer, created = engine.create_buffer(
        BufferConfig(name=name, dim=DIM, num_actions=ACTIONS, capacity=capacity, **kw)
    )
    return buffer


def test_create_is_idempotent_and_conflicts_on_other_config(engine: MemoryEngine) -> None:
    make(engine)
    _, created = engine.create_buffer(BufferConfig(name="m", dim=DIM, num_actions=ACTIONS, capacity=16))
    assert not created
    with pytest.raises(Conflict, match="different config"):
        engine.create_buffer(BufferConfig(name="m", dim=DIM, num_actions=ACTIONS, capacity=32))


def test_fifo_ids_and_evictions(engine: MemoryEngine) -> None:
    buffer = make(engine, capacity=5)
    assert buffer.store_batch(batch(3)).ids == [1, 2, 3]
    out = buffer.store_batch(batch(4, seed=1))
    assert out.ids == [4, 5, 6, 7] and out.evicted == [1, 2]
    assert buffer.index.ids_in_order() == [3, 4, 5, 6, 7]
    stats = buffer.stats()
    assert (stats["inserted_total"], stats["evicted_total"], stats["size"]) == (7, 2, 5)
    assert (stats["oldest_id"], stats["newest_id"]) == (3, 7)


def test_batch_larger_than_capacity_keeps_its_newest(engine: MemoryEngine) -> None:
    buffer = make(engine, capacity=4)
    buffer.store_batch(batch(2))
    out = buffer.store_batch(batch(6, seed=2))
    assert out.ids == [3, 4, 5, 6, 7, 8]
    assert sorted(out.evicted) == [1, 2, 3, 4]
    assert buffer.index.ids_in_order() == [5, 6, 7, 8]


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda c: c["keys"].__setitem__((3, 0), np.nan), "entries[3].key"),
        (lambda c: c["actions"].__setitem__(2, ACTIONS), "entries[2].action"),
        (lambda c: c["q"].__setitem__(1, 1.5), "entries[1].q"),
    ],
)
def test_one_bad_entry_rejects_the_whole_batch(engine: MemoryEngine, tmp_path: Path, change, field: str) -> None:
    buffer = make(engine)
    buffer.store_batch(batch(2))
    rng = np.random.default_rng(5)
    cols = {"keys": rng.normal(size=(5, DIM)), "actions": rng.integers(0, ACTIONS, 5), "q": rng.uniform(-1, 1, 5)}
    change(cols)
    with pytest.raises(InvalidInput) as err:
        buffer.store_batch(EntryBatch.from_columns(**cols))
    assert err.value.field == field
    assert buffer.stats()["size"] == 2 and buffer.row.next_id == 3
    engine.close()
    assert MemoryEngine(tmp_path / "store").buffer("m").stats()["size"] == 2


def test_everything_survives_reopen(engine: MemoryEngine, tmp_path: Path) -> None:
    buffer = make(engine, capacity=6, state_dim=3)
    states = np.arange(12, dtype=np.float32).reshape(4, 3)
    buffer.store_batch(
        batch(4, agent_ids="r1", sources="online", states=states, metas=[{"room": "a"}, None, None, None])
    )
    buffer.store_batch(batch(4, seed=9, agent_ids=["r2", "r2", None, "r3"]), idempotency_key="k1")
    buffer.relabel(3, -1.0, "collided", "alice")
    query = np.random.default_rng(7).normal(size=(3, DIM))
    before = buffer.query(query, k=4)
    stats_before = buffer.stats()
    engine.close()

    reopened = MemoryEngine(tmp_path / "store").buffer("m")
    after = reopened.query(query, k=4)
    assert after.result.ids.tolist() == before.result.ids.tolist()
    np.testing.assert_allclose(after.result.weights, before.result.weights)
    stats_after = reopened.stats()
    for key in ("size", "inserted_total", "evicted_total", "relabeled_total", "oldest_id", "newest_id",
                "by_source", "by_agent", "q_histogram"):  # fmt: skip
        assert stats_after[key] == stats_before[key], key
    entry = reopened.entry(3)
    assert entry["q"] == -1.0 and entry["history"][0]["who"] == "alice"
    assert entry["state"].tolist() == [6.0, 7.0, 8.0]
    assert reopened.index.ids_in_order() == [3, 4, 5, 6, 7, 8]
    # the idempotency record survived too: the retry is answered, not re-applied
    replay = reopened.store_batch(batch(4, seed=9), idempotency_key="k1")
    assert replay.replayed and replay.ids == [5, 6, 7, 8]
    assert reopened.stats()["inserted_total"] == 8


def test_queries_total_is_flushed_on_close(engine: MemoryEngine, tmp_path: Path) -> None:
    buffer = make(engine)
    buffer.store_batch(batch(3))
    buffer.query(np.ones((7, DIM)), k=2)
    engine.close()
    assert MemoryEngine(tmp_path / "store").buffer("m").stats()["queries_total"] == 7


def test_relabel_changes_next_query(engine: MemoryEngine) -> None:
    buffer = make(engine)
    buffer.store_batch(EntryBatch.from_columns(np.eye(DIM)[:3], [0, 1, 2], [0.5, 0.5, 0.5]))
    query = np.eye(DIM)[:1]
    assert buffer.query(query, k=1).result.pooled_q[0] == pytest.approx(0.5)
    buffer.relabel(1, -1.0, "bad outcome", "curator")
    assert buffer.query(query, k=1).result.pooled_q[0] == pytest.approx(-1.0)
    with pytest.raises(InvalidInput):
        buffer.relabel(1, 2.0)
    with pytest.raises(NotFound):
        buffer.relabel(99, 0.0)


def test_rekey_is_all_or_nothing(engine: MemoryEngine) -> None:
    buffer = make(engine)
    buffer.store_batch(batch(3))
    old = buffer.index.keys[:3].copy()
    with pytest.raises(NotFound):
        buffer.rekey([1, 2, 42], np.ones((3, DIM)))
    np.testing.assert_array_equal(buffer.index.keys[:3], old)
    with pytest.raises(InvalidInput):
        buffer.rekey([1, 2], np.full((2, DIM), np.inf))
    assert buffer.rekey([1, 3], np.ones((2, DIM))) == 2
    assert buffer.entry(3)["key"].tolist() == [1.0] * DIM
    hit = buffer.query(np.ones((1, DIM)), k=2).result
    assert sorted(hit.ids[0].tolist()) == [1, 3]


def test_delete_entry_and_buffer(engine: MemoryEngine, tmp_path: Path) -> None:
    buffer = make(engine)
    buffer.store_batch(batch(4))
    buffer.delete_entry(2)
    assert buffer.index.ids_in_order() == [1, 3, 4]
    with pytest.raises(NotFound):
        buffer.entry(2)
    engine.delete_buffer("m")
    with pytest.raises(NotFound):
        engine.buffer("m")
    with pytest.raises(NotFound):
        buffer.store_batch(batch(1))  # a handle held across the delete
    engine.close()
    assert MemoryEngine(tmp_path / "store").buffers() == []


def test_snapshot_round_trip(engine: MemoryEngine) -> None:
    buffer = make(engine, capacity=5)
    buffer.store_batch(batch(7, states=np.ones((7, 4)), agent_ids="r9"))
    buffer.relabel(5, 0.25, "ok", "bob")
    data = engine.export_buffer("m")
    copy = engine.import_buffer(data, name="copy")
    assert copy.index.ids_in_order() == buffer.index.ids_in_order() == [3, 4, 5, 6, 7]
    assert copy.entry(5)["history"][0]["who"] == "bob" and copy.entry(5)["q"] == 0.25
    q = np.random.default_rng(1).normal(size=(2, DIM))
    assert copy.query(q).result.ids.tolist() == buffer.query(q).result.ids.tolist()
    assert copy.store_batch(batch(1)).ids == [8]  # ids continue after the imported ones
    with pytest.raises(Conflict):
        engine.import_buffer(data, name="copy")
    replaced = engine.import_buffer(data, name="copy", replace=True)
    assert replaced.stats()["newest_id"] == 7
    with pytest.raises(InvalidInput):
        engine.import_buffer(b"not a snapshot")
    with pytest.raises(InvalidInput):
        engine.import_buffer(data[: len(data) // 2])


def test_one_process_per_data_dir(engine: MemoryEngine, tmp_path: Path) -> None:
    with pytest.raises(StoreLockedError, match="in use"):
        MemoryEngine(tmp_path / "store")


def test_in_memory_engine() -> None:
    with MemoryEngine(None) as e:
        b, _ = e.create_buffer(BufferConfig(name="x", dim=DIM, num_actions=ACTIONS))
        b.store_batch(batch(3))
        assert b.stats()["size"] == 3


def test_labels_are_validated() -> None:
    with pytest.raises(InvalidInput, match="source"):
        EntryBatch.from_columns(np.ones((1, DIM)), [0], [0.0], sources="has space")
    with pytest.raises(InvalidInput, match="meta"):
        EntryBatch.from_columns(np.ones((1, DIM)), [0], [0.0], metas=[{"big": "x" * 10_000}])
    with pytest.raises(InvalidInput, match="step"):
        EntryBatch.from_columns(np.ones((1, DIM)), [0], [0.0], steps=[-1])


def test_state_length_follows_what_is_stored(engine: MemoryEngine) -> None:
    buffer = make(engine, capacity=2)  # no state_dim: the stored states set the length
    buffer.store_batch(batch(2, states=np.ones((2, 3))))
    with pytest.raises(InvalidInput, match="stored states have 3"):
        buffer.store_batch(batch(1, states=np.ones((1, 4))))
    buffer.store_batch(batch(2))  # state-less entries evict both stateful ones
    assert buffer.state_dim is None
    buffer.store_batch(batch(1, states=np.ones((1, 4))))  # so a new length is accepted
    assert buffer.state_dim == 4
