"""Does retrieval find an entry's own place on a site? The measurement behind the site memory's
retrieval design (`studies/site_memory.py neighbours`), on the entries a shared-buffer site job
returns with `keep_entries` (`scorecard.trainer.memory.site_deploy.run_site_job`).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def site_neighbours(entries: list[dict[str, Any]], k: int = 5, radius: float = 2.0) -> dict[str, Any]:
    """Does retrieval find an entry's own place? For every buffer entry (the `keep_entries` rows
    of a shared arm: one buffer per site), its k nearest entries from *other episodes*, under three
    retrievals: keys alone over every site's entries pooled in one buffer (the paper's buffer);
    keys alone within the entry's own site buffer; and the site buffer's `near` filter (keys
    among the entries within `radius` metres). For each: the share of neighbours on the same
    site and within `radius` metres of the entry, and how many neighbours a query finds."""
    keys = np.asarray([e["key"] for e in entries], np.float64)
    keys /= np.maximum(np.linalg.norm(keys, axis=1, keepdims=True), 1e-12)
    pos = np.asarray([e["position"] for e in entries], np.float64)
    site = np.asarray([e["site"] for e in entries])
    episode = np.asarray([f"{e['site']}/{e['episode']}" for e in entries])
    other = episode[:, None] != episode[None, :]
    same_site = site[:, None] == site[None, :]
    near = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1) <= radius
    sims = keys @ keys.T

    def measure(allowed: np.ndarray) -> dict[str, float]:
        scored = np.where(allowed, sims, -np.inf)
        top = np.argsort(-scored, axis=1, kind="stable")[:, :k]
        found = np.take_along_axis(allowed, top, axis=1)
        n = found.sum(1)
        hit_site = (np.take_along_axis(same_site, top, axis=1) & found).sum(1)
        hit_near = (np.take_along_axis(same_site & near, top, axis=1) & found).sum(1)
        has = n > 0
        return {
            "same_site": float(hit_site[has].sum() / max(n[has].sum(), 1)),
            "same_site_within_radius": float(hit_near[has].sum() / max(n[has].sum(), 1)),
            "mean_found": float(n.mean()),
            "found_any": float(has.mean()),
            "found_k": float((n == k).mean()),
        }

    return {
        "entries": len(entries),
        "sites": int(len(set(site.tolist()))),
        "k": k,
        "radius": radius,
        "pooled_keys": measure(other),
        "site_buffer_keys": measure(other & same_site),
        "site_buffer_near": measure(other & same_site & near),
        "chance_within_radius": float((other & same_site & near).sum() / max((other & same_site).sum(), 1)),
    }
