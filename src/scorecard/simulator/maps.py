"""Seeded indoor map generation: rooms, corridors, open halls; static geometry + navigable grids.

A map is a list of axis-aligned boxes and circles (pillars). The same geometry feeds pymunk (collision
shapes), the LiDAR (analytic ray casts) and the navigable grid (exact signed distance at cell
centres), so the three can never disagree.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

if TYPE_CHECKING:
    from .site import SiteFacts

WALL = 0.15  # wall thickness, m
DOOR = (0.8, 1.2)  # narrow doorways: 0.1-0.3 m of margin each side of a 0.6 m robot
FAMILIES = ("rooms", "corridors", "open")


@dataclass
class Map:
    """Static world geometry in metres, origin at the lower-left corner, y up."""

    width: float
    height: float
    boxes: np.ndarray  # (B, 4) [x0, y0, x1, y1]
    circles: np.ndarray  # (C, 3) [cx, cy, r]
    family: str = "open"
    seed: int = 0
    resolution: float = 0.1
    # Glass panes (G, 4) boxes: walls for the robot's body, the crowd and the navigable grid, but
    # not for the LiDAR (site facts, src/scorecard/simulator/site.py); empty on a plain map.
    glass: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    site: SiteFacts | None = field(default=None, repr=False)  # the site facts of a map with them
    _clearance: np.ndarray | None = field(default=None, repr=False)
    # radius -> (the clearance grid it was computed from, navigable mask): episode sampling and
    # goal fields ask for the same mask at every episode start.
    _navigable: dict = field(default_factory=dict, repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape (rows = y, cols = x)."""
        return int(np.ceil(self.height / self.resolution)), int(np.ceil(self.width / self.resolution))

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        ny, nx = self.shape
        xs = (np.arange(nx) + 0.5) * self.resolution
        ys = (np.arange(ny) + 0.5) * self.resolution
        return xs, ys

    @property
    def clearance(self) -> np.ndarray:
        """Signed distance from each cell centre to the nearest obstacle surface (m, <0 inside)."""
        if self._clearance is None:
            xs, ys = self.cell_centers()
            gx, gy = np.meshgrid(xs, ys)
            solid = self.boxes if not len(self.glass) else np.vstack([self.boxes, self.glass])
            self._clearance = (
                signed_distance(np.stack([gx.ravel(), gy.ravel()], 1), solid, self.circles)
                .reshape(gx.shape)
                .astype(np.float32)
            )
        return self._clearance

    def navigable(self, radius: float) -> np.ndarray:
        """Cells where a disc of `radius` fits, restricted to the largest connected component.

        Cached per radius (read-only); a new clearance grid (clutter added) invalidates it."""
        clearance = self.clearance
        hit = self._navigable.get(radius)
        if hit is not None and hit[0] is clearance:
            return hit[1]
        nav = largest_component(clearance >= radius)
        nav.setflags(write=False)
        self._navigable[radius] = (clearance, nav)
        return nav

    def navigable_area(self, radius: float = 0.0) -> float:
        return float(self.navigable(radius).sum()) * self.resolution**2

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) metres -> (..., 2) integer [row, col], clipped to the grid."""
        ny, nx = self.shape
        col = np.clip((xy[..., 0] / self.resolution).astype(np.int64), 0, nx - 1)
        row = np.clip((xy[..., 1] / self.resolution).astype(np.int64), 0, ny - 1)
        return np.stack([row, col], -1)

    def cell_to_world(self, rc: np.ndarray) -> np.ndarray:
        rc = np.asarray(rc)
        return np.stack([(rc[..., 1] + 0.5) * self.resolution, (rc[..., 0] + 0.5) * self.resolution], -1)


def signed_distance(points: np.ndarray, boxes: np.ndarray, circles: np.ndarray, chunk: int = 8192) -> np.ndarray:
    """Exact signed distance from (N, 2) points to the union of boxes and circles."""
    out = np.full(len(points), np.inf)
    for s in range(0, len(points), chunk):
        p = points[s : s + chunk]
        d = np.full(len(p), np.inf)
        if len(boxes):
            qx = np.maximum(boxes[None, :, 0] - p[:, None, 0], p[:, None, 0] - boxes[None, :, 2])
            qy = np.maximum(boxes[None, :, 1] - p[:, None, 1], p[:, None, 1] - boxes[None, :, 3])
            outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
            d = np.minimum(d, (outside + np.minimum(np.maximum(qx, qy), 0.0)).min(1))
        if len(circles):
            dc = (
                np.hypot(p[:, None, 0] - circles[None, :, 0], p[:, None, 1] - circles[None, :, 1]) - circles[None, :, 2]
            )
            d = np.minimum(d, dc.min(1))
        out[s : s + chunk] = d
    return out


def largest_component(free: np.ndarray) -> np.ndarray:
    labels, n = ndimage.label(free, structure=np.ones((3, 3)))
    if n <= 1:
        return free.copy()
    counts = np.bincount(labels.ravel())
    counts[0] = 0
    return labels == counts.argmax()


# --------------------------------------------------------------------------------------------
# Generators. Each returns boxes and circles inside [0, w] x [0, h], outer walls included.
# --------------------------------------------------------------------------------------------


def _outer_walls(w: float, h: float) -> list[list[float]]:
    return [[0, 0, w, WALL], [0, h - WALL, w, h], [0, 0, WALL, h], [w - WALL, 0, w, h]]


def _wall_with_doors(
    vertical: bool, c: float, a: float, b: float, doors: list[tuple[float, float]]
) -> list[list[float]]:
    """A wall along x = c (vertical) or y = c from a to b, with gaps at the door intervals."""
    out, cur = [], a
    for d0, d1 in sorted(doors):
        if d0 > cur + 1e-6:
            out.append((cur, d0))
        cur = max(cur, d1)
    if b > cur + 1e-6:
        out.append((cur, b))
    h = WALL / 2
    return [[c - h, s, c + h, e] if vertical else [s, c - h, e, c + h] for s, e in out]


def _rooms(rng: np.random.Generator, w: float, h: float) -> tuple[list, list]:
    """Binary space partition into rooms; every split wall gets one or two narrow doors."""
    boxes = _outer_walls(w, h)
    doors: list[tuple[bool, float, float, float]] = []  # (vertical wall?, coord, d0, d1)
    min_room = 2.6

    def blocked(vertical_split: bool, s: float, lo: float, hi: float) -> bool:
        # A new wall's ends touch perpendicular walls; never land inside their doorways.
        for v, c, d0, d1 in doors:
            if v != vertical_split and d0 - 0.4 < s < d1 + 0.4 and (abs(c - lo) < 0.2 or abs(c - hi) < 0.2):
                return True
        return False

    def split(x0: float, y0: float, x1: float, y1: float, depth: int) -> None:
        dx, dy = x1 - x0, y1 - y0
        if depth > 4 or max(dx, dy) < 2 * min_room or (depth > 1 and rng.random() < 0.15):
            return
        vertical = dx >= dy if abs(dx - dy) > 1.0 else bool(rng.random() < 0.5)
        lo, hi = (x0, x1) if vertical else (y0, y1)
        if hi - lo < 2 * min_room:
            vertical = not vertical
            lo, hi = (x0, x1) if vertical else (y0, y1)
            if hi - lo < 2 * min_room:
                return
        a, b = (y0, y1) if vertical else (x0, x1)
        for _ in range(20):
            s = float(rng.uniform(lo + min_room, hi - min_room))
            if not blocked(vertical, s, a, b):
                break
        else:
            return
        gaps: list[tuple[float, float]] = []
        for _ in range(1 + int(rng.random() < 0.3 and b - a > 5.0)):
            dw = float(rng.uniform(*DOOR))
            d0 = float(rng.uniform(a + WALL + 0.3, b - WALL - 0.3 - dw))
            if all(d0 > g1 + 0.5 or d0 + dw < g0 - 0.5 for g0, g1 in gaps):
                gaps.append((d0, d0 + dw))
        doors.extend((vertical, s, g0, g1) for g0, g1 in gaps)
        boxes.extend(_wall_with_doors(vertical, s, a, b, gaps))
        if vertical:
            split(x0, y0, s, y1, depth + 1)
            split(s, y0, x1, y1, depth + 1)
        else:
            split(x0, y0, x1, s, depth + 1)
            split(x0, s, x1, y1, depth + 1)

    split(0.0, 0.0, w, h, 0)
    return boxes, []


def _corridors(rng: np.random.Generator, w: float, h: float) -> tuple[list, list]:
    """A main corridor with a T-branch (blind corners) and rooms opening onto it."""
    boxes = _outer_walls(w, h)
    cw = float(rng.uniform(1.3, 2.0))
    lo_y = max(2.5, 0.3 * h)
    yc0 = float(rng.uniform(lo_y, max(lo_y, min(h - 2.5 - cw, 0.55 * h))))
    yc1 = yc0 + cw
    vw = float(rng.uniform(1.3, 2.0))
    xv0 = float(rng.uniform(max(2.5, 0.25 * w), max(2.6, w - 2.5 - vw)))
    xv1 = xv0 + vw

    def room_cuts(a: float, b: float) -> list[float]:
        cuts, cur = [a], a
        while b - cur > 5.5:
            cur += float(rng.uniform(2.6, 4.5))
            cuts.append(cur)
        cuts.append(b)
        return cuts

    def door_in(a: float, b: float) -> tuple[float, float]:
        dw = float(rng.uniform(*DOOR))
        d0 = float(rng.uniform(a + 0.3, max(a + 0.31, b - 0.3 - dw)))
        return d0, d0 + dw

    # Bottom band: rooms along x, doors in the wall y = yc0.
    cuts = room_cuts(0.0, w)
    gaps = [door_in(max(cuts[i], WALL), min(cuts[i + 1], w - WALL)) for i in range(len(cuts) - 1)]
    boxes += _wall_with_doors(False, yc0, 0.0, w, gaps)
    for c in cuts[1:-1]:
        boxes += _wall_with_doors(True, c, 0.0, yc0, [])
    # Top-left and top-right bands, separated by the vertical branch corridor.
    top_gaps: list[tuple[float, float]] = [(xv0, xv1)]
    for a, b, cwall in ((0.0, xv0, xv0), (xv1, w, xv1)):
        if b - a < 2.0:
            continue
        cuts = room_cuts(a, b)
        for i in range(len(cuts) - 1):
            top_gaps.append(door_in(max(cuts[i], WALL), min(cuts[i + 1], w - WALL)))
        for c in cuts[1:-1]:
            boxes += _wall_with_doors(True, c, yc1, h, [])
        # Side wall of the branch corridor, with a door into the nearest room now and then.
        side_doors = [door_in(yc1 + 0.5, h - 0.5)] if rng.random() < 0.5 and h - yc1 > 3.0 else []
        boxes += _wall_with_doors(True, cwall, yc1, h, side_doors)
    boxes += _wall_with_doors(False, yc1, 0.0, w, top_gaps)
    # Benches / bins in the corridor create partial blockages (checked for connectivity later).
    circles = []
    for _ in range(int(rng.integers(0, 3))):
        circles.append([float(rng.uniform(1.0, w - 1.0)), yc0 + float(rng.choice([0.3, cw - 0.3])), 0.2])
    return boxes, circles


def _open(rng: np.random.Generator, w: float, h: float) -> tuple[list, list]:
    """Open hall: pillars on a jittered grid and a few free-standing partitions (blind corners)."""
    boxes = _outer_walls(w, h)
    circles = []
    sp = float(rng.uniform(3.5, 5.5))
    for x in np.arange(sp, w - 1.0, sp):
        for y in np.arange(sp, h - 1.0, sp):
            if rng.random() < 0.6:
                circles.append([x + rng.normal(0, 0.3), y + rng.normal(0, 0.3), float(rng.uniform(0.15, 0.35))])
    for _ in range(int(rng.integers(1, 4))):
        L = float(rng.uniform(1.5, min(4.0, 0.4 * min(w, h))))
        x, y = float(rng.uniform(1.5, w - 1.5 - L)), float(rng.uniform(1.5, h - 1.5 - L))
        boxes.append([x, y, x + L, y + WALL] if rng.random() < 0.5 else [x, y, x + WALL, y + L])
    return boxes, circles


def _add_clutter(rng: np.random.Generator, m: Map, n: int, robot_radius: float) -> None:
    """Tables/cabinets/bins; each kept only if the robot's free space stays one component."""
    base = m.navigable(robot_radius).sum()
    for _ in range(n):
        if rng.random() < 0.7:
            sx, sy = rng.uniform(0.3, 1.2, 2)
            x, y = rng.uniform(0.3, m.width - 0.3 - sx), rng.uniform(0.3, m.height - 0.3 - sy)
            cand_b = np.vstack([m.boxes, [[x, y, x + sx, y + sy]]])
            cand_c = m.circles
        else:
            r = rng.uniform(0.12, 0.3)
            cand_b = m.boxes
            cand_c = np.vstack(
                [m.circles.reshape(-1, 3), [[rng.uniform(1, m.width - 1), rng.uniform(1, m.height - 1), r]]]
            )
        trial = Map(m.width, m.height, cand_b, cand_c, m.family, m.seed, m.resolution)
        free = trial.clearance >= robot_radius
        labels, k = ndimage.label(free, structure=np.ones((3, 3)))
        nav = largest_component(free).sum()
        # Keep only if it does not cut the map (the largest component keeps nearly all free cells).
        if k >= 1 and nav >= 0.97 * free.sum() and nav > 0.5 * base:
            m.boxes, m.circles, m._clearance = trial.boxes, trial.circles, trial._clearance


def mixed_family(seed: int) -> str:
    """The family 'mixed' resolves to for a seed (independent of the geometry draws)."""
    return FAMILIES[int(np.random.default_rng([seed, 17]).integers(len(FAMILIES)))]


def generate_map(
    family: str,
    seed: int,
    size: tuple[float, float] = (10.0, 20.0),
    resolution: float = 0.1,
    robot_radius: float = 0.3,
) -> Map:
    """Deterministic map from (family, seed, size range). 'mixed' picks a family from the seed."""
    if family == "mixed":
        family = mixed_family(seed)
    rng = np.random.default_rng([seed, 7919])
    lo, hi = size
    w = float(np.round(rng.uniform(lo, hi), 1))
    h = float(np.round(rng.uniform(lo, hi), 1))
    if family == "rooms":
        boxes, circles = _rooms(rng, w, h)
        clutter = int(rng.integers(2, 4 + int(w * h / 40)))
    elif family == "corridors":
        w, h = max(w, 8.0), max(h, 8.0)
        boxes, circles = _corridors(rng, w, h)
        clutter = int(rng.integers(1, 3 + int(w * h / 60)))
    elif family == "open":
        boxes, circles = _open(rng, w, h)
        clutter = int(rng.integers(2, 4 + int(w * h / 50)))
    else:
        raise ValueError(f"unknown map family {family!r}; choose from {FAMILIES + ('mixed',)}")
    m = Map(
        w,
        h,
        np.asarray(boxes, float).reshape(-1, 4),
        np.asarray(circles, float).reshape(-1, 3),
        family,
        seed,
        resolution,
    )
    _add_clutter(rng, m, clutter, robot_radius)
    return m


def open_map(width: float, height: float, resolution: float = 0.1) -> Map:
    """Empty walled hall, e.g. to replay recorded trajectories of the data's extent."""
    return Map(width, height, np.asarray(_outer_walls(width, height), float), np.zeros((0, 3)), "open", -1, resolution)


@lru_cache(maxsize=512)
def cached_map(family: str, seed: int, size: tuple[float, float], resolution: float, robot_radius: float) -> Map:
    """Maps are pure functions of their key; training draws from a pool so generation amortises."""
    return generate_map(family, seed, size, resolution, robot_radius)
