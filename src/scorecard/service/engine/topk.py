"""Compiled top-K selection, softmax and pooling over a similarity matrix (numba).

The numpy path of `VectorIndex.search` spends more time in a dozen small array operations
(partition, lexsort, gathers, einsum, bincount) than in the matrix product itself: at N = 4096
the product takes ~50 us and the rest ~90 us. This kernel does all of it in one pass over each
row, with the same results: best first, equal similarities by ascending id, free slots (id -1)
never returned. SCORECARD_INDEX_NUMBA=0 (or no numba) keeps the numpy path.

For a few query rows the product itself is compiled too (`search_small_kernel`): eight key
components per pass over the similarity row keep that row in L1, which beats OpenBLAS's
matrix-vector product on the transposed keys by ~15% at N = 4096 and skips the separate
normalisation and product calls (benchmarks/memory_bench.py, BENCHMARKS.md).
"""

from __future__ import annotations

import math
import os

import numpy as np

try:
    if os.environ.get("SCORECARD_INDEX_NUMBA", "1") == "0":
        raise ImportError("disabled by SCORECARD_INDEX_NUMBA=0")
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised with SCORECARD_INDEX_NUMBA=0
    HAVE_NUMBA = False


def _search_kernel(sims, ids, actions, q, keys, k, tau, num_actions):  # noqa: ANN001, ANN202
    b, high = sims.shape
    dim = keys.shape[1]
    out_ids = np.full((b, k), -1, np.int64)
    out_sims = np.zeros((b, k), np.float32)
    out_slots = np.zeros((b, k), np.int64)
    out_w = np.zeros((b, k), np.float32)
    out_a = np.zeros((b, k), np.int64)
    out_q = np.zeros((b, k), np.float32)
    pooled_key = np.zeros((b, dim), np.float32)
    hist = np.zeros((b, num_actions), np.float32)
    pooled_q = np.zeros(b, np.float32)
    for r in range(b):
        n = 0
        for j in range(high):
            entry = ids[j]
            if entry < 0:
                continue
            s = sims[r, j]
            if n == k:  # full: must beat the worst kept (ties go to the lower id)
                ws = out_sims[r, k - 1]
                if s < ws or (s == ws and entry > out_ids[r, k - 1]):
                    continue
                pos = k - 1
            else:
                pos = n
                n += 1
            while pos > 0 and (s > out_sims[r, pos - 1] or (s == out_sims[r, pos - 1] and entry < out_ids[r, pos - 1])):
                out_sims[r, pos] = out_sims[r, pos - 1]
                out_ids[r, pos] = out_ids[r, pos - 1]
                out_slots[r, pos] = out_slots[r, pos - 1]
                pos -= 1
            out_sims[r, pos] = s
            out_ids[r, pos] = entry
            out_slots[r, pos] = j
        total = 0.0
        top = out_sims[r, 0]
        for c in range(n):
            e = math.exp((out_sims[r, c] - top) / tau)
            out_w[r, c] = e
            total += e
        for c in range(n):
            w = out_w[r, c] / total
            out_w[r, c] = w
            slot = out_slots[r, c]
            a = actions[slot]
            out_a[r, c] = a
            out_q[r, c] = q[slot]
            hist[r, a] += w
            pooled_q[r] += w * q[slot]
            for d in range(dim):
                pooled_key[r, d] += w * keys[slot, d]
    return out_ids, out_sims, out_w, out_a, out_q, out_slots, pooled_key, hist, pooled_q  # SearchResult's order


_EPS = 1e-12  # as index.unit_rows: a zero query has similarity 0 to everything


def _similarities(queries, unit_t, high):  # noqa: ANN001, ANN202
    """(B, dim) raw queries x (dim, >= high) unit keys -> (B, high) cosine similarities."""
    b, dim = queries.shape
    sims = np.zeros((b, high), np.float32)
    for r in range(b):
        norm = 0.0
        for d in range(dim):
            norm += float(queries[r, d]) * float(queries[r, d])
        scale = np.float32(1.0 / max(math.sqrt(norm), _EPS))
        out = sims[r]
        d = 0
        while d + 8 <= dim:  # eight key components per pass over `out`
            a0, a1 = queries[r, d] * scale, queries[r, d + 1] * scale
            a2, a3 = queries[r, d + 2] * scale, queries[r, d + 3] * scale
            a4, a5 = queries[r, d + 4] * scale, queries[r, d + 5] * scale
            a6, a7 = queries[r, d + 6] * scale, queries[r, d + 7] * scale
            u0, u1, u2, u3 = unit_t[d], unit_t[d + 1], unit_t[d + 2], unit_t[d + 3]
            u4, u5, u6, u7 = unit_t[d + 4], unit_t[d + 5], unit_t[d + 6], unit_t[d + 7]
            for j in range(high):
                out[j] += ((a0 * u0[j] + a1 * u1[j]) + (a2 * u2[j] + a3 * u3[j])) + (
                    (a4 * u4[j] + a5 * u5[j]) + (a6 * u6[j] + a7 * u7[j])
                )
            d += 8
        while d < dim:
            a = queries[r, d] * scale
            u = unit_t[d]
            for j in range(high):
                out[j] += a * u[j]
            d += 1
    return sims


if HAVE_NUMBA:
    search_kernel = njit(cache=True, nogil=True)(_search_kernel)
    similarities_kernel = njit(cache=True, nogil=True, fastmath=True)(_similarities)

    @njit(cache=True, nogil=True)
    def _search_small(queries, unit_t, ids, actions, q, keys, k, tau, num_actions):  # noqa: ANN001, ANN202
        high = ids.shape[0]
        return search_kernel(similarities_kernel(queries, unit_t, high), ids, actions, q, keys, k, tau, num_actions)

    search_small_kernel = _search_small
else:  # pragma: no cover
    search_kernel = None
    similarities_kernel = None
    search_small_kernel = None

SMALL_BATCH = 4  # up to this many query rows, the compiled product; above, one BLAS product


def warm_up() -> None:
    """Compile (or load from cache) before the first query, so no request pays for it."""
    if search_kernel is None:
        return
    sims = np.zeros((1, 2), np.float32)
    search_kernel(
        sims,
        np.array([0, 1], np.int64),
        np.zeros(2, np.int64),
        np.zeros(2, np.float32),
        np.zeros((2, 1), np.float32),
        1,
        1.0,
        1,
    )
    search_small_kernel(
        np.zeros((1, 1), np.float32),
        np.zeros((1, 2), np.float32),
        np.array([0, 1], np.int64),
        np.zeros(2, np.int64),
        np.zeros(2, np.float32),
        np.zeros((2, 1), np.float32),
        1,
        1.0,
        1,
    )
