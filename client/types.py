"""What the client returns: the wire models, plus `Retrieval`, a batched array view of a query."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scorecard.service.schemas import (
    BufferConfig,
    BufferStats,
    Entry,
    EntryPage,
    QueryResponse,
    RekeyResponse,
    StoreResponse,
)


@dataclass(frozen=True)
class Retrieval:
    """Top-K per query as (B, k) arrays, best first, plus the pooled features.

    `k` here is min(requested k, buffer size); an empty buffer gives k = 0 and all-zero pooled
    features (the paper's "context = 0"). `weights` is the paper's alpha.
    """

    ids: np.ndarray  # (B, k) int64
    similarities: np.ndarray  # (B, k) float32
    weights: np.ndarray  # (B, k) float32
    actions: np.ndarray  # (B, k) int64
    q: np.ndarray  # (B, k) float32
    pooled_key: np.ndarray  # (B, dim)
    pooled_action_hist: np.ndarray  # (B, num_actions)
    pooled_q: np.ndarray  # (B,)
    keys: np.ndarray | None = None  # (B, k, dim) when asked
    states: np.ndarray | None = None  # (B, k, state_dim) when asked

    @property
    def batch_size(self) -> int:
        return self.ids.shape[0]

    @property
    def k(self) -> int:
        return self.ids.shape[1]

    @classmethod
    def from_wire(cls, response: QueryResponse) -> Retrieval:
        rows = response.results
        b = len(rows)
        k = len(rows[0].ids) if rows else 0

        def stack(values: list[np.ndarray], dtype: type, tail: tuple[int, ...] = ()) -> np.ndarray:
            if not values or k == 0:
                return np.zeros((b, k, *tail), dtype)
            return np.stack([np.asarray(v, dtype) for v in values])

        keys = states = None
        if rows and rows[0].keys is not None:
            keys = stack([r.keys for r in rows], np.float32, (response.pooled.key.shape[1],))
        if rows and rows[0].states is not None:
            states = stack([r.states for r in rows], np.float32, (0,))
        return cls(
            ids=stack([np.asarray(r.ids) for r in rows], np.int64),
            similarities=stack([r.similarities for r in rows], np.float32),
            weights=stack([r.weights for r in rows], np.float32),
            actions=stack([np.asarray(r.actions) for r in rows], np.int64),
            q=stack([r.q for r in rows], np.float32),
            pooled_key=np.asarray(response.pooled.key, np.float32),
            pooled_action_hist=np.asarray(response.pooled.action_hist, np.float32),
            pooled_q=np.asarray(response.pooled.q, np.float32),
            keys=keys,
            states=states,
        )


__all__ = [
    "BufferConfig", "BufferStats", "Entry", "EntryPage", "RekeyResponse", "Retrieval", "StoreResponse",
]  # fmt: skip
