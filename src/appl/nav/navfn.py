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
def _propagate(cost, nx, ny, source, target, cycles, pot, pending, touched):
    """navfn propNavFnDijkstra from `source` (the robot) until `target` (the goal) has a potential.

    The three priority blocks (current, next, over threshold) live in one (3, PRIORITY_BUF) array and are
    swapped by index, which keeps the loop free of array reassignments. `pot` (all POT_HIGH) and `pending` (all
    False) are work arrays kept between plans; every cell given a potential is listed in `touched`, so that
    `_reset` can restore them in time proportional to the search, not to the map. Returns (reached, n_touched)."""
    ns = nx * ny
    bufs = np.empty((3, PRIORITY_BUF), dtype=np.int32)
    ends = np.zeros(3, dtype=np.int64)
    ic, inx, iov = 0, 1, 2  # which row is current / next / over
    pot[source] = 0.0
    touched[0] = source
    nt = 1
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
                if pot[n] >= POT_HIGH:
                    touched[nt] = n
                    nt += 1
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
    for r in range(3):  # cells still queued keep their pending flag: clear it for the next plan
        for q in range(ends[r]):
            pending[bufs[r, q]] = False
    return reached, nt


@nb.njit(cache=True, error_model="numpy")
def _reset(pot, touched, nt):
    for q in range(nt):
        pot[touched[q]] = POT_HIGH


@nb.njit(cache=True, inline="always", error_model="numpy")
def _grad_cell(pot, n, nx, ns):
    """navfn gradCell: the normalised potential gradient at cell n (0, 0 on the first and last rows). navfn
    caches it per cell; it depends on `pot` alone, so computing it afresh gives the same numbers."""
    if n < nx or n > ns - nx:
        return 0.0, 0.0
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
        return np.float32(dx / norm), np.float32(dy / norm)
    return 0.0, 0.0


@nb.njit(cache=True, error_model="numpy")
def _calc_path(pot, nx, ny, start, goal_x, goal_y, cycles):
    """navfn calcPath: descend from `start` (the navigation goal) to the source; returns (k, 2) float cells."""
    ns = nx * ny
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
            g00x, g00y = _grad_cell(pot, stc, nx, ns)
            g10x, g10y = _grad_cell(pot, stc + 1, nx, ns)
            g01x, g01y = _grad_cell(pot, stcnx, nx, ns)
            g11x, g11y = _grad_cell(pot, stcnx + 1, nx, ns)
            x1 = (1.0 - dx) * g00x + dx * g10x
            x2 = (1.0 - dx) * g01x + dx * g11x
            x = (1.0 - dy) * x1 + dy * x2
            y1 = (1.0 - dx) * g00y + dx * g10y
            y2 = (1.0 - dx) * g01y + dx * g11y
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
               goal: tuple[float, float], allow_unknown: bool = True, navfn_costs: np.ndarray | None = None,
               work: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray | None:
    """A plan (k, 2) in world coordinates from `start` (robot) to `goal`, or None if navfn fails.

    costs is a costmap [mx, my]; the robot's own cell is treated as free (NavfnROS clearRobotCell).
    `navfn_costs` may pass the translated costs of this costmap (`_navfn_costs(costs)`) to skip the translation
    when the costmap did not change since the last plan; it is restored before returning. `work` may pass the
    (potential, pending, touched) arrays of `work_arrays(nx * ny)` to reuse; they are restored too."""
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
    if work is not None and min(work[0].size, work[1].size, work[2].size - 1) < nx * ny:
        raise ValueError(f"navfn_plan: work arrays for {work[0].size} cells, the costmap has {nx * ny}; "
                         "make them with work_arrays(nx * ny)")
    pot, pending, touched = work if work is not None else work_arrays(nx * ny)
    nt = 0
    try:
        reached, nt = _propagate(cost, nx, ny, source, target, cycles, pot, pending, touched)
        cells = _calc_path(pot, nx, ny, target, float(smx), float(smy), nx * ny // 2) if reached else None
    finally:
        cost[source] = saved
        if nt > 0:
            _reset(pot, touched, nt)
        else:  # interrupted inside the search: restore the work arrays in full
            pot[:] = POT_HIGH
            pending[:] = False
    if cells is None:
        return None
    if len(cells) == 0:
        return None
    # navfn writes origin + cell * res (no half-cell offset); robot -> goal order; the goal pose appended
    pts = np.empty((len(cells) + 1, 2))
    pts[:-1, 0] = ox + cells[::-1, 0] * res
    pts[:-1, 1] = oy + cells[::-1, 1] * res
    pts[-1] = goal
    return pts


def work_arrays(ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """navfn's potential (all POT_HIGH), pending flags (all False) and the list of touched cells."""
    return np.full(ns, POT_HIGH, dtype=np.float32), np.zeros(ns, dtype=np.bool_), np.empty(ns + 1, dtype=np.int32)


class NavfnPlanner:
    """navfn bound to one costmap; keeps the translated costs while the costmap's version is unchanged."""

    def __init__(self, allow_unknown: bool = True):
        self.allow_unknown = allow_unknown
        self._version: int | None = None
        self._costs: np.ndarray | None = None
        self._work: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def plan(self, costmap, start: tuple[float, float], goal: tuple[float, float]) -> np.ndarray | None:
        if self._version != costmap.version or self._costs is None or self._costs.size != costmap.costs.size:
            self._costs = _navfn_costs(costmap.costs, self.allow_unknown)
            self._version = costmap.version
        if self._work is None or self._work[0].size != costmap.costs.size:
            self._work = work_arrays(costmap.costs.size)
        return navfn_plan(costmap.costs, (costmap.ox, costmap.oy), costmap.res, start, goal, self.allow_unknown,
                          self._costs, self._work)
