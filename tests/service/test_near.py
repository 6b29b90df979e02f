"""Retrieval that knows where it is: entry positions and the `near` radius filter of a query.

Over a real server on loopback (msgpack and JSON) and in the embedded engine: only entries
within the radius come back, best first; rows find fewer than k, or none; pooled features are
those of the found entries alone; bad filters are refused naming the field and change nothing;
positions survive a restart, export and import; a version-1 data directory and a version-1
snapshot still open. The numpy and compiled search paths agree on near queries.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import sqlite3
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from scorecard.client import AsyncMemoryClient, InvalidInputError, MemoryClient
from scorecard.service.engine import MemoryEngine, topk
from scorecard.service.engine.index import VectorIndex
from scorecard.service.engine.store import DB_FILENAME, SCHEMA_VERSION

DATA = Path(__file__).parent / "data"
DIM, ACTIONS = 6, 5
BACKENDS = ["memory", "http-msgpack", "http-json"]
_names = itertools.count()


def reference(keys: np.ndarray, ids: list[int], actions: np.ndarray, q: np.ndarray, positions: list,
              query: np.ndarray, place: tuple[float, float], radius: float, k: int, tau: float) -> dict:  # fmt: skip
    """Straight from the definition: the entries within the radius, cosine, top-k by (-sim, id),
    softmax over those, pooled features over those; nothing found: all zeros."""
    seen = [i for i, p in enumerate(positions)
            if p is not None and math.hypot(p[0] - place[0], p[1] - place[1]) <= radius]  # fmt: skip
    sims = {i: float(np.dot(query, keys[i]) / (np.linalg.norm(query) * np.linalg.norm(keys[i]))) for i in seen}
    order = sorted(seen, key=lambda i: (-sims[i], ids[i]))[:k]
    top = np.array([sims[i] for i in order])
    w = np.exp((top - top.max()) / tau) if order else top
    w = w / w.sum() if order else w
    hist = np.zeros(ACTIONS)
    for wi, i in zip(w, order):
        hist[actions[i]] += wi
    pooled_key = (w[:, None] * keys[order]).sum(0) if order else np.zeros(keys.shape[1])
    return {
        "ids": [ids[i] for i in order],
        "sims": top,
        "weights": w,
        "hist": hist,
        "pooled_key": pooled_key,
        "pooled_q": float((w * q[order]).sum()) if order else 0.0,
        "rows": order,
    }


def scattered(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """Keys, actions, labels and positions (a fifth of them none) of n entries on a 10 m square."""
    rng = np.random.default_rng(seed)
    keys = rng.normal(size=(n, DIM)).astype(np.float32)
    positions = [None if i % 5 == 4 else [float(x), float(y)] for i, (x, y) in enumerate(rng.uniform(-5, 5, (n, 2)))]
    return keys, rng.integers(0, ACTIONS, n), rng.uniform(-1, 1, n).astype(np.float32), positions


@pytest.fixture(params=BACKENDS)
def mem(request, shared_server):
    kind = request.param
    url = "memory://" if kind == "memory" else shared_server.url
    with MemoryClient(url, binary=kind != "http-json") as client:
        yield client


def new_buffer(mem: MemoryClient, **kw) -> str:
    name = f"near{next(_names)}"
    mem.create_buffer(name, dim=DIM, num_actions=ACTIONS, capacity=kw.pop("capacity", 64), **kw)
    return name


# -- the contract ---------------------------------------------------------------------------------


def test_near_finds_only_entries_within_the_radius_best_first(mem: MemoryClient) -> None:
    name = new_buffer(mem, state_dim=3)
    keys, actions, q, positions = scattered(40, seed=1)
    states = np.arange(40 * 3, dtype=np.float32).reshape(40, 3)
    ids = mem.store(name, keys, actions, q, positions=positions, states=states).ids
    queries = np.random.default_rng(2).normal(size=(4, DIM)).astype(np.float32)
    # A wide row (k found), a narrow one (fewer than k), one far away (none), one on an entry.
    places = [(-1.0, 0.0), (4.8, -4.8), (50.0, 50.0), tuple(positions[0])]
    radius, k, tau = 3.0, 5, 0.5
    r = mem.query(name, queries, k=k, tau=tau, near=places, radius=radius, include_keys=True, include_states=True)
    refs = [reference(keys, ids, actions, q, positions, queries[i], places[i], radius, k, tau) for i in range(4)]
    assert r.found.tolist() == [len(ref["ids"]) for ref in refs]
    assert r.found[0] == k and 0 < r.found[1] < k and r.found[2] == 0, r.found  # the data cover each case
    assert r.k == max(r.found) and r.valid.tolist() == [[c < f for c in range(r.k)] for f in r.found]
    for i, ref in enumerate(refs):
        n = len(ref["ids"])
        assert r.ids[i, :n].tolist() == ref["ids"]
        np.testing.assert_allclose(r.similarities[i, :n], ref["sims"], atol=1e-5)
        np.testing.assert_allclose(r.weights[i, :n], ref["weights"], atol=1e-5)
        np.testing.assert_allclose(r.pooled_key[i], ref["pooled_key"], atol=1e-5)
        np.testing.assert_allclose(r.pooled_action_hist[i], ref["hist"], atol=1e-5)
        assert r.pooled_q[i] == pytest.approx(ref["pooled_q"], abs=1e-5)
        np.testing.assert_array_equal(r.keys[i, :n], keys[ref["rows"]])
        np.testing.assert_array_equal(r.states[i, :n], states[ref["rows"]])
        for got, p in zip(r.ids[i, :n], (positions[j] for j in ref["rows"])):  # really within the radius
            assert math.hypot(p[0] - places[i][0], p[1] - places[i][1]) <= radius, got
        # Padding: id -1 and zeros everywhere.
        assert (r.ids[i, n:] == -1).all() and not r.weights[i, n:].any() and not r.similarities[i, n:].any()
        assert not r.actions[i, n:].any() and not r.q[i, n:].any()
        assert not r.keys[i, n:].any() and not r.states[i, n:].any()
    assert not r.pooled_key[2].any() and not r.pooled_action_hist[2].any() and r.pooled_q[2] == 0.0
    assert r.ids[3, 0] == ids[0] or r.similarities[3, 0] >= r.similarities[3, 1]  # distance 0 is inside
    plain = mem.query(name, queries, k=k, tau=tau)  # without `near`: as before, every row full
    assert plain.found.tolist() == [k] * 4 and plain.k == k and plain.valid.all()


def test_the_radius_is_inclusive_and_unpositioned_entries_are_never_found(mem: MemoryClient) -> None:
    name = new_buffer(mem)
    key = np.ones(DIM, np.float32)
    keys = np.stack([key] * 4)
    out = mem.store(name, keys, [0, 1, 2, 3], [0.1, 0.2, 0.3, 0.4],
                    positions=[[3.0, 4.0], [3.0, 4.000001], None, [-5.0, 0.0]])  # fmt: skip
    r = mem.query(name, key, k=5, near=[0.0, 0.0], radius=5.0)
    assert r.ids.tolist() == [[out.ids[0], out.ids[3]]]  # distance exactly 5 is in; ties by id
    np.testing.assert_allclose(r.weights, [[0.5, 0.5]], atol=1e-6)
    assert mem.query(name, key, k=5, near=[[0.0, 0.0]], radius=1e9).found.tolist() == [3]  # never the None one
    entries = {e.id: e.position for e in mem.iter_entries(name)}
    assert entries == {
        out.ids[0]: [3.0, 4.0],
        out.ids[1]: [3.0, 4.000001],
        out.ids[2]: None,
        out.ids[3]: [-5.0, 0.0],
    }  # float64 on every wire: 4.000001 comes back exact
    assert mem.get_entry(name, out.ids[1]).position == [3.0, 4.000001]


def test_store_entries_carries_positions_and_no_row_finds_anything(mem: MemoryClient) -> None:
    name = new_buffer(mem)
    mem.store_entries(name, [{"key": [1.0] * DIM, "action": 1, "q": 0.5, "position": [1.5, -2.0]},
                             {"key": [0.5] * DIM, "action": 2, "q": -0.5}])  # fmt: skip
    assert [e.position for e in mem.iter_entries(name)] == [[1.5, -2.0], None]
    r = mem.query(name, np.ones((2, DIM)), k=3, near=[[40.0, 0.0], [0.0, 40.0]], radius=1.0)
    assert r.k == 0 and r.ids.shape == (2, 0) and r.found.tolist() == [0, 0]
    assert not r.pooled_key.any() and not r.pooled_action_hist.any() and not r.pooled_q.any()


def test_the_wire_lists_hold_only_what_each_row_found(shared_server) -> None:
    with httpx.Client(base_url=shared_server.url, timeout=10) as http:
        name = f"near{next(_names)}"
        http.post("/v1/buffers", json={"name": name, "dim": 2, "num_actions": 3})
        columns = {
            "key": [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]],
            "action": [0, 1, 2],
            "q": [0.5, -0.5, 1.0],
            "position": [[0.0, 0.0], [0.5, 0.0], None],
        }
        assert http.post(f"/v1/buffers/{name}/entries", json={"columns": columns}).status_code == 200
        body = {
            "queries": [[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]],
            "k": 3,
            "include_keys": True,
            "near": {"positions": [[0.0, 0.0], [0.0, -0.5], [9.0, 9.0]], "radius": 0.6},
        }
        r = http.post(f"/v1/buffers/{name}/query", json=body)
        assert r.status_code == 200, r.text
        results, pooled = r.json()["results"], r.json()["pooled"]
        assert [row["ids"] for row in results] == [[1, 2], [1], []]
        assert [len(row["weights"]) for row in results] == [2, 1, 0] and results[2]["keys"] == []
        assert results[1]["weights"] == [1.0] and pooled["q"][1] == 0.5  # softmax over the one found
        assert pooled["key"][2] == [0.0, 0.0] and pooled["action_hist"][2] == [0.0, 0.0, 0.0]
        assert pooled["q"][2] == 0.0
        assert http.get(f"/v1/buffers/{name}/entries/3").json()["position"] is None


def test_the_async_client_sends_near_too(shared_server) -> None:
    async def scenario() -> tuple[list[int], list[int]]:
        async with AsyncMemoryClient(shared_server.url) as mem:
            name = f"near{next(_names)}"
            await mem.create_buffer(name, dim=2, num_actions=2)
            await mem.store(name, [[1.0, 0.0], [0.0, 1.0]], [0, 1], [0.1, 0.2], positions=[[0.0, 0.0], [9.0, 0.0]])
            r = await mem.query(name, [[1.0, 0.0], [1.0, 0.0]], k=2, near=[[8.0, 0.0], [1.0, 0.0]], radius=1.5)
            return r.ids.tolist(), r.found.tolist()

    assert asyncio.run(scenario()) == ([[2], [1]], [1, 1])


# -- bad input ------------------------------------------------------------------------------------

BAD_NEAR = [
    ({"positions": [[0.0, 0.0]] * 3, "radius": 1.0}, "near.positions"),  # 3 rows for 2 queries
    ({"positions": [[0.0, 0.0, 0.0]] * 2, "radius": 1.0}, "near.positions"),  # not 2 columns
    ({"positions": [[0.0], [1.0]], "radius": 1.0}, "near.positions"),
    ({"positions": [[0.0, 0.0], [1.0]], "radius": 1.0}, "near.positions"),  # ragged
    ({"positions": [[0.0, "x"], [0.0, 0.0]], "radius": 1.0}, "near.positions"),
    ({"positions": [[True, 0.0], [0.0, 0.0]], "radius": 1.0}, "near.positions"),
    ({"positions": [0.0, 0.0], "radius": 1.0}, "near.positions"),  # a flat list on the wire
    ({"positions": [], "radius": 1.0}, "near.positions"),
    ({"positions": [[0.0, 0.0]] * 2, "radius": 0.0}, "near.radius"),
    ({"positions": [[0.0, 0.0]] * 2, "radius": -1.0}, "near.radius"),
    ({"positions": [[0.0, 0.0]] * 2, "radius": "1"}, "near.radius"),
    ({"positions": [[0.0, 0.0]] * 2, "radius": True}, "near.radius"),
    ({"positions": [[0.0, 0.0]] * 2}, "near.radius"),
    ({"radius": 1.0}, "near.positions"),
    ({"positions": [[0.0, 0.0]] * 2, "radius": 1.0, "within": 2}, "near.within"),
]
NON_FINITE = [  # sent as raw JSON text: NaN and Infinity are no JSON numbers, but sloppy clients send them
    ('{"positions": [[NaN, 0.0], [0.0, 0.0]], "radius": 1.0}', "near.positions"),
    ('{"positions": [[Infinity, 0.0], [0.0, 0.0]], "radius": 1.0}', "near.positions"),
    ('{"positions": [[0.0, 0.0], [0.0, 0.0]], "radius": Infinity}', "near.radius"),
    ('{"positions": [[0.0, 0.0], [0.0, 0.0]], "radius": NaN}', "near.radius"),
]


def test_bad_near_filters_are_refused_naming_the_field_and_change_nothing(shared_server) -> None:
    with httpx.Client(base_url=shared_server.url, timeout=10) as http:
        name = f"near{next(_names)}"
        http.post("/v1/buffers", json={"name": name, "dim": 2, "num_actions": 2})
        http.post(f"/v1/buffers/{name}/entries", json={"entries": [{"key": [1.0, 0.0], "action": 0, "q": 0.5,
                                                                    "position": [0.0, 0.0]}]})  # fmt: skip
        before = http.get(f"/v1/buffers/{name}").json()
        queries = '{"queries": [[1.0, 0.0], [0.0, 1.0]], "near": %s}'
        bodies = [(queries % httpx.Request("POST", "/", json=near).content.decode(), field) for near, field in BAD_NEAR]
        for text, field in bodies + [(queries % near, field) for near, field in NON_FINITE]:
            r = http.post(f"/v1/buffers/{name}/query", content=text, headers={"content-type": "application/json"})
            assert r.status_code == 422, (text, r.text)
            assert r.json()["error"]["field"] == field, (text, r.json())
        assert http.get(f"/v1/buffers/{name}").json() == before  # not even queries_total moved


def test_the_embedded_engine_refuses_the_same_near_filters() -> None:
    with MemoryClient("memory://") as mem:
        name = new_buffer(mem)
        mem.store(name, np.ones((1, DIM)), [0], [0.5], positions=[[0.0, 0.0]])
        before = mem.get_buffer(name)
        two = np.ones((2, DIM))
        cases = [
            (dict(near=np.zeros((3, 2)), radius=1.0), "near.positions"),
            (dict(near=np.zeros((2, 3)), radius=1.0), "near.positions"),
            (dict(near=[[np.nan, 0.0], [0.0, 0.0]], radius=1.0), "near.positions"),
            (dict(near=[[np.inf, 0.0], [0.0, 0.0]], radius=1.0), "near.positions"),
            (dict(near=[["a", "b"], [0.0, 0.0]], radius=1.0), "near.positions"),
            (dict(near=np.zeros((2, 2)), radius=0.0), "near.radius"),
            (dict(near=np.zeros((2, 2)), radius=-2), "near.radius"),
            (dict(near=np.zeros((2, 2)), radius=float("inf")), "near.radius"),
            (dict(near=np.zeros((2, 2)), radius=float("nan")), "near.radius"),
            (dict(near=np.zeros((2, 2)), radius="1"), "near.radius"),
            (dict(near=np.zeros((2, 2)), radius=True), "near.radius"),
            (dict(near=np.zeros((2, 2))), "near.radius"),
            (dict(radius=1.0), "near.positions"),
        ]
        for kwargs, field in cases:
            with pytest.raises(InvalidInputError) as info:
                mem.query(name, two, **kwargs)
            assert info.value.status_code == 422 and info.value.field == field, (kwargs, info.value)
        assert mem.get_buffer(name) == before


@pytest.mark.parametrize("form", ["entries", "columns"])
def test_bad_positions_in_a_store_are_refused_naming_the_entry(shared_server, form: str) -> None:
    with httpx.Client(base_url=shared_server.url, timeout=10) as http:
        name = f"near{next(_names)}"
        http.post("/v1/buffers", json={"name": name, "dim": 2, "num_actions": 2})
        bad = [
            ([1.0], "entries[1].position"),
            ([1.0, 2.0, 3.0], "entries[1].position"),
            (["1", 2.0], "entries[1].position"),
            ([True, 2.0], "entries[1].position"),
            ("here", "entries[1].position"),
            ({"x": 1.0, "y": 2.0}, "entries[1].position"),
        ]
        for position, field in bad:
            rows = [
                {"key": [1.0, 0.0], "action": 0, "q": 0.5, "position": [0.0, 0.0]},
                {"key": [0.0, 1.0], "action": 1, "q": 0.5, "position": position},
            ]
            if form == "entries":
                body: dict = {"entries": rows}
            else:
                body = {
                    "columns": {
                        "key": [r["key"] for r in rows],
                        "action": [0, 1],
                        "q": [0.5, 0.5],
                        "position": [r["position"] for r in rows],
                    }
                }
            r = http.post(f"/v1/buffers/{name}/entries", json=body)
            assert r.status_code == 422 and r.json()["error"]["field"] == field, (position, r.text)
        infinite = '{"entries": [{"key": [1.0, 0.0], "action": 0, "q": 0.5, "position": [Infinity, 0.0]}]}'
        r = http.post(f"/v1/buffers/{name}/entries", content=infinite, headers={"content-type": "application/json"})
        assert r.status_code == 422 and r.json()["error"]["field"] == "entries[0].position", r.text
        short = {"columns": {"key": [[1.0, 0.0]] * 2, "action": [0, 1], "q": [0.5, 0.5], "position": [[0.0, 0.0]]}}
        r = http.post(f"/v1/buffers/{name}/entries", json=short)
        assert r.status_code == 422 and r.json()["error"]["field"] == "entries.position", r.text
        assert http.get(f"/v1/buffers/{name}").json()["size"] == 0
    with MemoryClient("memory://") as mem:  # the embedded engine names the same entries
        name = new_buffer(mem)
        for positions, field in (([[0.0, 0.0], [np.nan, 1.0], [0.0, 0.0]], "entries[1].position"),
                                 ([[0.0, 0.0], None, [1.0]], "entries[2].position"),
                                 ([[0.0, 0.0], None, ["a", 1.0]], "entries[2].position"),
                                 (np.zeros((2, 2)), "entries.position")):  # fmt: skip
            with pytest.raises(InvalidInputError) as info:
                mem.store(name, np.ones((3, DIM)), [0, 1, 2], [0.1, 0.2, 0.3], positions=positions)
            assert info.value.field == field, (positions, info.value)
        assert mem.get_buffer(name).size == 0


# -- durability -----------------------------------------------------------------------------------


def test_positions_survive_a_restart_and_an_export_and_import(server_factory, tmp_path: Path) -> None:
    server = server_factory()
    keys, actions, q, positions = scattered(30, seed=5)
    query, place = keys[:2] + 0.1, [[0.0, 0.0], [2.0, -1.0]]
    with MemoryClient(server.url) as mem:
        mem.create_buffer("site", dim=DIM, num_actions=ACTIONS, capacity=64)
        mem.store("site", keys, actions, q, positions=positions)
        before = mem.query("site", query, k=4, near=place, radius=3.0)
    server.stop()
    server.start()
    with MemoryClient(server.url) as mem:
        assert [e.position for e in mem.iter_entries("site")] == positions
        after = mem.query("site", query, k=4, near=place, radius=3.0)
        np.testing.assert_array_equal(after.ids, before.ids)
        np.testing.assert_array_equal(after.found, before.found)
        mem.export_buffer("site", tmp_path / "site.scorecard")
    with MemoryClient("memory://") as local:
        local.import_buffer(tmp_path / "site.scorecard", name="copy")
        assert [e.position for e in local.iter_entries("copy")] == positions
        copied = local.query("copy", query, k=4, near=place, radius=3.0)
        np.testing.assert_array_equal(copied.ids, before.ids)
        np.testing.assert_allclose(copied.pooled_key, before.pooled_key, atol=1e-6)


def test_a_version_1_data_directory_migrates_and_keeps_its_entries(tmp_path: Path) -> None:
    # A real file in the version-1 layout, as that build wrote it (dumped to SQL text for review).
    data = tmp_path / "data"
    data.mkdir()
    with sqlite3.connect(data / DB_FILENAME) as conn:
        conn.executescript((DATA / "store_v1.sql").read_text())
    conn.close()
    with MemoryClient(f"embedded:{data}") as mem:
        stats = mem.get_buffer("legacy")
        assert (stats.size, stats.newest_id, stats.relabeled_total) == (3, 3, 1)
        first = mem.get_entry("legacy", 1)
        assert first.position is None and first.meta == {"scene": {"version": 1, "robot": {"radius": 0.3}}}
        assert first.state.tolist() == pytest.approx([0.1, 0.2])
        assert [h.reason for h in mem.get_entry("legacy", 2).history] == ["human collision"]
        replay = mem.store("legacy", np.ones((3, 4)), [0, 0, 0], [0, 0, 0], idempotency_key="first-batch")
        assert replay.replayed and replay.ids == [1, 2, 3]
        assert mem.query("legacy", [1, 0, 0, 0], k=2).ids.tolist() == [[1, 3]]
        assert mem.query("legacy", [1, 0, 0, 0], k=2, near=[0, 0], radius=1e6).found.tolist() == [0]
        new = mem.store("legacy", [[1, 0, 0, 0]], [1], [0.25], positions=[[2.0, 3.0]])
        assert mem.query("legacy", [1, 0, 0, 0], k=2, near=[2, 3], radius=0.5).ids.tolist() == [new.ids]
    with sqlite3.connect(data / DB_FILENAME) as conn:
        assert conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone() == (str(SCHEMA_VERSION),)
        positions = conn.execute("SELECT pos_x, pos_y FROM entries ORDER BY id").fetchall()
        assert positions == [(None, None)] * 3 + [(2.0, 3.0)]
    conn.close()
    with MemoryClient(f"embedded:{data}") as mem:  # and it opens again as it is now
        assert mem.get_entry("legacy", 4).position == [2.0, 3.0] and mem.get_buffer("legacy").size == 4


def test_a_data_directory_of_a_newer_schema_is_refused(tmp_path: Path) -> None:
    MemoryEngine(tmp_path).close()
    with sqlite3.connect(tmp_path / DB_FILENAME) as conn:
        conn.execute("UPDATE meta SET value=? WHERE key='schema_version'", (str(SCHEMA_VERSION + 1),))
    conn.close()
    with pytest.raises(RuntimeError, match="schema version"):
        MemoryEngine(tmp_path)


def test_a_version_1_snapshot_still_imports() -> None:
    with MemoryClient("memory://") as mem:
        stats = mem.import_buffer(DATA / "buffer_v1.scorecard")
        assert (stats.name, stats.size, stats.relabeled_total) == ("legacy", 3, 1)
        assert [e.position for e in mem.iter_entries("legacy")] == [None, None, None]
        assert mem.get_entry("legacy", 2).q == -1.0
        assert mem.query("legacy", [1, 0, 0, 0], k=3, near=[0, 0], radius=1.0).found.tolist() == [0]


# -- the two search paths -------------------------------------------------------------------------


def _tie_order(result: Any, name: str) -> np.ndarray:
    """`result.<name>` with each row reordered by (similarity to 1e-5, descending; then id)."""
    out = getattr(result, name).copy()
    for r in range(out.shape[0]):
        order = np.lexsort((result.ids[r], -np.round(result.similarities[r].astype(np.float64), 5)))
        out[r] = getattr(result, name)[r][order]
    return out


@pytest.mark.skipif(topk.search_kernel is None, reason="numba not available")
@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 60), k=st.integers(1, 8), rows=st.integers(1, 7), radius=st.sampled_from([0.5, 1.0, 2.0, 5.0]),
       tau=st.sampled_from([0.1, 1.0]), seed=st.integers(0, 10_000))  # fmt: skip
def test_numpy_and_kernel_paths_agree_on_near_queries(n: int, k: int, rows: int, radius: float, tau: float,
                                                       seed: int) -> None:  # fmt: skip
    rng = np.random.default_rng(seed)
    index = VectorIndex(DIM, ACTIONS, n)
    keys = rng.normal(size=(n, DIM)).astype(np.float32)
    keys[rng.random(n) < 0.2] = keys[0]  # exact duplicates: ties by id
    ids = rng.permutation(np.arange(10, 10 + n))  # slot order is not id order
    grid = rng.integers(-3, 4, (n, 2)).astype(np.float64)  # whole metres: distances on the radius
    grid[rng.random(n) < 0.2] = np.nan  # no position
    actions, q = rng.integers(0, ACTIONS, n), rng.uniform(-1, 1, n).astype(np.float32)
    index.add(ids, keys, actions, q, grid)
    gone = [int(i) for i in rng.choice(ids, size=n // 4, replace=False)]
    index.remove(gone)  # holes: free slots
    queries = rng.normal(size=(rows, DIM)).astype(np.float32)
    queries[0] = keys[0]
    places = rng.integers(-3, 4, (rows, 2)).astype(np.float64)
    try:
        VectorIndex.use_kernel = False
        ref = index.search(queries, k, tau, (places, radius))
    finally:
        VectorIndex.use_kernel = True
    got = index.search(queries, k, tau, (places, radius))
    np.testing.assert_array_equal(got.found, ref.found)
    # Exact duplicates of a key can come out one float32 step apart on the two paths (BLAS and the
    # compiled product sum in other orders), which orders them differently: entries whose
    # similarities agree to 1e-5 are compared in id order.
    for name in ("ids", "slots", "actions"):
        np.testing.assert_array_equal(_tie_order(got, name), _tie_order(ref, name), err_msg=name)
    np.testing.assert_allclose(got.similarities, ref.similarities, rtol=0, atol=2e-6)
    for field in ("weights", "q", "pooled_key", "pooled_action_hist", "pooled_q"):
        np.testing.assert_allclose(getattr(got, field), getattr(ref, field), rtol=2e-6, atol=1e-6, err_msg=field)
        assert getattr(got, field).dtype == getattr(ref, field).dtype, field
    # Which entries: exactly those within the radius, by (-similarity, id), as the definition says.
    live = [i for i in range(n) if int(ids[i]) not in gone]
    for r in range(rows):
        seen = [i for i in live if np.hypot(*(grid[i] - places[r])) <= radius]
        unit = keys / np.linalg.norm(keys, axis=1, keepdims=True)
        sims = {i: float(unit[i] @ queries[r]) / float(np.linalg.norm(queries[r])) for i in seen}
        want = [int(ids[i]) for i in sorted(seen, key=lambda i: (-sims[i], ids[i]))[:k]]
        assert ref.found[r] == len(want)
        assert sorted(ref.ids[r, : ref.found[r]].tolist()) == sorted(want)
    # Without `near`, the plain path: every row full, `found` not set.
    assert index.search(queries, k, tau).found is None
