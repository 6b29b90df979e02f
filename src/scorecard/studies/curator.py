"""A curator's relabelling through the SDK: the same service call (PATCH of an entry's q) that
a human curator's console makes, each one kept in the entry's audit history, and the exact
restore of the labels it replaced.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from scorecard.client import MemoryClient


def relabel_entries(client: MemoryClient, buffer: str, ids: Iterable[int], q: float, reason: str) -> dict[int, float]:
    """Set q of every entry in `ids`; returns each entry's label before, as the service kept it
    (its audit history's old_q), for `restore_labels`."""
    if not (math.isfinite(q) and -1.0 <= q <= 1.0):
        raise ValueError(f"a label must lie in [-1, 1], got {q!r}")
    before = {}
    for entry_id in sorted(set(int(i) for i in ids)):
        entry = client.relabel(buffer, entry_id, q, reason=reason)
        before[entry_id] = entry.history[-1].old_q
    return before


def restore_labels(client: MemoryClient, buffer: str, before: dict[int, float], reason: str = "restore") -> int:
    """Put back the labels `relabel_entries` replaced; returns how many entries it touched."""
    for entry_id, q in before.items():
        client.relabel(buffer, entry_id, q, reason=reason)
    return len(before)


def current_labels(client: MemoryClient, buffer: str, ids: Iterable[int]) -> dict[int, float]:
    wanted = set(int(i) for i in ids)
    return {e.id: e.q for e in client.iter_entries(buffer) if e.id in wanted}


def nearest_person_in_scene(meta: dict[str, Any] | None) -> float:
    """Distance (m, centre to centre) from the robot to the nearest person of an entry's scene
    snapshot (`meta["scene"]`, robot frame); inf without people or without a scene."""
    people = ((meta or {}).get("scene") or {}).get("people") or []
    return min((math.hypot(p["x"], p["y"]) for p in people), default=math.inf)


def entries_near_people(client: MemoryClient, buffer: str, near: float) -> list[int]:
    """Ids of the entries whose own scene shows a person within `near` metres."""
    return [e.id for e in client.iter_entries(buffer) if nearest_person_in_scene(e.meta) <= near]
