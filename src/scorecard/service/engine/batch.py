"""A validated, columnar batch of entries to store.

Both doors into the engine build one: the HTTP layer from the wire schema, the embedded client
from numpy columns. Validation happens here, once, against the buffer's config, before anything
is written, so a batch with one bad entry changes nothing.
"""

from __future__ import annotations

import itertools
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ValidationError

from ..schemas import (
    INT64_MAX,
    LABEL_PATTERN,
    MAX_META_BYTES,
    MAX_STORE_BATCH,
    SCENE_VERSION,
    SCENE_VERSIONS,
    EntryColumns,
    EntryIn,
    Scene,
)
from .errors import InvalidInput

_LABEL = re.compile(LABEL_PATTERN)


@dataclass
class EntryBatch:
    keys: np.ndarray  # (B, dim) float32
    actions: np.ndarray  # (B,) int64
    q: np.ndarray  # (B,) float32
    advantages: list[float | None]
    sources: list[str]
    agent_ids: list[str | None]
    episode_ids: list[str | None]
    steps: list[int | None]
    states: list[np.ndarray | None]
    metas: list[str | None]  # JSON text, already size-checked
    positions: np.ndarray  # (B, 2) float64, NaN for an entry without a position

    def __len__(self) -> int:
        return len(self.actions)

    @classmethod
    def from_entries(cls, entries: Sequence[EntryIn], dim: int) -> EntryBatch:
        if not entries:
            raise InvalidInput("a store batch needs at least one entry", field="entries")
        for i, e in enumerate(entries):
            if e.key.shape != (dim,):
                raise InvalidInput(f"key has {e.key.shape[0]} values, the buffer's dim is {dim}", f"entries[{i}].key")
        return cls.from_columns(
            keys=np.stack([e.key for e in entries]),
            actions=[e.action for e in entries],
            q=[e.q for e in entries],
            advantages=[e.advantage for e in entries],
            sources=[e.source for e in entries],
            agent_ids=[e.agent_id for e in entries],
            episode_ids=[e.episode_id for e in entries],
            steps=[e.step for e in entries],
            states=[e.state for e in entries],
            metas=[e.meta for e in entries],
            positions=[e.position for e in entries],
        )

    @classmethod
    def from_request(cls, entries: Sequence[EntryIn] | None, columns: EntryColumns | None, dim: int) -> EntryBatch:
        """A store request's batch, from whichever of its two forms it carries (exactly one)."""
        if entries is not None and columns is not None:
            raise InvalidInput("give either 'entries' or 'columns', not both", field="columns")
        if columns is not None:
            return cls.from_wire_columns(columns)
        if entries is None:
            raise InvalidInput("a store batch needs 'entries' (or 'columns')", field="entries")
        return cls.from_entries(entries, dim)

    @classmethod
    def from_wire_columns(cls, columns: EntryColumns) -> EntryBatch:
        """The wire's columnar form: the same checks as `from_columns`, errors naming entries[i]."""
        return cls.from_columns(
            keys=columns.key, actions=columns.action, q=columns.q, advantages=columns.advantage,
            sources=columns.source, agent_ids=columns.agent_id, episode_ids=columns.episode_id,
            steps=columns.step, states=columns.state, metas=columns.meta, positions=columns.position,
        )  # fmt: skip

    @classmethod
    def from_columns(
        cls,
        keys: Any,
        actions: Any,
        q: Any,
        advantages: Sequence[float | None] | np.ndarray | None = None,
        sources: Sequence[str] | str = "train",
        agent_ids: Sequence[str | None] | str | None = None,
        episode_ids: Sequence[str | None] | str | None = None,
        steps: Sequence[int | None] | np.ndarray | None = None,
        states: Sequence[np.ndarray | None] | np.ndarray | None = None,
        metas: Sequence[dict[str, Any] | None] | None = None,
        positions: Sequence[Any] | np.ndarray | None = None,
    ) -> EntryBatch:
        keys = float_matrix(keys, "keys")
        n = keys.shape[0]
        if n == 0:
            raise InvalidInput("a store batch needs at least one entry", field="entries")
        if n > MAX_STORE_BATCH:
            raise InvalidInput(f"{n} entries in one batch; the limit is {MAX_STORE_BATCH}", field="entries")
        actions_arr = np.asarray(actions)
        if actions_arr.shape != (n,) or not np.issubdtype(actions_arr.dtype, np.integer):
            if actions_arr.shape == (n,) and np.issubdtype(actions_arr.dtype, np.floating):
                if np.all(np.isfinite(actions_arr)) and np.all(actions_arr == np.round(actions_arr)):
                    actions_arr = actions_arr.astype(np.int64)
                else:
                    raise InvalidInput("actions must be integers", field="entries.action")
            else:
                raise InvalidInput(f"expected {n} integer actions, got shape {actions_arr.shape}", "entries.action")
        q_arr = np.asarray(q, dtype=np.float64)
        if q_arr.shape != (n,):
            raise InvalidInput(f"expected {n} q values, got shape {q_arr.shape}", field="entries.q")
        return cls(
            keys=keys,
            actions=actions_arr.astype(np.int64),
            q=q_arr,  # range-checked in validate(), kept float64 until then for exact messages
            advantages=_optional_floats(advantages, n, "advantage"),
            sources=_labels(sources, n, "source", required=True),
            agent_ids=_labels(agent_ids, n, "agent_id"),
            episode_ids=_labels(episode_ids, n, "episode_id"),
            steps=_optional_steps(steps, n),
            states=_optional_vectors(states, n),
            metas=_metas(metas, n),
            positions=_optional_positions(positions, n),
        )

    def validate(self, dim: int, num_actions: int, state_dim: int | None) -> None:
        """Raise InvalidInput naming the first bad entry; called before any write."""
        if self.keys.shape[1] != dim:
            raise InvalidInput(f"keys have {self.keys.shape[1]} values, the buffer's dim is {dim}", "entries[0].key")
        bad = np.flatnonzero(~np.isfinite(self.keys).all(axis=1))
        if bad.size:
            raise InvalidInput("key contains NaN or infinite values", f"entries[{bad[0]}].key")
        bad = np.flatnonzero((self.actions < 0) | (self.actions >= num_actions))
        if bad.size:
            raise InvalidInput(
                f"action {self.actions[bad[0]]} is outside [0, {num_actions})", f"entries[{bad[0]}].action"
            )
        bad = np.flatnonzero(~np.isfinite(self.q) | (self.q < -1.0) | (self.q > 1.0))
        if bad.size:
            raise InvalidInput(f"q {self.q[bad[0]]} is outside [-1, 1]", f"entries[{bad[0]}].q")
        self.q = self.q.astype(np.float32)
        lengths = set()
        for i, s in enumerate(self.states):
            if s is None:
                continue
            if state_dim is not None and s.shape[0] != state_dim:
                raise InvalidInput(
                    f"state has {s.shape[0]} values, the buffer's state_dim is {state_dim}", f"entries[{i}].state"
                )
            lengths.add(s.shape[0])
        if len(lengths) > 1:
            raise InvalidInput(f"states in one batch differ in length: {sorted(lengths)}", "entries.state")


def float_matrix(value: Any, field: str) -> np.ndarray:
    """A 2-D float32 array (one vector becomes one row), or InvalidInput naming `field`."""
    try:
        array = np.asarray(value, dtype=np.float32)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"expected a matrix of numbers ({exc})", field=field) from None
    if array.ndim == 1:
        array = array[None, :]
    if array.ndim != 2:
        raise InvalidInput(f"expected a 2-D array, got shape {array.shape}", field=field)
    return np.ascontiguousarray(array)


def _broadcast(value: Any, n: int, field: str) -> list[Any]:
    if value is None or isinstance(value, str):
        return [value] * n
    items = list(value)
    if len(items) != n:
        raise InvalidInput(f"expected {n} values, got {len(items)}", field=f"entries.{field}")
    return items


def _labels(value: Any, n: int, field: str, required: bool = False) -> list[Any]:
    items = _broadcast(value, n, field)
    for i, item in enumerate(items):
        if item is None and not required:
            continue
        if not isinstance(item, str) or not _LABEL.fullmatch(item):  # fullmatch: no trailing newline
            raise InvalidInput(
                f"{field} {item!r} must be 1-128 characters of letters, digits and _.:-/@", f"entries[{i}].{field}"
            )
    return items


def _optional_floats(value: Any, n: int, field: str) -> list[float | None]:
    items = _broadcast(value, n, field)
    out: list[float | None] = []
    for i, item in enumerate(items):
        if item is None:
            out.append(None)
            continue
        f = float(item)
        if not np.isfinite(f):
            raise InvalidInput(f"{field} must be finite", field=f"entries[{i}].{field}")
        out.append(f)
    return out


def _optional_steps(value: Any, n: int) -> list[int | None]:
    items = _broadcast(value, n, "step")
    out: list[int | None] = []
    for i, item in enumerate(items):
        if item is None:
            out.append(None)
        elif isinstance(item, (int, np.integer)) and not isinstance(item, bool) and 0 <= item <= INT64_MAX:
            out.append(int(item))
        else:
            raise InvalidInput(f"step {item!r} must be a non-negative integer", field=f"entries[{i}].step")
    return out


def _optional_vectors(value: Any, n: int) -> list[np.ndarray | None]:
    if value is None:
        return [None] * n
    if isinstance(value, np.ndarray) and value.ndim == 2:
        value = list(value)
    items = _broadcast(value, n, "state")
    out: list[np.ndarray | None] = []
    for i, item in enumerate(items):
        if item is None:
            out.append(None)
            continue
        array = np.asarray(item, dtype=np.float32)
        if array.ndim != 1 or array.size == 0:
            raise InvalidInput(f"state must be a non-empty vector, got shape {array.shape}", f"entries[{i}].state")
        if not np.isfinite(array).all():
            raise InvalidInput("state contains NaN or infinite values", field=f"entries[{i}].state")
        out.append(array)
    return out


def _optional_positions(value: Any, n: int) -> np.ndarray:
    """(n, 2) float64 from a (n, 2) array or one [x, y] (or None) per row; NaN marks none."""
    out = np.full((n, 2), np.nan)
    if value is None:
        return out
    if isinstance(value, np.ndarray) and value.ndim == 2:
        if value.shape != (n, 2):
            raise InvalidInput(f"expected {n} positions [x, y], got shape {value.shape}", field="entries.position")
        if not np.issubdtype(value.dtype, np.number) or np.issubdtype(value.dtype, np.complexfloating):
            raise InvalidInput(f"positions must be numbers, got dtype {value.dtype}", field="entries.position")
        out[:] = value
        bad = np.flatnonzero(~np.isfinite(out).all(axis=1))
        if bad.size:
            raise InvalidInput("position contains NaN or infinite values", field=f"entries[{bad[0]}].position")
        return out
    if isinstance(value, list) and len(value) == n and all(type(p) is list and len(p) == 2 for p in value):
        # The wire's usual form, [[x, y], ...] of plain numbers: one conversion, not one per row.
        if set(map(type, itertools.chain.from_iterable(value))) <= {int, float}:
            try:
                out[:] = value
            except OverflowError:  # an int beyond float64: the row loop below names it
                pass
            else:
                bad = np.flatnonzero(~np.isfinite(out).all(axis=1))
                if bad.size:
                    raise InvalidInput("position contains NaN or infinite values", f"entries[{bad[0]}].position")
                return out
    items = _broadcast(value, n, "position")
    for i, item in enumerate(items):
        if item is None:
            continue
        where = f"entries[{i}].position"
        if isinstance(item, np.ndarray):
            if not np.issubdtype(item.dtype, np.number) or np.issubdtype(item.dtype, np.complexfloating):
                raise InvalidInput(f"position must be two numbers [x, y], got dtype {item.dtype}", where)
            item = item.tolist()
        # As on the wire: numbers only, not booleans or numeric strings.
        if (
            not isinstance(item, (list, tuple))
            or len(item) != 2
            or not all(
                isinstance(c, (int, float, np.integer, np.floating)) and not isinstance(c, (bool, np.bool_))
                for c in item
            )
        ):
            raise InvalidInput(f"position must be two numbers [x, y], got {_short(item)}", where)
        try:
            out[i] = (float(item[0]), float(item[1]))
        except OverflowError:  # an int beyond float64
            raise InvalidInput("position is out of range", where) from None
        if not np.isfinite(out[i]).all():
            raise InvalidInput("position contains NaN or infinite values", where)
    return out


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _metas(value: Any, n: int) -> list[str | None]:
    items = _broadcast(value, n, "meta")
    out: list[str | None] = []
    for i, item in enumerate(items):
        if item is None:
            out.append(None)
            continue
        if not isinstance(item, dict):
            raise InvalidInput("meta must be a JSON object", field=f"entries[{i}].meta")
        if "scene" in item:
            _check_scene(item["scene"], f"entries[{i}].meta.scene")
        try:
            text = json.dumps(item, separators=(",", ":"), allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"meta is not JSON-serialisable: {exc}", field=f"entries[{i}].meta") from None
        if len(text.encode()) > MAX_META_BYTES:
            raise InvalidInput(f"meta is larger than {MAX_META_BYTES} bytes", field=f"entries[{i}].meta")
        out.append(text)
    return out


def _check_scene(scene: Any, field: str) -> None:
    """A scene snapshot must match its documented version, so the console can draw it."""
    if not isinstance(scene, dict):
        raise InvalidInput("a scene must be a JSON object", field=field)
    version = scene.get("version", SCENE_VERSION)
    if isinstance(version, bool) or version not in SCENE_VERSIONS:
        known = " and ".join(map(str, SCENE_VERSIONS))
        raise InvalidInput(f"scene version {version!r} is unknown here (this service knows {known})",
                           field=f"{field}.version")  # fmt: skip
    try:
        Scene.model_validate(scene)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(f"[{p}]" if isinstance(p, int) else str(p) for p in first["loc"]).replace(".[", "[")
        raise InvalidInput(f"{first['msg']}", field=f"{field}.{where}" if where else field) from None
