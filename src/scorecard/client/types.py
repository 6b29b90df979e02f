"""What the client returns: the wire models, plus `Retrieval`, a batched array view of a query."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from scorecard.service.schemas import (
    BufferConfig,
    BufferStats,
    Entry,
    EntryPage,
    RekeyResponse,
    Scene,
    StoreResponse,
)

from ._exceptions import ScorecardError


@dataclass(frozen=True)
class Retrieval:
    """Top-K per query as (B, k) arrays, best first, plus the pooled features.

    `k` here is min(requested k, buffer size); an empty buffer gives k = 0 and all-zero pooled
    features (the paper's "context = 0"). `weights` is the paper's alpha.

    With `near`, a row may find fewer entries: `found[i]` says how many row i holds, and `k` is
    the largest count. A short row is padded at the end with id -1 and zeros (similarity, weight,
    action, q, key and state rows), and its weights and pooled features cover what it found; a
    row that found nothing has all-zero pooled features. Mask with `valid` (or `found`).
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
    found: np.ndarray = None  # type: ignore[assignment]  # (B,) int64; None given: k for every row

    def __post_init__(self) -> None:
        if self.found is None:
            object.__setattr__(self, "found", np.full(self.ids.shape[0], self.ids.shape[1], np.int64))

    @property
    def batch_size(self) -> int:
        return self.ids.shape[0]

    @property
    def k(self) -> int:
        return self.ids.shape[1]

    @property
    def valid(self) -> np.ndarray:
        """(B, k) bool: True where a column holds an entry, False for padding."""
        return np.arange(self.k)[None, :] < self.found[:, None]

    @classmethod
    def from_payload(cls, data: Any) -> Retrieval:
        """Arrays straight from a decoded query answer (msgpack or JSON), the hot path of every
        query. Validating the `QueryResponse` model row by row first cost 2-3x more at batch 64;
        the shape checks here stand in for it. A malformed answer raises `ScorecardError`."""
        try:
            rows, pooled = data["results"], data["pooled"]
            pooled_key = _matrix(pooled["key"], np.float32, "pooled.key")
            b, dim = pooled_key.shape
            hist = _matrix(pooled["action_hist"], np.float32, "pooled.action_hist")
            pooled_q = np.asarray(pooled["q"], np.float32)
            if len(rows) != b or hist.shape[0] != b or pooled_q.shape != (b,):
                raise ValueError(f"{len(rows)} result rows for {b} pooled rows")
            lengths = [len(r["ids"]) for r in rows]
            if b and min(lengths) != max(lengths):
                return cls._from_short_rows(rows, lengths, pooled_key, hist, pooled_q)
            ids = _matrix([r["ids"] for r in rows], np.int64, "ids", b)
            k = ids.shape[1]

            def column(name: str, dtype: type, tail: tuple[int, ...] | None = ()) -> np.ndarray:
                """(B, k, *tail) from the rows; tail None: one trailing axis of any size (states)."""
                if k == 0:
                    return np.zeros((b, 0, *(tail if tail is not None else (0,))), dtype)
                out: np.ndarray = np.array([r[name] for r in rows], dtype)
                ndim = 3 if tail is None else 2 + len(tail)
                if out.ndim != ndim or out.shape[:2] != (b, k) or (tail and out.shape[2:] != tail):
                    raise ValueError(f"`{name}` has shape {out.shape}, expected (B, k) = {(b, k)} and {ndim} axes")
                return out

            has_keys = b > 0 and rows[0].get("keys") is not None
            has_states = b > 0 and rows[0].get("states") is not None
            return cls(
                ids=ids,
                similarities=column("similarities", np.float32),
                weights=column("weights", np.float32),
                actions=column("actions", np.int64),
                q=column("q", np.float32),
                pooled_key=pooled_key,
                pooled_action_hist=hist,
                pooled_q=pooled_q,
                keys=column("keys", np.float32, (dim,)) if has_keys else None,
                states=column("states", np.float32, None) if has_states else None,
            )
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            raise ScorecardError(f"malformed query response from the server: {exc}") from None

    @classmethod
    def _from_short_rows(cls, rows: list[Any], lengths: list[int], pooled_key: np.ndarray, hist: np.ndarray,
                         pooled_q: np.ndarray) -> Retrieval:  # fmt: skip
        """Rows of different lengths (a `near` answer), padded to the longest as documented above."""
        b, dim, k = len(rows), pooled_key.shape[1], max(lengths)

        def column(name: str, dtype: type, fill: int = 0, tail: tuple[int, ...] = ()) -> np.ndarray:
            out: np.ndarray = np.full((b, k, *tail), fill, dtype)
            for i, (row, n) in enumerate(zip(rows, lengths)):
                value: np.ndarray = np.asarray(row[name], dtype)
                if n == 0 and value.size == 0:
                    continue
                if value.shape != (n, *tail):
                    raise ValueError(f"`{name}` of row {i} has shape {value.shape}, expected {(n, *tail)}")
                out[i, :n] = value
            return out

        first = next((r for r, n in zip(rows, lengths) if n), rows[0])  # a row with entries gives state_dim
        has_keys, has_states = rows[0].get("keys") is not None, rows[0].get("states") is not None
        state_tail = (np.asarray(first["states"]).shape[-1],) if has_states else ()
        return cls(
            ids=column("ids", np.int64, fill=-1), similarities=column("similarities", np.float32),
            weights=column("weights", np.float32), actions=column("actions", np.int64),
            q=column("q", np.float32), pooled_key=pooled_key, pooled_action_hist=hist, pooled_q=pooled_q,
            keys=column("keys", np.float32, tail=(dim,)) if has_keys else None,
            states=column("states", np.float32, tail=state_tail) if has_states else None,
            found=np.asarray(lengths, np.int64),
        )  # fmt: skip


def _matrix(value: Any, dtype: type, name: str, rows: int | None = None) -> np.ndarray:
    out: np.ndarray = np.asarray(value, dtype)
    if out.ndim != 2:
        raise ValueError(f"`{name}` is not a matrix (shape {out.shape})")
    if rows is not None and out.shape[0] != rows:
        raise ValueError(f"`{name}` has {out.shape[0]} rows, expected {rows}")
    return out


__all__ = [
    "BufferConfig", "BufferStats", "Entry", "EntryPage", "RekeyResponse", "Retrieval", "Scene", "StoreResponse",
]  # fmt: skip
