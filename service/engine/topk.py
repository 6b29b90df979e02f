"""Compiled top-K selection, softmax and pooling over a similarity matrix (numba).

The numpy path of `VectorIndex.search` spends more time in a dozen small array operations
(partition, lexsort, gathers, einsum, bincount) than in the matrix product itself: at N = 4096
the product takes ~50 us and the rest ~90 us. This kernel does all of it in one pass over each
row, with the same results: best first, equal similarities by ascending id, free slots (id -1)
never returned. SCORECARD_INDEX_NUMBA=0 (or no numba) keeps the numpy path.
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
            while pos > 0 and (s > out_sims[r, pos - 1]
                               or (s == out_sims[r, pos - 1] and entry < out_ids[r, pos - 1])):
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
    return out_ids, out_sims, out_w, out_a, out_q, out_slots, pooled_key, hist, pooled_q


if HAVE_NUMBA:
    search_kernel = njit(cache=True, nogil=True)(_search_kernel)
else:  # pragma: no cover
    search_kernel = None


def warm_up() -> None:
    """Compile (or load from cache) before the first query, so no request pays for it."""
    if search_kernel is None:
        return
    sims = np.zeros((1, 2), np.float32)
    search_kernel(sims, np.array([0, 1], np.int64), np.zeros(2, np.int64), np.zeros(2, np.float32),
                  np.zeros((2, 1), np.float32), 1, 1.0, 1)
