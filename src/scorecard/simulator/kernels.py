"""Optional numba kernels for the two numeric hot spots: LiDAR ray casts and the crowd step.

Each kernel has a numpy twin (in lidar.py / crowd.py) with the same semantics; tests check they
agree. numba is used when importable unless SCORECARD_SIM_NUMBA=0. The crowd kernels run worlds in
parallel (prange; worlds are independent, so results do not depend on the thread count:
NUMBA_NUM_THREADS bounds it); measured +8% aggregate steps/s with 16 worlds on 2 cores.
"""

from __future__ import annotations

import math
import os

import numpy as np

try:  # pragma: no cover - exercised when numba is installed
    if os.environ.get("SCORECARD_SIM_NUMBA", "1") == "0":
        raise ImportError
    from numba import njit, prange

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        def deco(f):
            return f

        return deco if not (len(args) == 1 and callable(args[0])) else args[0]

    prange = range


def set_threads(threads: int) -> None:
    """Bound the parallel kernels' thread pool (no-op without numba). One thread per process is
    the safe choice on a shared machine: spinning pools of two processes thrash 2 cores."""
    if HAVE_NUMBA:
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


def get_threads() -> int:
    """The parallel kernels' current thread count (1 without numba)."""
    if HAVE_NUMBA:
        import numba

        return numba.get_num_threads()
    return 1


@njit(cache=True)
def _ray_circle(ox, oy, dx, dy, cx, cy, rad, best):  # noqa: ANN001, PLR0913
    """min(best, distance along the unit ray (dx, dy) from (ox, oy) to the circle); 0 from inside.
    A radius <= 0 marks an empty slot."""
    if rad <= 0.0:
        return best
    cx -= ox
    cy -= oy
    bp = cx * dx + cy * dy
    c2 = cx * cx + cy * cy - rad * rad
    disc = bp * bp - c2
    if disc >= 0.0:
        sq = math.sqrt(disc)
        if bp + sq >= 0.0:
            t = 0.0 if c2 < 0.0 else bp - sq
            if t < best:
                return t
    return best


@njit(cache=True)
def lidar_kernel(origin, heading, n_beams, max_range, boxes, circles, people, full, walls):  # noqa: ANN001
    """Fill full/walls (W, R) with ranges; boxes (W,B,4), circles/people (W,C,3) with r<=0 = none."""
    W = origin.shape[0]
    B = boxes.shape[1]
    C = circles.shape[1]
    P = people.shape[1]
    step = 2.0 * math.pi / n_beams
    near = np.empty(B, np.int64)
    for w in range(W):
        ox = origin[w, 0]
        oy = origin[w, 1]
        # Cull boxes farther than max range.
        nn = 0
        for b in range(B):
            qx = max(boxes[w, b, 0] - ox, ox - boxes[w, b, 2])
            qy = max(boxes[w, b, 1] - oy, oy - boxes[w, b, 3])
            d = math.hypot(max(qx, 0.0), max(qy, 0.0))
            if d < max_range:
                near[nn] = b
                nn += 1
        for r in range(n_beams):
            a = heading[w] + r * step
            dx = math.cos(a)
            dy = math.sin(a)
            ix = 1.0 / dx if abs(dx) > 1e-12 else (1e12 if dx >= 0 else -1e12)
            iy = 1.0 / dy if abs(dy) > 1e-12 else (1e12 if dy >= 0 else -1e12)
            best = max_range
            for j in range(nn):
                b = near[j]
                t1 = (boxes[w, b, 0] - ox) * ix
                t2 = (boxes[w, b, 2] - ox) * ix
                t3 = (boxes[w, b, 1] - oy) * iy
                t4 = (boxes[w, b, 3] - oy) * iy
                tn = max(min(t1, t2), min(t3, t4))
                tf = min(max(t1, t2), max(t3, t4))
                if tf >= tn and tf >= 0.0:
                    t = max(tn, 0.0)
                    if t < best:
                        best = t
            for c in range(C):
                best = _ray_circle(ox, oy, dx, dy, circles[w, c, 0], circles[w, c, 1], circles[w, c, 2], best)
            walls[w, r] = best
            for c in range(P):
                best = _ray_circle(ox, oy, dx, dy, people[w, c, 0], people[w, c, 1], people[w, c, 2], best)
            full[w, r] = best


@njit(cache=True)
def neighbours_kernel(pos, active, n, nbr, ok):  # noqa: ANN001
    """n nearest active people of every active person: nbr (W,P,n) indices, ok (W,P,n) validity."""
    W, P = active.shape
    dist = np.empty(n)
    for w in range(W):
        for i in range(P):
            for k in range(n):
                dist[k] = np.inf
                nbr[w, i, k] = i
                ok[w, i, k] = False
            if not active[w, i]:
                continue
            for j in range(P):
                if j == i or not active[w, j]:
                    continue
                d = (pos[w, i, 0] - pos[w, j, 0]) ** 2 + (pos[w, i, 1] - pos[w, j, 1]) ** 2
                if d < dist[n - 1]:
                    k = n - 1
                    while k > 0 and dist[k - 1] > d:
                        dist[k] = dist[k - 1]
                        nbr[w, i, k] = nbr[w, i, k - 1]
                        ok[w, i, k] = ok[w, i, k - 1]
                        k -= 1
                    dist[k] = d
                    nbr[w, i, k] = j
                    ok[w, i, k] = True


@njit(cache=True, parallel=True)
def crowd_kernel(  # noqa: ANN001, PLR0913
    pos,
    vel,
    vdes,
    radius,
    a_max,
    v_max,
    active,
    still,
    nbr,
    nbr_w,
    clearance,
    clear_grad,
    res,
    dt,
    tau,
    a_people,
    b_people,
    lam,
    a_wall,
    b_wall,
    acc_cap,
    cutoff,
    keep_right,
):
    """Social-force step in place (same maths as CrowdBatch._forces_numpy + integration)."""
    W, P = active.shape
    H = clearance.shape[1]
    Wd = clearance.shape[2]
    N = nbr.shape[2]
    cut2 = cutoff * cutoff
    for w in prange(W):  # worlds are independent: one per thread
        acc = np.zeros((P, 2))
        for i in range(P):
            acc[i, 0] = 0.0
            acc[i, 1] = 0.0
            if not active[w, i]:
                continue
            dx = (vdes[w, i, 0] - vel[w, i, 0]) / tau
            dy = (vdes[w, i, 1] - vel[w, i, 1]) / tau
            dn = math.hypot(dx, dy)
            s = min(1.0, a_max[w, i] / (dn + 1e-9))
            ax = dx * s
            ay = dy * s
            # Heading for anisotropy and sidestep: where one wants to go (a stopped person still
            # knows), else where one moves.
            hx = vdes[w, i, 0]
            hy = vdes[w, i, 1]
            if hx * hx + hy * hy < 1e-12:
                hx = vel[w, i, 0]
                hy = vel[w, i, 1]
            sp = math.hypot(hx, hy) + 1e-9
            ex = hx / sp
            ey = hy / sp
            for k in range(N):
                wgt = nbr_w[w, i, k]
                if wgt == 0.0:
                    continue
                j = nbr[w, i, k]
                qx = pos[w, i, 0] - pos[w, j, 0]
                qy = pos[w, i, 1] - pos[w, j, 1]
                d2 = qx * qx + qy * qy
                if d2 > cut2:
                    continue
                d = math.sqrt(d2) + 1e-9
                mag = wgt * a_people * math.exp(min((radius[w, i] + radius[w, j] - d) / b_people, 10.0)) / d
                cphi = -(qx * ex + qy * ey) / d
                front = 0.5 * (1.0 + cphi)
                mag *= lam + (1.0 - lam) * front
                ax += mag * qx
                ay += mag * qy
                # Keep right: a sidestep to the right of one's heading for people ahead breaks
                # the head-on deadlock of the symmetric social force.
                side = keep_right * mag * d * front
                ax += side * ey
                ay -= side * ex
            r = min(max(int(pos[w, i, 1] / res), 0), H - 1)
            c = min(max(int(pos[w, i, 0] / res), 0), Wd - 1)
            f = a_wall * math.exp(min((radius[w, i] - clearance[w, r, c]) / b_wall, 10.0))
            ax += f * clear_grad[w, r, c, 0]
            ay += f * clear_grad[w, r, c, 1]
            an = math.hypot(ax, ay)
            s = min(1.0, acc_cap / (an + 1e-9))
            acc[i, 0] = ax * s
            acc[i, 1] = ay * s
        for i in range(P):
            if still[w, i]:
                vel[w, i, 0] = 0.0
                vel[w, i, 1] = 0.0
            else:
                vx = vel[w, i, 0] + dt * acc[i, 0]
                vy = vel[w, i, 1] + dt * acc[i, 1]
                sn = math.hypot(vx, vy)
                s = min(1.0, v_max[w, i] / (sn + 1e-9))
                vel[w, i, 0] = vx * s
                vel[w, i, 1] = vy * s
                pos[w, i, 0] += dt * vel[w, i, 0]
                pos[w, i, 1] += dt * vel[w, i, 1]
            if not active[w, i]:
                continue
            # Hard constraint: project out of walls along the clearance gradient.
            r = min(max(int(pos[w, i, 1] / res), 0), H - 1)
            c = min(max(int(pos[w, i, 0] / res), 0), Wd - 1)
            pen = radius[w, i] - clearance[w, r, c]
            if pen > 0.0:
                pos[w, i, 0] += pen * clear_grad[w, r, c, 0]
                pos[w, i, 1] += pen * clear_grad[w, r, c, 1]


@njit(cache=True, parallel=True)
def desired_kernel(pos, vel, v_pref, active, mode, waypoint, leader, offset, err_angle, direction, res, vdes):  # noqa: ANN001
    """Desired velocities (same maths as CrowdBatch._desired_numpy): walkers follow their
    waypoint's direction field, idlers/replayed stay, followers keep a slot beside the leader."""
    W, P = active.shape
    H = direction.shape[2]
    Wd = direction.shape[3]
    k2a = 2.0 * math.pi / 256.0
    for w in prange(W):
        for i in range(P):
            vdes[w, i, 0] = 0.0
            vdes[w, i, 1] = 0.0
            if not active[w, i] or mode[w, i] == 1 or mode[w, i] == 3:
                continue
            r = min(max(int(pos[w, i, 1] / res), 0), H - 1)
            c = min(max(int(pos[w, i, 0] / res), 0), Wd - 1)
            a = direction[w, waypoint[w, i], r, c] * k2a + err_angle[w, i]
            vdes[w, i, 0] = math.cos(a) * v_pref[w, i]
            vdes[w, i, 1] = math.sin(a) * v_pref[w, i]
        for i in range(P):
            if not active[w, i] or mode[w, i] != 2 or leader[w, i] < 0:
                continue
            ld = leader[w, i]
            n = math.hypot(vdes[w, ld, 0], vdes[w, ld, 1]) + 1e-9
            hx = vdes[w, ld, 0] / n
            hy = vdes[w, ld, 1] / n
            sx = pos[w, ld, 0] + hx * offset[w, i, 0] - hy * offset[w, i, 1]
            sy = pos[w, ld, 1] + hy * offset[w, i, 0] + hx * offset[w, i, 1]
            fx = vel[w, ld, 0] + 1.5 * (sx - pos[w, i, 0])
            fy = vel[w, ld, 1] + 1.5 * (sy - pos[w, i, 1])
            fs = math.hypot(fx, fy)
            s = min(1.0, 1.6 * (v_pref[w, i] + 0.2) / (fs + 1e-9))
            vdes[w, i, 0] = fx * s
            vdes[w, i, 1] = fy * s


@njit(cache=True)
def advance_kernel(  # noqa: ANN001, PLR0913
    n,
    pos,
    vel,
    vdes,
    v_pref,
    radius,
    a_max,
    v_max,
    active,
    still,
    mode,
    waypoint,
    leader,
    offset,
    err_angle,
    direction,
    nbr,
    nbr_w,
    clearance,
    clear_grad,
    res,
    dt,
    consts,
    out,
):
    """n crowd steps in one call (one dispatch instead of 2n); out[j + 1] = positions after step j.

    consts = [tau, a_people, b_people, lambda, a_wall, b_wall, acc_cap, cutoff, keep_right].
    """
    for j in range(n):
        desired_kernel(pos, vel, v_pref, active, mode, waypoint, leader, offset, err_angle, direction, res, vdes)
        crowd_kernel(
            pos,
            vel,
            vdes,
            radius,
            a_max,
            v_max,
            active,
            still,
            nbr,
            nbr_w,
            clearance,
            clear_grad,
            res,
            dt,
            consts[0],
            consts[1],
            consts[2],
            consts[3],
            consts[4],
            consts[5],
            consts[6],
            consts[7],
            consts[8],
        )
        out[j + 1] = pos


@njit(cache=True)
def descent_kernel(d, r, c, stop, max_cells, rows, cols):  # noqa: ANN001
    """Discrete steepest descent on grid d from cell (r, c) until d <= stop or no lower neighbour;
    fills rows/cols (max_cells + 1,) with the visited cells and returns their count (twin: the
    loop in geodesic.geodesic_path)."""
    ny, nx = d.shape
    rows[0], cols[0] = r, c
    n = 1
    for _ in range(max_cells):
        if d[r, c] <= stop:
            break
        best, br, bc = d[r, c], r, c
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr == 0 and dc == 0:
                    continue
                rr, cc = r + dr, c + dc
                if 0 <= rr < ny and 0 <= cc < nx and d[rr, cc] < best:
                    best, br, bc = d[rr, cc], rr, cc
        if br == r and bc == c:
            break
        r, c = br, bc
        rows[n], cols[n] = r, c
        n += 1
    return n


@njit(cache=True)
def last_visible_kernel(nav, pts, i, res, t):  # noqa: ANN001
    """Farthest j > i whose segment from pts[i], sampled at fractions t, stays on nav cells
    (the anchor's own sample and the last point's end always count as free); i + 1 if none.
    Twin: geodesic._last_visible."""
    ny, nx = nav.shape
    last = pts.shape[0] - 1
    for j in range(last, i, -1):
        sx = pts[j, 0] - pts[i, 0]
        sy = pts[j, 1] - pts[i, 1]
        ok = True
        for k in range(1, t.shape[0]):
            if k == t.shape[0] - 1 and j == last:
                break
            px = pts[i, 0] + t[k] * sx
            py = pts[i, 1] + t[k] * sy
            col = min(max(np.int64(px / res), 0), nx - 1)
            row = min(max(np.int64(py / res), 0), ny - 1)
            if not nav[row, col]:
                ok = False
                break
        if ok:
            return j
    return i + 1


@njit(cache=True)
def drive_profile_kernel(cmd, vel, acc, substeps, dt, v_max, w_max, zeta, t_acc, t_brk, sat_acc, sat_brk, out):  # noqa: ANN001, PLR0913
    """The second-order drive model over one decision, in place on vel/acc (N, 2); out
    (substeps, N, 2) receives the velocity after each model step. Twin: robot.second_order_step
    looped in robot.velocity_profile."""
    n = cmd.shape[0]
    for k in range(substeps):
        for i in range(n):
            for ch in range(2):
                err = cmd[i, ch] - vel[i, ch]
                if err * vel[i, ch] >= 0.0:
                    T, sat = t_acc[ch], sat_acc[ch]
                else:
                    T, sat = t_brk[ch], sat_brk[ch]
                jerk = err / (T * T) - (2.0 * zeta / T) * acc[i, ch]
                a = min(max(acc[i, ch] + dt * jerk, -sat), sat)
                v = vel[i, ch] + dt * a
                if ch == 0:
                    v = min(max(v, 0.0), v_max)
                else:
                    v = min(max(v, -w_max), w_max)
                acc[i, ch] = a
                vel[i, ch] = v
                out[k, i, ch] = v
