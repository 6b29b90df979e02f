"""Geodesic distance fields by fast marching (scikit-fmm) on the robot's navigable grid.

Why fast marching: an 8-connected Dijkstra overestimates Euclidean distance by up to ~8% off the
grid axes (~5% on average), which would bias the distance-reduction reward and SPL. skfmm solves the
eikonal equation |grad d| = 1 with second-order accuracy, so errors stay around a cell.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import skfmm
from scipy import ndimage

from . import kernels


@dataclass
class GeodesicField:
    """Distance to one goal for every cell (extended into obstacles so lookups never fail)."""

    distance: np.ndarray  # (H, W) float32, metres
    navigable: np.ndarray  # (H, W) bool
    resolution: float
    goal: np.ndarray  # (2,) metres

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear lookup at (..., 2) points in metres."""
        return bilinear(self.distance, np.asarray(xy, float), self.resolution)

    def path(self, start: np.ndarray, graze: bool = True) -> np.ndarray:
        """Shortest path start -> goal as a polyline (K, 2): steepest descent, then string pulling."""
        return geodesic_path(self, np.asarray(start, float), graze=graze)


def distance_field(navigable: np.ndarray, goal: np.ndarray, resolution: float) -> GeodesicField:
    """Fast-marching distance from `goal` (metres) over the True cells of `navigable`."""
    ny, nx = navigable.shape
    xs = (np.arange(nx) + 0.5) * resolution
    ys = (np.arange(ny) + 0.5) * resolution
    # Zero level set: a circle of one cell around the goal, so the goal need not sit on a centre.
    r0 = resolution
    to_goal = np.hypot(xs[None, :] - goal[0], ys[:, None] - goal[1])
    phi = to_goal - r0
    d = skfmm.distance(np.ma.MaskedArray(phi, ~navigable), dx=resolution)
    valid = ~np.ma.getmaskarray(d) & navigable
    dist = np.where(valid, np.ma.getdata(d) + r0, 0.0)
    inside = (phi < 0) & navigable
    dist[inside] = to_goal[inside]
    # Extend into walls and unreachable cells: nearest valid value + distance to it. Keeps the
    # reward finite if a centre grazes an inflated obstacle.
    if not valid.all() and valid.any():
        cells, sources, offsets = _extension(navigable, valid, resolution)
        flat = dist.reshape(-1)
        flat[cells] = flat[sources] + offsets
    elif not valid.any():
        dist = np.full(navigable.shape, np.inf)
    return GeodesicField(dist.astype(np.float32), navigable, resolution, np.asarray(goal, float))


# The extension into walls depends on the map and on which cells the goal reaches, not on the
# goal itself: every goal in a map's main component shares one distance transform. Kept per
# read-only navigable mask (the per-map cached ones; the mask is held to keep its id unique).
_Extension = tuple[np.ndarray, np.ndarray, np.ndarray]
_EXTENSIONS: OrderedDict[int, tuple[np.ndarray, list[tuple[np.ndarray, _Extension]]]] = OrderedDict()
_KEPT_EXTENSIONS = 64
_EXTENSIONS_PER_MASK = 2


def _extension(navigable: np.ndarray, valid: np.ndarray, resolution: float) -> _Extension:
    """Flat indices of the cells outside `valid`, of their nearest valid cells, and the metric
    distance between them (what `ndimage.distance_transform_edt` gives for those cells)."""
    if navigable.flags.writeable:  # a mask its owner may still change: nothing to key on
        return _nearest_valid(valid, resolution)
    kept = _EXTENSIONS.get(id(navigable))
    if kept is not None and kept[0] is navigable:
        _EXTENSIONS.move_to_end(id(navigable))
        for known, ext in kept[1]:
            if np.array_equal(known, valid):
                return ext
    else:
        kept = (navigable, [])
        _EXTENSIONS[id(navigable)] = kept
        while len(_EXTENSIONS) > _KEPT_EXTENSIONS:
            _EXTENSIONS.popitem(last=False)
    ext = _nearest_valid(valid, resolution)
    kept[1].insert(0, (valid.copy(), ext))
    del kept[1][_EXTENSIONS_PER_MASK:]
    return ext


def _nearest_valid(valid: np.ndarray, resolution: float) -> _Extension:
    edt, (ri, ci) = ndimage.distance_transform_edt(~valid, return_indices=True)
    cells = np.flatnonzero(~valid)
    sources = (ri.reshape(-1) * valid.shape[1] + ci.reshape(-1))[cells]
    return cells, sources, edt.reshape(-1)[cells] * resolution


def bilinear(grid: np.ndarray, xy: np.ndarray, resolution: float) -> np.ndarray:
    """Bilinear interpolation of a cell-centred grid at metric points (..., 2)."""
    ny, nx = grid.shape
    fx = np.clip(xy[..., 0] / resolution - 0.5, 0, nx - 1.000001)
    fy = np.clip(xy[..., 1] / resolution - 0.5, 0, ny - 1.000001)
    ix, iy = fx.astype(np.int64), fy.astype(np.int64)
    tx, ty = fx - ix, fy - iy
    ix1, iy1 = np.minimum(ix + 1, nx - 1), np.minimum(iy + 1, ny - 1)
    return (
        grid[iy, ix] * (1 - tx) * (1 - ty)
        + grid[iy, ix1] * tx * (1 - ty)
        + grid[iy1, ix] * (1 - tx) * ty
        + grid[iy1, ix1] * tx * ty
    )


_NEIGH = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def line_of_sight(navigable: np.ndarray, a: np.ndarray, b: np.ndarray, resolution: float) -> bool:
    """True if every sample along segment a-b (every half cell) lies in a navigable cell."""
    n = max(2, int(np.ceil(np.hypot(*(b - a)) / (0.5 * resolution))) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    p = a[None] + t * (b - a)[None]
    ny, nx = navigable.shape
    c = np.clip((p[:, 0] / resolution).astype(int), 0, nx - 1)
    r = np.clip((p[:, 1] / resolution).astype(int), 0, ny - 1)
    return bool(navigable[r, c].all())


def geodesic_path(field: GeodesicField, start: np.ndarray, max_cells: int = 20000, graze: bool = True) -> np.ndarray:
    res, d, nav = field.resolution, field.distance, field.navigable
    ny, nx = d.shape
    r = int(np.clip(start[1] / res, 0, ny - 1))
    c = int(np.clip(start[0] / res, 0, nx - 1))
    # Discrete steepest descent: the field has no local minima except at the goal.
    if kernels.HAVE_NUMBA:
        rows, cols = np.empty(max_cells + 1, np.int64), np.empty(max_cells + 1, np.int64)
        n = kernels.descent_kernel(d, r, c, 1.5 * res, max_cells, rows, cols)
        cells = np.stack([rows[1:n], cols[1:n]], 1)
    else:
        cells = np.asarray(_descent(d, r, c, 1.5 * res, max_cells)[1:], np.int64).reshape(-1, 2)
    pts_a = np.concatenate(
        [np.asarray(start, float)[None], (cells[:, ::-1] + 0.5) * res, field.goal.astype(float)[None]]
    )
    # String pulling: from each anchor, jump to the last point still in straight line of sight.
    # Line of sight is tested on the free space grown by one cell, so a segment may graze an
    # obstacle corner by < 1 cell: vertices are cell centres, and without this every corner would
    # cost a detour. T* (its only metric use) is meant as a lower bound anyway.
    if graze:
        nav = _grazing(nav)
    out = [pts_a[0]]
    anchor = 0
    while anchor < len(pts_a) - 1:
        nxt = _last_visible(nav, pts_a, anchor, res)
        out.append(pts_a[nxt])
        anchor = nxt
    return np.asarray(out)


def _descent(d: np.ndarray, r: int, c: int, stop: float, max_cells: int) -> list[tuple[int, int]]:
    """Cells of the discrete steepest descent on d from (r, c) (twin of kernels.descent_kernel)."""
    ny, nx = d.shape
    cells = [(r, c)]
    for _ in range(max_cells):
        if d[r, c] <= stop:
            break
        best, br, bc = d[r, c], r, c
        for dr, dc in _NEIGH:
            rr, cc = r + dr, c + dc
            if 0 <= rr < ny and 0 <= cc < nx and d[rr, cc] < best:
                best, br, bc = d[rr, cc], rr, cc
        if (br, bc) == (r, c):
            break
        r, c = br, bc
        cells.append((r, c))
    return cells


# Navigable masks grown by one cell, by the mask they grow: the masks are cached per map, so
# every T* path on a map shares one dilation. The mask itself is held to keep its id unique.
_GRAZING: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()


def _grazing(nav: np.ndarray) -> np.ndarray:
    hit = _GRAZING.get(id(nav))
    if hit is not None and hit[0] is nav:
        _GRAZING.move_to_end(id(nav))
        return hit[1]
    grown = ndimage.binary_dilation(nav, structure=np.ones((3, 3), bool))
    if not nav.flags.writeable:  # only read-only (cached) masks are safe to remember by id
        _GRAZING[id(nav)] = (nav, grown)
        if len(_GRAZING) > 64:
            _GRAZING.popitem(last=False)
    return grown


def _last_visible(nav: np.ndarray, pts: np.ndarray, i: int, res: float) -> int:
    """Farthest j > i whose straight segment from point i stays navigable (>= i + 1)."""
    cand = pts[i + 1 :]
    seg = cand - pts[i]
    n = max(2, int(np.ceil(np.hypot(seg[:, 0], seg[:, 1]).max() / (0.5 * res))) + 1)
    t = np.linspace(0.0, 1.0, n)
    if kernels.HAVE_NUMBA:
        return int(kernels.last_visible_kernel(nav, pts, i, res, t))
    p = pts[i][None, None, :] + t[None, :, None] * seg[:, None, :]  # (J, n, 2)
    ny, nx = nav.shape
    c = np.clip((p[..., 0] / res).astype(np.int64), 0, nx - 1)
    r = np.clip((p[..., 1] / res).astype(np.int64), 0, ny - 1)
    free = nav[r, c]
    free[:, 0] = True  # the anchor itself may sit in a blocked cell (start/goal off-grid)
    free[:, -1] |= np.arange(len(cand)) == len(cand) - 1  # ...and so may the goal
    ok = np.nonzero(free.all(1))[0]
    return i + 1 + (int(ok[-1]) if len(ok) else 0)


def path_length(poly: np.ndarray) -> float:
    return float(np.hypot(*np.diff(poly, axis=0).T).sum()) if len(poly) > 1 else 0.0


def dijkstra_distance(navigable: np.ndarray, goal_cell: tuple[int, int], resolution: float) -> np.ndarray:
    """8-connected Dijkstra reference (overestimates off-axis); used in tests and docs."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    ny, nx = navigable.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, w = [], [], []
    for dr, dc in _NEIGH:
        src = (slice(max(0, -dr), ny - max(0, dr)), slice(max(0, -dc), nx - max(0, dc)))
        dst = (slice(max(0, dr), ny + min(0, dr)), slice(max(0, dc), nx + min(0, dc)))
        ok = navigable[src] & navigable[dst]
        rows.append(idx[src][ok])
        cols.append(idx[dst][ok])
        w.append(np.full(int(ok.sum()), resolution * np.hypot(dr, dc)))
    g = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(ny * nx, ny * nx))
    out = dijkstra(g.tocsr(), indices=idx[goal_cell])
    return out.reshape(ny, nx)
