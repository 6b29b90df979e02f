"""The search core against a naive reference: top-K, softmax over top-K, pooled features, FIFO."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from scorecard.service.engine.index import VectorIndex


def naive_search(keys: np.ndarray, ids: np.ndarray, actions: np.ndarray, q: np.ndarray, query: np.ndarray,
                 k: int, tau: float, num_actions: int):  # fmt: skip
    """Straight from the paper: cosine, top-K, softmax(sim / tau) over the top-K only."""
    sims = np.array([float(np.dot(query, key) / (np.linalg.norm(query) * np.linalg.norm(key))) for key in keys])
    order = sorted(range(len(keys)), key=lambda i: (-sims[i], ids[i]))[: min(k, len(keys))]
    top = sims[order]
    weights = np.exp(top / tau) / np.exp(top / tau).sum()
    hist = np.zeros(num_actions)
    for w, i in zip(weights, order):
        hist[actions[i]] += w
    pooled_key = (weights[:, None] * keys[order]).sum(0)
    return ids[order], top, weights, hist, pooled_key, float((weights * q[order]).sum())


def filled(n: int, dim: int = 8, num_actions: int = 5, capacity: int | None = None, seed: int = 0):
    rng = np.random.default_rng(seed)
    index = VectorIndex(dim, num_actions, capacity or n)
    keys = rng.normal(size=(n, dim)).astype(np.float32)
    ids = np.arange(1, n + 1)
    actions = rng.integers(0, num_actions, n)
    q = rng.uniform(-1, 1, n).astype(np.float32)
    index.add(ids, keys, actions, q)
    return index, keys, ids, actions, q


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 40), k=st.integers(1, 8), tau=st.floats(0.05, 5.0), seed=st.integers(0, 10_000))
def test_search_matches_naive_reference(n: int, k: int, tau: float, seed: int) -> None:
    index, keys, ids, actions, q = filled(n, seed=seed)
    query = np.random.default_rng(seed + 1).normal(size=8).astype(np.float32)
    r = index.search(query[None, :], k, tau)
    ref_ids, ref_sims, ref_w, ref_hist, ref_key, ref_q = naive_search(keys, ids, actions, q, query, k, tau, 5)
    assert r.ids[0].tolist() == ref_ids.tolist()
    np.testing.assert_allclose(r.similarities[0], ref_sims, atol=1e-5)
    np.testing.assert_allclose(r.weights[0], ref_w, atol=1e-5)
    np.testing.assert_allclose(r.pooled_action_hist[0], ref_hist, atol=1e-5)
    np.testing.assert_allclose(r.pooled_key[0], ref_key, atol=1e-4)
    assert r.pooled_q[0] == pytest.approx(ref_q, abs=1e-5)
    assert r.weights.sum() == pytest.approx(1.0, abs=1e-5)


def test_batch_equals_one_by_one() -> None:
    index, *_ = filled(200)
    queries = np.random.default_rng(3).normal(size=(16, 8)).astype(np.float32)
    batch = index.search(queries, 5, 1.0)
    for i in range(16):
        single = index.search(queries[i : i + 1], 5, 1.0)
        assert single.ids[0].tolist() == batch.ids[i].tolist()
        np.testing.assert_allclose(single.weights[0], batch.weights[i], atol=1e-6)


def test_fewer_entries_than_k_and_empty() -> None:
    index, *_ = filled(3)
    r = index.search(np.ones((2, 8), np.float32), 5, 1.0)
    assert r.ids.shape == (2, 3)
    empty = VectorIndex(8, 5, 10)
    r = empty.search(np.ones((2, 8), np.float32), 5, 1.0)
    assert r.ids.shape == (2, 0)
    assert not r.pooled_key.any() and not r.pooled_action_hist.any() and not r.pooled_q.any()
    assert r.pooled_key.shape == (2, 8) and r.pooled_action_hist.shape == (2, 5)


def test_fifo_eviction_plan_is_oldest_first() -> None:
    index, *_ = filled(5, capacity=5)
    assert index.eviction_plan(2) == [1, 2]
    index.remove([1, 2])
    index.add(np.array([6, 7]), np.ones((2, 8), np.float32), np.array([0, 1]), np.zeros(2, np.float32))
    assert index.ids_in_order() == [3, 4, 5, 6, 7]
    assert index.eviction_plan(1) == [3]
    assert index.oldest() == 3 and index.newest() == 7


def test_deleted_slots_are_never_returned() -> None:
    index, keys, *_ = filled(10)
    index.remove([4])
    r = index.search(keys[3:4], 10, 1.0)  # the removed key itself
    assert 4 not in r.ids[0].tolist()
    assert r.ids.shape == (1, 9)


def test_ties_are_broken_by_id_whatever_the_slot_order() -> None:
    dim = 4
    index = VectorIndex(dim, 2, 10)
    same = np.tile(np.array([[1.0, 0, 0, 0]], np.float32), (6, 1))
    index.add(np.arange(10, 16), same, np.zeros(6, int), np.zeros(6, np.float32))
    index.remove([10, 11])  # free the lowest slots so later ids land before earlier ones
    index.add(np.array([16, 17]), same[:2], np.zeros(2, int), np.zeros(2, np.float32))
    r = index.search(np.array([[1.0, 0, 0, 0]], np.float32), 3, 1.0)
    assert r.ids[0].tolist() == [12, 13, 14]


def test_zero_query_gets_uniform_weights_not_nan() -> None:
    index, *_ = filled(10)
    r = index.search(np.zeros((1, 8), np.float32), 5, 1.0)
    assert np.isfinite(r.weights).all()
    np.testing.assert_allclose(r.weights, 0.2, atol=1e-6)
