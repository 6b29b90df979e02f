"""Exact cosine top-K over an in-memory matrix: the retrieval of the paper's Eq. (sigma, alpha).

Rows live in fixed slots of preallocated arrays (capacity x dim), so an insert or a FIFO eviction
is a row write, never a reallocation. A query batch is one matrix product against the unit-norm
keys, a partial sort, and the softmax over the top-K only (the paper masks the rest to -inf).
Ties are broken by entry id, so a restart (which renumbers slots) returns the same ids.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, replace

import numpy as np

from . import topk

_EPS = 1e-12  # a zero vector gets unit-norm zero: similarity 0 to everything


def unit_rows(x: np.ndarray) -> np.ndarray:
    norms = np.sqrt(np.einsum("ij,ij->i", x, x))
    return x / np.maximum(norms, _EPS)[:, None]


@dataclass(frozen=True)
class SearchResult:
    """Top-K per query (k_eff = min(k, size) columns, best first) and pooled features."""

    ids: np.ndarray  # (B, k_eff) int64
    similarities: np.ndarray  # (B, k_eff) float32
    weights: np.ndarray  # (B, k_eff) float32, softmax(sim / tau) over the top-K
    actions: np.ndarray  # (B, k_eff) int64
    q: np.ndarray  # (B, k_eff) float32
    slots: np.ndarray  # (B, k_eff) int64, to gather keys or states
    pooled_key: np.ndarray  # (B, dim)
    pooled_action_hist: np.ndarray  # (B, num_actions)
    pooled_q: np.ndarray  # (B,)
    # (B,) int64 entries each row found, when a row may hold fewer than k_eff (a `near` query:
    # its columns are then max(found) wide, padded with id -1, slot 0 and zeros). None: all k_eff.
    found: np.ndarray | None = None


class VectorIndex:
    """Slots of keys, actions and labels with FIFO order by id."""

    use_kernel = True  # the compiled top-K (topk.py) when numba is there; tests run both paths

    def __init__(self, dim: int, num_actions: int, capacity: int) -> None:
        self.dim = dim
        self.num_actions = num_actions
        self.capacity = capacity
        self.keys = np.zeros((capacity, dim), np.float32)
        # Unit keys stored transposed (dim x capacity): a batch-1 query then streams each key
        # component across all entries, measured ~30% faster than row-major at N=4096.
        self.unit_t = np.zeros((dim, capacity), np.float32)
        self.actions = np.zeros(capacity, np.int64)
        self.q = np.zeros(capacity, np.float32)
        self.ids = np.full(capacity, -1, np.int64)
        # Site-map positions as two rows (x, y), float64; NaN for no position (and a free slot),
        # which fails every radius test, so a `near` query never finds it.
        self.positions = np.full((2, capacity), np.nan)
        # 0 for a live slot, -inf for a free one; added to similarities only while holes exist.
        self._penalty = np.full(capacity, -np.inf, np.float32)
        self._order: OrderedDict[int, int] = OrderedDict()  # id -> slot, oldest first
        self._free: list[int] = []  # freed slots below the high-water mark
        self._high = 0  # slots [0, _high) have been used

    # -- bookkeeping ---------------------------------------------------------------------------

    @property
    def size(self) -> int:
        return len(self._order)

    def __contains__(self, entry_id: int) -> bool:
        return entry_id in self._order

    def slot(self, entry_id: int) -> int:
        return self._order[entry_id]

    def slots_of(self, entry_ids: list[int]) -> np.ndarray:
        return np.fromiter((self._order[i] for i in entry_ids), np.int64, len(entry_ids))

    def ids_in_order(self) -> list[int]:
        return list(self._order)

    def oldest(self) -> int | None:
        return next(iter(self._order), None)

    def newest(self) -> int | None:
        return next(reversed(self._order), None) if self._order else None

    def eviction_plan(self, incoming: int) -> list[int]:
        """Ids that FIFO must evict to make room for `incoming` new entries (oldest first)."""
        overflow = self.size + incoming - self.capacity
        if overflow <= 0:
            return []
        out: list[int] = []
        for entry_id in self._order:
            if len(out) == overflow:
                break
            out.append(entry_id)
        return out

    # -- mutation (callers hold the buffer's lock) ---------------------------------------------

    def remove(self, entry_ids: list[int]) -> np.ndarray:
        slots = np.fromiter((self._order.pop(i) for i in entry_ids), np.int64, len(entry_ids))
        self.ids[slots] = -1
        self.keys[slots] = 0.0
        self.unit_t[:, slots] = 0.0
        self.positions[:, slots] = np.nan
        self._penalty[slots] = -np.inf
        self._free.extend(slots.tolist())
        return slots

    def add(self, entry_ids: np.ndarray, keys: np.ndarray, actions: np.ndarray, q: np.ndarray,
            positions: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
        """Place new rows (positions: (n, 2), NaN for none); the caller has already removed what
        FIFO evicts."""
        n = len(entry_ids)
        if self.size + n > self.capacity:
            raise RuntimeError("index overflow: evict before adding")
        self._free.sort(reverse=True)  # reuse the lowest free slots first
        reuse = [self._free.pop() for _ in range(min(n, len(self._free)))]
        fresh = list(range(self._high, self._high + n - len(reuse)))
        self._high += len(fresh)
        slots = np.asarray(reuse + fresh, np.int64)
        self.keys[slots] = keys
        self.unit_t[:, slots] = unit_rows(keys).T
        self.actions[slots] = actions
        self.q[slots] = q
        self.ids[slots] = entry_ids
        self.positions[:, slots] = np.nan if positions is None else positions.T
        self._penalty[slots] = 0.0
        for entry_id, slot in zip(entry_ids.tolist(), slots.tolist()):
            self._order[entry_id] = slot
        return slots

    def position(self, slot: int) -> list[float] | None:
        x, y = self.positions[:, slot]
        return None if np.isnan(x) else [float(x), float(y)]

    def set_q(self, entry_id: int, q: float) -> None:
        self.q[self._order[entry_id]] = q

    def set_keys(self, slots: np.ndarray, keys: np.ndarray) -> None:
        self.keys[slots] = keys
        self.unit_t[:, slots] = unit_rows(keys).T

    # -- search --------------------------------------------------------------------------------

    def search(self, queries: np.ndarray, k: int, tau: float,
               near: tuple[np.ndarray, float] | None = None) -> SearchResult:  # fmt: skip
        """Top-K per query row; `near` = ((B, 2) positions, radius): only among the entries within
        the radius of the row's position (the caller has checked both)."""
        b = queries.shape[0]
        size = self.size
        k_eff = min(k, size)
        if k_eff == 0:
            return self._empty(b) if near is None else replace(self._empty(b), found=np.zeros(b, np.int64))
        if near is not None:
            return self._search_near(queries, k_eff, tau, *near)
        high = self._high
        compiled = topk.search_kernel is not None and self.use_kernel
        if compiled and b <= topk.SMALL_BATCH:  # the product compiled in too: no BLAS call for a few rows
            found = topk.search_small_kernel(
                queries,
                self.unit_t,
                self.ids[:high],
                self.actions,
                self.q,
                self.keys,
                k_eff,
                float(tau),
                self.num_actions,
            )
            return SearchResult(*found)
        sims = unit_rows(queries) @ self.unit_t[:, :high]  # (B, high)
        if compiled:
            return SearchResult(
                *topk.search_kernel(
                    sims, self.ids[:high], self.actions, self.q, self.keys, k_eff, float(tau), self.num_actions
                )
            )
        has_holes = high > size
        if has_holes:
            sims += self._penalty[:high]
        rows = np.arange(b)[:, None]  # fancy indexing beats take_along_axis for small k
        if k_eff < high:
            part = np.argpartition(-sims, k_eff - 1, axis=1)[:, :k_eff]
        else:
            part = np.broadcast_to(np.arange(high), (b, high))
        top = sims[rows, part]
        ids = self.ids[part]
        # Best first; equal similarities by ascending id (np.lexsort: last key is primary).
        order = np.lexsort((ids, -top), axis=1)
        slots, top, ids = part[rows, order], top[rows, order], ids[rows, order]
        if k_eff < size:
            slots, top, ids = self._settle_boundary_ties(sims, slots, top, ids, k_eff)
        z = (top - top[:, :1]) / np.float32(tau)  # top[:, 0] is the row maximum
        e = np.exp(z)
        weights = (e / e.sum(axis=1, keepdims=True)).astype(np.float32)
        actions = self.actions[slots]
        q = self.q[slots]
        pooled_key = np.einsum("bk,bkd->bd", weights, self.keys[slots])
        flat = (np.arange(b)[:, None] * self.num_actions + actions).ravel()
        hist = np.bincount(flat, weights=weights.ravel(), minlength=b * self.num_actions)
        return SearchResult(
            ids=ids,
            similarities=top.astype(np.float32),
            weights=weights,
            actions=actions,
            q=q,
            slots=slots,
            pooled_key=pooled_key.astype(np.float32),
            pooled_action_hist=hist.reshape(b, self.num_actions).astype(np.float32),
            pooled_q=(weights * q).sum(axis=1).astype(np.float32),
        )

    def within(self, positions: np.ndarray, radius: float) -> np.ndarray:
        """(B, high) bool: which slots hold an entry within `radius` of each row's position."""
        high = self._high
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):  # far apart: an infinite distance
            dx = self.positions[0, :high] - positions[:, :1]
            dy = self.positions[1, :high] - positions[:, 1:]
            if 1e-150 <= radius <= 1e150:
                # Squares: ~8x cheaper than hypot. With the radius in this range, neither r^2 nor a
                # distance that matters over- or underflows (a d^2 that overflows is beyond r).
                dx *= dx
                dy *= dy
                dx += dy
                return dx <= radius * radius
            return np.hypot(dx, dy) <= radius

    def _search_near(self, queries: np.ndarray, k: int, tau: float, positions: np.ndarray,
                     radius: float) -> SearchResult:  # fmt: skip
        """The top-k among the entries each row may see: the same selection, order and ties as a
        plain search over those entries alone, on either path. Columns: as many as the row that
        found the most."""
        b, high = queries.shape[0], self._high
        allowed = self.within(positions, radius)
        ids = self.ids[:high]
        if topk.search_kernel is not None and self.use_kernel:
            if b <= topk.SMALL_BATCH:
                sims = topk.similarities_kernel(queries, self.unit_t, high)
            else:
                sims = unit_rows(queries) @ self.unit_t[:, :high]
            # The plain kernel, one row at a time, skipping (id -1) what that row may not see: it
            # pads a short row with id -1 and zeros itself.
            rows = [
                topk.search_kernel(
                    sims[r : r + 1],
                    np.where(allowed[r], ids, -1),
                    self.actions,
                    self.q,
                    self.keys,
                    k,
                    float(tau),
                    self.num_actions,
                )
                for r in range(b)
            ]
            picked = SearchResult(*(rows[0] if b == 1 else [np.concatenate(c) for c in zip(*rows)]))
            return _trimmed(picked, np.count_nonzero(picked.ids >= 0, axis=1))
        sims = np.where(allowed, unit_rows(queries) @ self.unit_t[:, :high], np.float32(-np.inf))
        rows_ = np.arange(b)[:, None]
        part = np.argpartition(-sims, k - 1, axis=1)[:, :k] if k < high else np.broadcast_to(np.arange(high), (b, high))
        top, part_ids = sims[rows_, part], ids[part]
        order = np.lexsort((part_ids, -top), axis=1)
        slots, top, sel_ids = part[rows_, order], top[rows_, order], part_ids[rows_, order]
        valid = np.isfinite(top)  # -inf: a slot the row may not see, picked to fill k
        count = np.count_nonzero(valid, axis=1)
        # Only a row that filled all k columns can have left a tie outside them.
        kth = np.where((count == k)[:, None], top[:, -1:], np.float32(np.inf))
        slots, top, sel_ids = self._settle_boundary_ties(sims, slots, top, sel_ids, k, kth)
        top = np.where(valid, top, np.float32(0.0))
        z = np.where(valid, (top - top[:, :1]) / np.float32(tau), np.float32(0.0))
        e = np.where(valid, np.exp(z), np.float32(0.0))
        total = e.sum(axis=1, keepdims=True)
        weights = (e / np.where(total > 0, total, 1)).astype(np.float32)
        slots = np.where(valid, slots, 0)
        actions = np.where(valid, self.actions[slots], 0)
        q = np.where(valid, self.q[slots], np.float32(0.0))
        pooled_key = np.einsum("bk,bkd->bd", weights, self.keys[slots])
        flat = (np.arange(b)[:, None] * self.num_actions + actions).ravel()
        hist = np.bincount(flat, weights=weights.ravel(), minlength=b * self.num_actions)
        result = SearchResult(
            ids=np.where(valid, sel_ids, -1),
            similarities=top.astype(np.float32),
            weights=weights,
            actions=actions,
            q=q.astype(np.float32),
            slots=slots,
            pooled_key=pooled_key.astype(np.float32),
            pooled_action_hist=hist.reshape(b, self.num_actions).astype(np.float32),
            pooled_q=(weights * q).sum(axis=1).astype(np.float32),
        )
        return _trimmed(result, count)

    def _settle_boundary_ties(
        self,
        sims: np.ndarray,
        slots: np.ndarray,
        top: np.ndarray,
        ids: np.ndarray,
        k: int,
        kth: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """argpartition picks arbitrarily among rows tied with the k-th value; pick by id instead."""
        kth = top[:, -1:] if kth is None else kth
        tied_rows = np.flatnonzero((sims >= kth).sum(axis=1) > k)
        if tied_rows.size == 0:
            return slots, top, ids
        slots, top, ids = slots.copy(), top.copy(), ids.copy()
        for r in tied_rows:
            cand = np.flatnonzero(sims[r] >= kth[r, 0])
            pick = cand[np.lexsort((self.ids[cand], -sims[r, cand]))[:k]]
            slots[r], top[r], ids[r] = pick, sims[r, pick], self.ids[pick]
        return slots, top, ids

    def _empty(self, b: int) -> SearchResult:
        z2 = np.zeros((b, 0), np.float32)
        zi = np.zeros((b, 0), np.int64)
        return SearchResult(
            ids=zi,
            similarities=z2,
            weights=z2,
            actions=zi,
            q=z2,
            slots=zi,
            pooled_key=np.zeros((b, self.dim), np.float32),
            pooled_action_hist=np.zeros((b, self.num_actions), np.float32),
            pooled_q=np.zeros(b, np.float32),
        )


def _trimmed(result: SearchResult, found: np.ndarray) -> SearchResult:
    """`result` with its per-entry columns cut to the longest row, and `found` set."""
    found = found.astype(np.int64)
    width = int(found.max())
    if width < result.ids.shape[1]:
        cut = {
            name: np.ascontiguousarray(getattr(result, name)[:, :width])
            for name in ("ids", "similarities", "weights", "actions", "q", "slots")
        }
        return replace(result, **cut, found=found)
    return replace(result, found=found)
