"""The compiled top-K kernel gives exactly what the numpy path gives (ties, holes, k > size)."""

from __future__ import annotations

import numpy as np
import pytest

from scorecard.service.engine import topk
from scorecard.service.engine.index import VectorIndex

pytestmark = pytest.mark.skipif(topk.search_kernel is None, reason="numba not available")


def _both(index: VectorIndex, queries: np.ndarray, k: int, tau: float):
    try:
        VectorIndex.use_kernel = False
        ref = index.search(queries, k, tau)
    finally:
        VectorIndex.use_kernel = True
    return ref, index.search(queries, k, tau)


def _assert_same(ref, got) -> None:
    np.testing.assert_array_equal(got.ids, ref.ids)
    np.testing.assert_array_equal(got.slots, ref.slots)
    np.testing.assert_array_equal(got.actions, ref.actions)
    np.testing.assert_array_equal(got.similarities, ref.similarities)
    for name in ("weights", "q", "pooled_key", "pooled_action_hist", "pooled_q"):
        np.testing.assert_allclose(getattr(got, name), getattr(ref, name), rtol=2e-6, atol=1e-7,
                                   err_msg=name)
        assert getattr(got, name).dtype == getattr(ref, name).dtype, name


@pytest.mark.parametrize("seed", range(8))
def test_kernel_equals_numpy_path_with_holes_and_ties(seed: int) -> None:
    rng = np.random.default_rng(seed)
    dim, actions, n = 6, 7, int(rng.integers(3, 300))
    index = VectorIndex(dim, actions, n)
    keys = rng.normal(size=(n, dim)).astype(np.float32)
    keys[rng.random(n) < 0.2] = keys[0]               # exact duplicates: tied similarities
    ids = rng.permutation(np.arange(10, 10 + n))       # slot order is not id order
    index.add(ids, keys, rng.integers(0, actions, n), rng.uniform(-1, 1, n).astype(np.float32))
    gone = list(rng.choice(ids, size=n // 4, replace=False))
    index.remove([int(i) for i in gone])               # holes: free slots
    queries = rng.normal(size=(int(rng.integers(1, 9)), dim)).astype(np.float32)
    queries[0] = keys[0]                               # hits the tie group head-on
    for k in (1, 3, 5, n):
        for tau in (0.1, 1.0):
            _assert_same(*_both(index, queries, k, tau))
