"""The compiled top-K kernels give what the numpy path gives (ties, holes, k > size).

Selection, order and tie-breaking are exact. Similarities agree to float32 rounding only: for a
few query rows the compiled kernel computes the product itself, summing in another order than
BLAS. Exact duplicate keys still tie exactly, since every key is summed in the same order.
"""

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
    np.testing.assert_allclose(got.similarities, ref.similarities, rtol=0, atol=2e-6)
    assert got.similarities.dtype == ref.similarities.dtype
    for name in ("weights", "q", "pooled_key", "pooled_action_hist", "pooled_q"):
        np.testing.assert_allclose(getattr(got, name), getattr(ref, name), rtol=2e-6, atol=1e-7, err_msg=name)
        assert getattr(got, name).dtype == getattr(ref, name).dtype, name


@pytest.mark.parametrize("seed", range(8))
def test_kernel_equals_numpy_path_with_holes_and_ties(seed: int) -> None:
    rng = np.random.default_rng(seed)
    dim, actions, n = 6, 7, int(rng.integers(3, 300))
    index = VectorIndex(dim, actions, n)
    keys = rng.normal(size=(n, dim)).astype(np.float32)
    keys[rng.random(n) < 0.2] = keys[0]  # exact duplicates: tied similarities
    ids = rng.permutation(np.arange(10, 10 + n))  # slot order is not id order
    index.add(ids, keys, rng.integers(0, actions, n), rng.uniform(-1, 1, n).astype(np.float32))
    gone = list(rng.choice(ids, size=n // 4, replace=False))
    index.remove([int(i) for i in gone])  # holes: free slots
    queries = rng.normal(size=(int(rng.integers(1, 9)), dim)).astype(np.float32)
    queries[0] = keys[0]  # hits the tie group head-on
    for k in (1, 3, 5, n):
        for tau in (0.1, 1.0):
            _assert_same(*_both(index, queries, k, tau))


@pytest.mark.parametrize("dim", [1, 7, 8, 128, 131])
def test_small_batch_similarities_match_float64(dim: int) -> None:
    rng = np.random.default_rng(dim)
    keys = rng.normal(size=(300, dim)).astype(np.float32)
    queries = rng.normal(size=(topk.SMALL_BATCH, dim)).astype(np.float32)
    queries[-1] = 0.0  # a zero query: similarity 0 to everything
    unit = keys / np.linalg.norm(keys, axis=1, keepdims=True)
    sims = topk.similarities_kernel(queries, np.ascontiguousarray(unit.T), 250)  # first 250 slots only
    qn = np.maximum(np.linalg.norm(queries.astype(np.float64), axis=1, keepdims=True), 1e-12)
    ref = (queries.astype(np.float64) / qn) @ unit[:250].astype(np.float64).T
    assert sims.shape == (topk.SMALL_BATCH, 250) and sims.dtype == np.float32
    np.testing.assert_allclose(sims, ref, rtol=0, atol=1e-5)
    assert not sims[-1].any()


def test_small_and_large_batches_pick_the_same_entries() -> None:
    rng = np.random.default_rng(3)
    index = VectorIndex(128, 29, 4096)
    index.add(
        np.arange(4096),
        rng.normal(size=(4096, 128)).astype(np.float32),
        rng.integers(0, 29, 4096),
        rng.uniform(-1, 1, 4096).astype(np.float32),
    )
    queries = rng.normal(size=(64, 128)).astype(np.float32)
    large = index.search(queries, 5, 1.0)  # one BLAS product
    for r in range(0, 64, 16):
        small = index.search(queries[r : r + 1], 5, 1.0)  # the compiled product
        np.testing.assert_array_equal(small.ids[0], large.ids[r])
        np.testing.assert_allclose(small.pooled_key[0], large.pooled_key[r], rtol=1e-5, atol=1e-6)
