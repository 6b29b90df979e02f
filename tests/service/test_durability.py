"""Many clients at once, and kill -9 of the server: acknowledged work is never lost or torn."""

from __future__ import annotations

import threading
import time

import numpy as np

from scorecard.client import APIConnectionError, APIStatusError, MemoryClient

DIM, ACTIONS, BATCH = 16, 29, 8


def test_concurrent_stores_and_queries(server) -> None:
    with MemoryClient(server.url) as admin:
        admin.create_buffer("fleet", dim=DIM, num_actions=ACTIONS, capacity=BATCH * 40)  # FIFO evicts whole batches
    acked: list[int] = []
    torn: list[int] = []
    errors: list[BaseException] = []
    lock = threading.Lock()
    stop = threading.Event()

    def writer(agent: int) -> None:
        rng = np.random.default_rng(agent)
        try:
            with MemoryClient(server.url) as mem:
                for _ in range(15):
                    out = mem.store("fleet", rng.normal(size=(BATCH, DIM)), rng.integers(0, ACTIONS, BATCH),
                                    rng.uniform(-1, 1, BATCH), agent_ids=f"robot-{agent}")  # fmt: skip
                    with lock:
                        acked.extend(out.ids)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    def reader() -> None:
        rng = np.random.default_rng(99)
        try:
            with MemoryClient(server.url) as mem:
                while not stop.is_set():
                    mem.query("fleet", rng.normal(size=(4, DIM)), k=5)
                    size = mem.get_buffer("fleet").size
                    if size % BATCH:
                        torn.append(size)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    writers = [threading.Thread(target=writer, args=(i,)) for i in range(6)]
    readers = [threading.Thread(target=reader) for _ in range(2)]
    for t in writers + readers:
        t.start()
    for t in writers:
        t.join(120)
    stop.set()
    for t in readers:
        t.join(30)
    assert not errors, errors
    assert not torn, f"saw a half-applied batch: sizes {torn[:5]}"
    assert sorted(acked) == list(range(1, 6 * 15 * BATCH + 1))  # unique, gap-free ids
    with MemoryClient(server.url) as mem:
        stats = mem.get_buffer("fleet")
        assert stats.inserted_total == len(acked)
        assert stats.size == BATCH * 40 and stats.newest_id == len(acked)
        assert sum(stats.by_agent.values()) == stats.size


def test_kill_minus_nine_keeps_every_acknowledged_write(server_factory, tmp_path) -> None:
    data_dir = tmp_path / "durable"
    server = server_factory(data_dir=data_dir)
    rng = np.random.default_rng(0)
    with MemoryClient(server.url) as mem:
        mem.create_buffer("log", dim=DIM, num_actions=ACTIONS, capacity=1_000_000)
        mem.store("log", rng.normal(size=(50, DIM)), rng.integers(0, ACTIONS, 50), rng.uniform(-1, 1, 50))
        mem.relabel("log", 7, -1.0, reason="human collision")

    acked: list[int] = []
    lock = threading.Lock()
    failures: list[BaseException] = []

    def writer(seed: int) -> None:
        local = np.random.default_rng(seed)
        with MemoryClient(server.url, max_retries=0, timeout=5) as mem:
            while True:
                try:
                    out = mem.store("log", local.normal(size=(BATCH, DIM)), local.integers(0, ACTIONS, BATCH),
                                    local.uniform(-1, 1, BATCH))  # fmt: skip
                except (APIConnectionError, APIStatusError):
                    return  # the server is gone
                except BaseException as exc:  # noqa: BLE001
                    failures.append(exc)
                    return
                with lock:
                    acked.extend(out.ids)

    threads = [threading.Thread(target=writer, args=(s,)) for s in range(4)]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 20
    while len(acked) < 400 and time.monotonic() < deadline:
        time.sleep(0.02)
    server.kill()  # SIGKILL mid-load
    for t in threads:
        t.join(30)
    assert not failures, failures
    assert len(acked) >= 400, "the load did not get going"

    server.start()
    with MemoryClient(server.url) as mem:
        stats = mem.get_buffer("log")
        present = {e.id for e in mem.iter_entries("log", page_size=1000)}
        missing = sorted(set(acked) - present)
        assert not missing, f"{len(missing)} acknowledged entries lost, e.g. {missing[:5]}"
        assert stats.newest_id is not None and stats.newest_id >= max(acked)
        assert sorted(present) == list(range(1, len(present) + 1))  # FIFO order intact, no holes
        assert mem.get_entry("log", 7).q == -1.0 and mem.get_entry("log", 7).history[0].reason == "human collision"


def test_restart_replays_identical_answers(server_factory, tmp_path) -> None:
    server = server_factory(data_dir=tmp_path / "same")
    rng = np.random.default_rng(1)
    keys = rng.normal(size=(300, DIM))
    with MemoryClient(server.url) as mem:
        mem.create_buffer("b", dim=DIM, num_actions=ACTIONS, capacity=200)
        for chunk in np.array_split(np.arange(300), 6):
            mem.store("b", keys[chunk], chunk % ACTIONS, np.tanh(keys[chunk, 0]))
        mem.delete_entry("b", 150)
        probe = rng.normal(size=(32, DIM))
        before = mem.query("b", probe, k=5, include_keys=True)
        stats_before = mem.get_buffer("b")
    server.kill()
    server.start()
    with MemoryClient(server.url) as mem:
        after = mem.query("b", probe, k=5, include_keys=True)
        stats_after = mem.get_buffer("b")
    assert after.ids.tolist() == before.ids.tolist()
    np.testing.assert_allclose(after.weights, before.weights, atol=1e-7)
    np.testing.assert_allclose(after.keys, before.keys)
    assert (stats_after.size, stats_after.oldest_id, stats_after.newest_id, stats_after.evicted_total) == (
        stats_before.size,
        stats_before.oldest_id,
        stats_before.newest_id,
        stats_before.evicted_total,
    )


def test_second_server_on_the_same_data_dir_exits(server, tmp_path) -> None:
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "scorecard.cli.main", "serve", "--port", "0", "--data-dir", str(server.data_dir),
         "--log-level", "warning"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 1
    assert "in use by another process" in out.stderr
    with MemoryClient(server.url) as mem:  # the first one is unaffected
        assert mem.ready()["status"] == "ready"
