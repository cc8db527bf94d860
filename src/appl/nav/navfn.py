"""navfn: the Jackal's global planner (ros nav reference, section 5.1).

Dijkstra "planar wave" with navfn's quadratic interpolation, its three priority buffers (threshold step
2 * COST_NEUTRAL), propagation from the robot cell until the goal cell gets a potential, and gradient-descent
path extraction with step 0.5 cell, the 8-neighbour fallback and the half-cell output convention.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

COST_NEUTRAL = 50
COST_FACTOR = 0.8
COST_OBS = 254
COST_OBS_ROS = 253
COST_UNKNOWN_ROS = 255
POT_HIGH = 1.0e10
PRIORITY_BUF = 10000
INVSQRT2 = 0.707106781


@nb.njit(cache=True, error_model="numpy")
def _navfn_costs(cmap, allow_unknown):
    """setCostmap (ROS mode). Input is [mx, my]; output is a flat row-major (y-major) array of nx*ny."""
    nx, ny = cmap.shape
    out = np.empty(nx * ny, dtype=np.float32)
    for j in range(ny):
        for i in range(nx):
            v = cmap[i, j]
            if v < COST_OBS_ROS:
                c = float(int(COST_NEUTRAL + COST_FACTOR * v))  # stored as unsigned char: truncated
                if c >= COST_OBS:
                    c = COST_OBS - 1.0
            elif v == COST_UNKNOWN_ROS and allow_unknown:
                c = COST_OBS - 1.0
            else:
                c = float(COST_OBS)
            if i == 0 or j == 0 or i == nx - 1 or j == ny - 1:
                c = float(COST_OBS)
            out[j * nx + i] = c
    return out


@nb.njit(cache=True, error_model="numpy")
def _propagate(cost, nx, ny, source, target, cycles):
    """navfn propNavFnDijkstra from `source` (the robot) until `target` (the goal) has a potential.

    The three priority blocks (current, next, over threshold) live in one (3, PRIORITY_BUF) array and are
    swapped by index, which keeps the loop free of array reassignments."""
    ns = nx * ny
    pot = np.full(ns, POT_HIGH, dtype=np.float32)
    pending = np.zeros(ns, dtype=np.bool_)
    bufs = np.empty((3, PRIORITY_BUF), dtype=np.int32)
    ends = np.zeros(3, dtype=np.int64)
    ic, inx, iov = 0, 1, 2  # which row is current / next / over
    pot[source] = 0.0
    for n in (source + 1, source - 1, source - nx, source + nx):
        if 0 <= n < ns and not pending[n] and cost[n] < COST_OBS:
            bufs[ic, ends[ic]] = n
            ends[ic] += 1
            pending[n] = True
    cur_t = np.float32(COST_OBS)
    pri_inc = np.float32(2.0 * COST_NEUTRAL)
    reached = False
    for _cycle in range(cycles):
        if ends[ic] == 0 and ends[inx] == 0:
            break
        ce = ends[ic]
        for q in range(ce):
            pending[bufs[ic, q]] = False
        for q in range(ce):
            n = bufs[ic, q]
            u = pot[n - nx]
            d = pot[n + nx]
            lft = pot[n - 1]
            rgt = pot[n + 1]
            tc = lft if lft < rgt else rgt
            ta = u if u < d else d
            hf = cost[n]
            if hf >= COST_OBS:
                continue
            dc = tc - ta
            if dc < 0:
                dc = -dc
                ta = tc
            if dc >= hf:
                p = ta + hf
            else:
                dd = dc / hf
                v = np.float32(-0.2301) * dd * dd + np.float32(0.5307) * dd + np.float32(0.7040)
                p = ta + hf * v
            if p < pot[n]:
                pot[n] = p
                row = inx if p < cur_t else iov
                e = ends[row]
                for m in (n - 1, n + 1, n - nx, n + nx):
                    if pot[m] > p + np.float32(INVSQRT2) * cost[m] and not pending[m] and cost[m] < COST_OBS \
                            and e < PRIORITY_BUF:
                        bufs[row, e] = m
                        e += 1
                        pending[m] = True
                ends[row] = e
        ends[ic] = 0
        ic, inx = inx, ic
        if ends[ic] == 0:
            cur_t += pri_inc
            ic, iov = iov, ic
        if pot[target] < POT_HIGH:
            reached = True
            break
    return pot, reached


@nb.njit(cache=True, error_model="numpy")
def _grad_cell(pot, gx, gy, n, nx, ns):
    if gx[n] + gy[n] > 0.0:
        return
    if n < nx or n > ns - nx:
        return
    cv = pot[n]
    dx = 0.0
    dy = 0.0
    if cv >= POT_HIGH:
        if pot[n - 1] < POT_HIGH:
            dx = -COST_OBS
        elif pot[n + 1] < POT_HIGH:
            dx = COST_OBS
        if pot[n - nx] < POT_HIGH:
            dy = -COST_OBS
        elif pot[n + nx] < POT_HIGH:
            dy = COST_OBS
    else:
        if pot[n - 1] < POT_HIGH:
            dx += pot[n - 1] - cv
        if pot[n + 1] < POT_HIGH:
            dx += cv - pot[n + 1]
        if pot[n - nx] < POT_HIGH:
            dy += pot[n - nx] - cv
        if pot[n + nx] < POT_HIGH:
            dy += cv - pot[n + nx]
    norm = math.hypot(dx, dy)
    if norm > 0:
        gx[n] = dx / norm
        gy[n] = dy / norm


@nb.njit(cache=True, error_model="numpy")
def _calc_path(pot, nx, ny, start, goal_x, goal_y, cycles):
    """navfn calcPath: descend from `start` (the navigation goal) to the source; returns (k, 2) float cells."""
    ns = nx * ny
    gx = np.zeros(ns, dtype=np.float32)
    gy = np.zeros(ns, dtype=np.float32)
    path = np.empty((cycles + 1, 2), dtype=np.float64)
    npath = 0
    stc = start
    dx = 0.0
    dy = 0.0
    for _ in range(cycles):
        near = stc + int(round(dx)) + nx * int(round(dy))
        near = max(0, min(ns - 1, near))
        if pot[near] < COST_NEUTRAL:
            path[npath, 0] = goal_x
            path[npath, 1] = goal_y
            return path[: npath + 1]
        if stc < nx or stc > ns - nx:
            return path[:0]
        path[npath, 0] = stc % nx + dx
        path[npath, 1] = stc // nx + dy
        npath += 1
        osc = False
        if npath > 2 and path[npath - 1, 0] == path[npath - 3, 0] and path[npath - 1, 1] == path[npath - 3, 1]:
            osc = True
        stcnx = stc + nx
        stcpx = stc - nx
        if (pot[stc] >= POT_HIGH or pot[stc + 1] >= POT_HIGH or pot[stc - 1] >= POT_HIGH
                or pot[stcnx] >= POT_HIGH or pot[stcnx + 1] >= POT_HIGH or pot[stcnx - 1] >= POT_HIGH
                or pot[stcpx] >= POT_HIGH or pot[stcpx + 1] >= POT_HIGH or pot[stcpx - 1] >= POT_HIGH or osc):
            minc = stc
            minp = pot[stc]
            for st in (stcpx - 1, stcpx, stcpx + 1, stc - 1, stc + 1, stcnx - 1, stcnx, stcnx + 1):
                if pot[st] < minp:
                    minp = pot[st]
                    minc = st
            stc = minc
            dx = 0.0
            dy = 0.0
            if pot[stc] >= POT_HIGH:
                return path[:0]
        else:
            _grad_cell(pot, gx, gy, stc, nx, ns)
            _grad_cell(pot, gx, gy, stc + 1, nx, ns)
            _grad_cell(pot, gx, gy, stcnx, nx, ns)
            _grad_cell(pot, gx, gy, stcnx + 1, nx, ns)
            x1 = (1.0 - dx) * gx[stc] + dx * gx[stc + 1]
            x2 = (1.0 - dx) * gx[stcnx] + dx * gx[stcnx + 1]
            x = (1.0 - dy) * x1 + dy * x2
            y1 = (1.0 - dx) * gy[stc] + dx * gy[stc + 1]
            y2 = (1.0 - dx) * gy[stcnx] + dx * gy[stcnx + 1]
            y = (1.0 - dy) * y1 + dy * y2
            if x == 0.0 and y == 0.0:
                return path[:0]
            ss = 0.5 / math.hypot(x, y)
            dx += x * ss
            dy += y * ss
            if dx > 1.0:
                stc += 1
                dx -= 1.0
            if dx < -1.0:
                stc -= 1
                dx += 1.0
            if dy > 1.0:
                stc += nx
                dy -= 1.0
            if dy < -1.0:
                stc -= nx
                dy += 1.0
    return path[:0]


def navfn_plan(costs: np.ndarray, origin: tuple[float, float], res: float, start: tuple[float, float],
               goal: tuple[float, float], allow_unknown: bool = True, navfn_costs: np.ndarray | None = None
               ) -> np.ndarray | None:
    """A plan (k, 2) in world coordinates from `start` (robot) to `goal`, or None if navfn fails.

    costs is a costmap [mx, my]; the robot's own cell is treated as free (NavfnROS clearRobotCell).
    `navfn_costs` may pass the translated costs of this costmap (`_navfn_costs(costs)`) to skip the translation
    when the costmap did not change since the last plan; it is restored before returning."""
    nx, ny = costs.shape
    ox, oy = origin
    smx, smy = int((start[0] - ox) / res), int((start[1] - oy) / res)
    gmx, gmy = int((goal[0] - ox) / res), int((goal[1] - oy) / res)
    if not (0 <= smx < nx and 0 <= smy < ny and 0 <= gmx < nx and 0 <= gmy < ny):
        return None
    cost = _navfn_costs(costs, allow_unknown) if navfn_costs is None else navfn_costs
    source = smy * nx + smx
    target = gmy * nx + gmx
    saved = cost[source]
    if 0 < smx < nx - 1 and 0 < smy < ny - 1:
        cost[source] = COST_NEUTRAL  # the robot cell, cleared to FREE_SPACE, translates to COST_NEUTRAL
    cycles = max(nx * ny // 20, nx + ny)
    try:
        pot, reached = _propagate(cost, nx, ny, source, target, cycles)
    finally:
        cost[source] = saved
    if not reached:
        return None
    cells = _calc_path(pot, nx, ny, target, float(smx), float(smy), nx * ny // 2)
    if len(cells) == 0:
        return None
    # navfn writes origin + cell * res (no half-cell offset); robot -> goal order; the goal pose appended
    pts = np.empty((len(cells) + 1, 2))
    pts[:-1, 0] = ox + cells[::-1, 0] * res
    pts[:-1, 1] = oy + cells[::-1, 1] * res
    pts[-1] = goal
    return pts


class NavfnPlanner:
    """navfn bound to one costmap; keeps the translated costs while the costmap's version is unchanged."""

    def __init__(self, allow_unknown: bool = True):
        self.allow_unknown = allow_unknown
        self._version: int | None = None
        self._costs: np.ndarray | None = None

    def plan(self, costmap, start: tuple[float, float], goal: tuple[float, float]) -> np.ndarray | None:
        if self._version != costmap.version or self._costs is None:
            self._costs = _navfn_costs(costmap.costs, self.allow_unknown)
            self._version = costmap.version
        return navfn_plan(costmap.costs, (costmap.ox, costmap.oy), costmap.res, start, goal, self.allow_unknown,
                          self._costs)
