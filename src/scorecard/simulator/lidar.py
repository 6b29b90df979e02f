"""Batched 2D LiDAR: analytic ray casts against boxes (slab test) and circles, all worlds at once.

Geometry is the same array of boxes/circles that pymunk collides with. Padding boxes sit far
away and padding circles have negative radius, so worlds with fewer obstacles cost nothing special.
"""

from __future__ import annotations

import numpy as np

from . import kernels

FAR = 1e6


def beam_angles(n: int) -> np.ndarray:
    """Beam 0 straight ahead, counter-clockwise, evenly over 360 degrees."""
    return np.arange(n) * (2 * np.pi / n)


def cast_boxes(origin: np.ndarray, dirs: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Ranges (W, R) from origins (W, 2) along unit dirs (W, R, 2) to boxes (W, B, 4); inf = miss."""
    dx = dirs[..., 0:1]
    dy = dirs[..., 1:2]
    inv_x = 1.0 / np.where(np.abs(dx) < 1e-12, 1e-12, dx)
    inv_y = 1.0 / np.where(np.abs(dy) < 1e-12, 1e-12, dy)
    ox = origin[:, None, 0:1]
    oy = origin[:, None, 1:2]
    b = boxes[:, None, :, :]
    t1 = (b[..., 0] - ox) * inv_x
    t2 = (b[..., 2] - ox) * inv_x
    t3 = (b[..., 1] - oy) * inv_y
    t4 = (b[..., 3] - oy) * inv_y
    t_near = np.maximum(np.minimum(t1, t2), np.minimum(t3, t4))
    t_far = np.minimum(np.maximum(t1, t2), np.maximum(t3, t4))
    hit = (t_far >= t_near) & (t_far >= 0.0)
    t = np.where(hit, np.maximum(t_near, 0.0), np.inf)
    return t.min(-1) if t.shape[-1] else np.full(dirs.shape[:2], np.inf)


def cast_circles(origin: np.ndarray, dirs: np.ndarray, circles: np.ndarray) -> np.ndarray:
    """Ranges (W, R) to circles (W, C, 3) [cx, cy, r]; r <= 0 marks padding; inf = miss."""
    if circles.shape[1] == 0:
        return np.full(dirs.shape[:2], np.inf)
    oc = circles[:, None, :, :2] - origin[:, None, None, :]  # (W, 1, C, 2)
    bproj = oc[..., 0] * dirs[..., 0:1] + oc[..., 1] * dirs[..., 1:2]  # (W, R, C)
    r = circles[:, None, :, 2]
    c2 = (oc**2).sum(-1) - r * r
    disc = bproj * bproj - c2
    sq = np.sqrt(np.maximum(disc, 0.0))
    t = bproj - sq
    t = np.where(c2 < 0, 0.0, t)  # origin inside the circle
    ok = (disc >= 0) & (bproj + sq >= 0) & (r > 0)
    return np.where(ok, t, np.inf).min(-1)


def nearest_boxes(origin: np.ndarray, boxes: np.ndarray, k: int) -> np.ndarray:
    """The k boxes closest to each origin, (W, k, 4): culls geometry a ray cannot reach first."""
    if boxes.shape[1] <= k:
        return boxes
    qx = np.maximum(boxes[..., 0] - origin[:, None, 0], origin[:, None, 0] - boxes[..., 2])
    qy = np.maximum(boxes[..., 1] - origin[:, None, 1], origin[:, None, 1] - boxes[..., 3])
    d = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
    idx = np.argpartition(d, k - 1, axis=1)[:, :k]
    return np.take_along_axis(boxes, idx[..., None], 1)


def scan(
    origin: np.ndarray,
    heading: np.ndarray,
    n_beams: int,
    max_range: float,
    boxes: np.ndarray,
    static_circles: np.ndarray,
    people: np.ndarray,
    use_numba: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Full scan (W, R) clipped to max_range, and the walls-only scan (for person visibility).

    Boxes beyond max_range of a robot are culled first: per world, only boxes whose distance is
    below max_range take part (padded to the largest such count among worlds).
    """
    if kernels.HAVE_NUMBA and use_numba:
        W = len(origin)
        full = np.empty((W, n_beams))
        walls = np.empty((W, n_beams))
        kernels.lidar_kernel(
            np.ascontiguousarray(origin, np.float64),
            np.ascontiguousarray(heading, np.float64),
            n_beams,
            float(max_range),
            np.ascontiguousarray(boxes, np.float64),
            np.ascontiguousarray(static_circles, np.float64),
            np.ascontiguousarray(people, np.float64),
            full,
            walls,
        )
        return full, walls
    ang = heading[:, None] + beam_angles(n_beams)[None, :]
    dirs = np.stack([np.cos(ang), np.sin(ang)], -1)
    if boxes.shape[1]:
        qx = np.maximum(boxes[..., 0] - origin[:, None, 0], origin[:, None, 0] - boxes[..., 2])
        qy = np.maximum(boxes[..., 1] - origin[:, None, 1], origin[:, None, 1] - boxes[..., 3])
        near = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) < max_range
        k = int(near.sum(1).max())
        if 0 < k < boxes.shape[1]:
            key = np.where(near, 0, 1)
            idx = np.argsort(key, axis=1, kind="stable")[:, :k]
            boxes = np.take_along_axis(boxes, idx[..., None], 1)
            keep = np.take_along_axis(near, idx, 1)
            boxes = np.where(keep[..., None], boxes, FAR)
    walls = np.minimum(cast_boxes(origin, dirs, boxes), cast_circles(origin, dirs, static_circles))
    full = np.minimum(walls, cast_circles(origin, dirs, people))
    return np.minimum(full, max_range), np.minimum(walls, max_range)
