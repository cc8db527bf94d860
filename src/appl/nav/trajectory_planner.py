"""base_local_planner::TrajectoryPlanner with `dwa: true`, as the Jackal ships it (ros nav reference, section 2).

One control cycle (`TrajectoryPlanner.find_best_path`):
  MapGrid path and goal fields (4-connected BFS cell counts, C.4) from the transformed, pruned plan ->
  forward samples (vx in [vmin, vmax] x {straight, omega_min + j*d_omega, j < vtheta_samples - 1}) ->
  in-place rotations chosen by the heading-lookahead goal distance -> escape/backup when nothing is valid.
Cost C = pdist * path_dist + gdist * goal_dist + occdist * max footprint cost (pdist, gdist x res only
with `meter_scoring_effective`; the source leaves it undefined on a running robot, docs/ros_source_notes.md).
Rollouts ramp from the odometry velocity at the acceleration limits.

Exact optimisations (the chosen command is unchanged):
  * a rollout stops as soon as occdist * (running max cost) exceeds the best valid cost, since the path and
    goal terms are >= 0;
  * the padded-footprint perimeter is not rasterised when every cell within the circumscribed radius (+1
    cell) of the centre is free: its cost is then 0 by construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from appl.nav.costmap import polygon_cells

PRUNED = -9.0


@dataclass
class TrajectoryPlannerConfig:
    acc_lim_x: float = 10.0
    acc_lim_theta: float = 20.0
    min_vel_x: float = 0.1
    min_in_place_vel_theta: float = 0.314
    escape_vel: float = -0.5
    sim_time: float = 2.0
    sim_granularity: float = 0.02
    angular_sim_granularity: float = 0.02
    controller_frequency: float = 20.0
    heading_lookahead: float = 0.325
    oscillation_reset_dist: float = 0.05
    escape_reset_dist: float = 0.1
    escape_reset_theta: float = 0.1
    xy_goal_tolerance: float = 0.25
    yaw_goal_tolerance: float = 0.157
    latch_xy_goal_tolerance: bool = False
    prune_plan: bool = True
    # The wrapper's init-time rotation cap for the goal rotation (max_rotational_vel unset -> 1.0); it is not
    # updated by dynamic_reconfigure (reference 2.8).
    max_rotational_vel: float = 1.0
    # Whether pdist/gdist are multiplied by the costmap resolution on a running robot. ROS Noetic: the wrapper's
    # initialize scales the biases it passes to the constructor, but the constructor never stores `meter_scoring_`,
    # and the dynamic_reconfigure callback that runs at start-up (and on every update) resets the biases to the
    # unscaled config values and scales them only `if (meter_scoring_)`, an uninitialised member
    # (docs/ros_source_notes.md). False (the member false): the unscaled biases, which reproduce Gazebo's default
    # Jackal under both BARN protocols; True: the scaling the Jackal's `meter_scoring: true` intends (docs/fidelity.md).
    meter_scoring_effective: bool = False
    exact_pruning: bool = True  # the exact optimisations above; False = plain loops (for tests)
    # Safety (named deviation): ROS lets the dynamic window start above a freshly lowered max_vel_x and descend
    # at acc_lim_x * sim_period per cycle (reference 2.4/7), so for a few cycles it commands more than the active
    # max_vel_x. APPL's promise is that the planner never exceeds its limits, so by default the command is
    # clamped to [escape_vel, max_vel_x] x [-w_max, w_max]; the base then brakes at its own limits.
    enforce_velocity_limits: bool = True


@dataclass
class PlannerParams:
    """The tunable subset (what APPL changes through dynamic_reconfigure)."""

    max_vel_x: float = 0.5
    max_vel_theta: float = 1.57  # min_vel_theta is set to -max_vel_theta, as APPL does
    vx_samples: int = 6
    vtheta_samples: int = 20
    occdist_scale: float = 0.1
    pdist_scale: float = 0.75
    gdist_scale: float = 1.0


# ------------------------------------------------------------------------------------------ map grid (C.4)
@nb.njit(cache=True, error_model="numpy")
def densify_plan(px, py, res):
    """MapGrid::adjustPlanResolution."""
    n = px.shape[0]
    if n == 0:
        return px, py
    outx = [px[0]]
    outy = [py[0]]
    lx = px[0]
    ly = py[0]
    for i in range(1, n):
        d2 = (px[i] - lx) ** 2 + (py[i] - ly) ** 2
        if d2 > res * res:
            steps = int(math.ceil(math.sqrt(d2) / res)) - 1
            ddx = (px[i] - lx) / steps
            ddy = (py[i] - ly) / steps
            for j in range(1, steps):
                outx.append(lx + j * ddx)
                outy.append(ly + j * ddy)
        outx.append(px[i])
        outy.append(py[i])
        lx = px[i]
        ly = py[i]
    return np.array(outx), np.array(outy)


@nb.njit(cache=True, error_model="numpy")
def map_grid(costs, px, py, ox, oy, res, within_robot, local_goal_only, dist, qx, qy):
    """Path field (every in-map plan cell of the first run seeded) or goal field (only the last one), written
    into `dist` (int32 [mx, my]). qx, qy (int32, nx*ny) are the BFS queue. A cell is "marked" once its value
    differs from the unreachable sentinel N+1, which is exactly MapGrid's target_mark. Returns (gx, gy, started)."""
    nx, ny = costs.shape
    n_cells = nx * ny
    unreach = n_cells + 1
    dist[:, :] = unreach
    tail = 0
    started = False
    gx = -1
    gy = -1
    for k in range(px.shape[0]):
        wx = px[k]
        wy = py[k]
        if wx >= ox and wy >= oy:
            mx = int((wx - ox) / res)
            my = int((wy - oy) / res)
            if mx < nx and my < ny and costs[mx, my] != 255:
                started = True
                if local_goal_only:
                    gx = mx
                    gy = my
                elif dist[mx, my] != 0:
                    dist[mx, my] = 0
                    qx[tail] = mx
                    qy[tail] = my
                    tail += 1
                continue
        if started:
            break
    if local_goal_only and gx >= 0:
        dist[gx, gy] = 0
        qx[tail] = gx
        qy[tail] = gy
        tail += 1
    head = 0
    while head < tail:
        cx = qx[head]
        cy = qy[head]
        head += 1
        nd = dist[cx, cy] + 1
        for k in range(4):
            ax = cx
            ay = cy
            if k == 0:
                if cx == 0:
                    continue
                ax = cx - 1
            elif k == 1:
                if cx == nx - 1:
                    continue
                ax = cx + 1
            elif k == 2:
                if cy == 0:
                    continue
                ay = cy - 1
            else:
                if cy == ny - 1:
                    continue
                ay = cy + 1
            if dist[ax, ay] != unreach:
                continue
            c = costs[ax, ay]
            if (c == 254 or c == 253 or c == 255) and not within_robot[ax, ay]:
                dist[ax, ay] = n_cells
                continue
            dist[ax, ay] = nd
            qx[tail] = ax
            qy[tail] = ay
            tail += 1
    return gx, gy, started


@nb.njit(cache=True, error_model="numpy")
def cost_sats(costs):
    """Summed-area tables, shape (2, nx+1, ny+1), of (cost > 0) and (cost == 254): O(1) box queries."""
    nx, ny = costs.shape
    sat = np.zeros((2, nx + 1, ny + 1), dtype=np.int32)
    for i in range(nx):
        row = 0
        rowl = 0
        for j in range(ny):
            c = costs[i, j]
            if c > 0:
                row += 1
            if c == 254:
                rowl += 1
            sat[0, i + 1, j + 1] = sat[0, i, j + 1] + row
            sat[1, i + 1, j + 1] = sat[1, i, j + 1] + rowl
    return sat


# ------------------------------------------------------------------------------------------ footprint (C.2)
@nb.njit(cache=True, inline="always", error_model="numpy")
def _map_cell(wx, wy, ox, oy, res, nx, ny):
    """worldToMap: the cell of (wx, wy), or (-1, -1) off the map."""
    if wx < ox or wy < oy:
        return -1, -1
    mx = int((wx - ox) / res)
    my = int((wy - oy) / res)
    if mx >= nx or my >= ny:
        return -1, -1
    return mx, my


@nb.njit(cache=True, error_model="numpy")
def _line_cost(costs, x0, y0, x1, y1):
    """CostmapModel::lineCost over base_local_planner's LineIterator (both ends included)."""
    dx = abs(x1 - x0)
    dy = abs(y1 - y0)
    xinc = 1 if x1 >= x0 else -1
    yinc = 1 if y1 >= y0 else -1
    x = x0
    y = y0
    best = 0.0
    if dx >= dy:
        num = dx // 2
        for _ in range(dx + 1):
            c = costs[x, y]
            if c == 254:
                return -1.0
            if c == 255:
                return -2.0
            if c > best:
                best = c
            num += dy
            if num >= dx:
                num -= dx
                y += yinc
            x += xinc
    else:
        num = dy // 2
        for _ in range(dy + 1):
            c = costs[x, y]
            if c == 254:
                return -1.0
            if c == 255:
                return -2.0
            if c > best:
                best = c
            num += dx
            if num >= dy:
                num -= dy
                x += xinc
            y += yinc
    return best


@nb.njit(cache=True, error_model="numpy")
def footprint_cost(costs, ox, oy, res, fp, x, y, th, near, near_k, occ_floor=0.0):
    """CostmapModel::footprintCost of the polygon `fp` (robot frame) at pose (x, y, th).

    near: (2, nx+1, ny+1) summed-area tables of non-free and lethal cells (see `cost_sats`), near_k the
    half-width in cells of a box that contains every perimeter cell (0 disables the shortcuts). When the box
    is free the cost is 0; when it holds no lethal cell and the caller's running maximum `occ_floor` is
    already 253, the perimeter cannot change that maximum and `occ_floor` is returned. Both are exact."""
    nx, ny = costs.shape
    cmx, cmy = _map_cell(x, y, ox, oy, res, nx, ny)
    if cmx < 0:
        return -3.0
    if near_k > 0 and near_k <= cmx < nx - near_k and near_k <= cmy < ny - near_k:
        # every perimeter cell lies within near_k cells of the centre: if that box is free the cost is 0
        x0 = cmx - near_k
        x1 = cmx + near_k + 1
        y0 = cmy - near_k
        y1 = cmy + near_k + 1
        if near[0, x1, y1] - near[0, x0, y1] - near[0, x1, y0] + near[0, x0, y0] == 0:
            return 0.0
        if occ_floor >= 253.0 and near[1, x1, y1] - near[1, x0, y1] - near[1, x1, y0] + near[1, x0, y0] == 0:
            return occ_floor
    c = math.cos(th)
    s = math.sin(th)
    n = fp.shape[0]
    best = 0.0
    for k in range(n):
        kk = (k + 1) % n
        ax = x + c * fp[k, 0] - s * fp[k, 1]
        ay = y + s * fp[k, 0] + c * fp[k, 1]
        bx = x + c * fp[kk, 0] - s * fp[kk, 1]
        by = y + s * fp[kk, 0] + c * fp[kk, 1]
        if ax < ox or ay < oy or bx < ox or by < oy:
            return -3.0
        x0 = int((ax - ox) / res)
        y0 = int((ay - oy) / res)
        x1 = int((bx - ox) / res)
        y1 = int((by - oy) / res)
        if x0 >= nx or y0 >= ny or x1 >= nx or y1 >= ny:
            return -3.0
        lc = _line_cost(costs, x0, y0, x1, y1)
        if lc < 0:
            return lc
        if lc > best:
            best = lc
    return best


# ------------------------------------------------------------------------------------------ rollouts (2.5)
@nb.njit(cache=True, inline="always", error_model="numpy")
def _new_vel(vg, vi, a, dt):
    if vg - vi >= 0:
        return min(vg, vi + a * dt)
    return max(vg, vi - a * dt)


@nb.njit(cache=True, inline="always", error_model="numpy")
def _n_steps(sx, sth, sim_time, gran, ang_gran):
    n = int(max(abs(sx) * sim_time / gran, abs(sth) / ang_gran) + 0.5)
    return n if n > 0 else 1


@nb.njit(cache=True, inline="always", error_model="numpy")
def _advance(xi, yi, thi, vxi, vthi, sx, sth, acc_x, acc_th, dt):
    """One step of generateTrajectory's kinematics; rollout and end_bound share it, so their poses agree bit for
    bit."""
    vxi = _new_vel(sx, vxi, acc_x, dt)
    vthi = _new_vel(sth, vthi, acc_th, dt)
    xi = xi + vxi * math.cos(thi) * dt
    yi = yi + vxi * math.sin(thi) * dt
    thi = thi + vthi * dt
    return xi, yi, thi, vxi, vthi


@nb.njit(cache=True, error_model="numpy")
def rollout(costs, pdist, gdist, ox, oy, res, fp, near, near_k, x, y, th, vx, vth, sx, sth, acc_x, acc_th,
            sim_time, gran, ang_gran, w_p, w_g, w_o, bound, out_end, base=0.0):
    """generateTrajectory. Returns the cost (-1 footprint/off-map, -2 no path, PRUNED when it cannot beat
    `bound`), and writes the last scored pose into out_end. `base` is a lower bound of the final path and goal
    terms (`end_bound`), so base + w_o * occ bounds the cost from below as the rollout proceeds."""
    nx, ny = costs.shape
    impossible = nx * ny
    n = _n_steps(sx, sth, sim_time, gran, ang_gran)
    dt = sim_time / n
    occ = 0.0
    pd = 0.0
    gd = 0.0
    xi = x
    yi = y
    thi = th
    vxi = vx
    vthi = vth
    out_end[0] = x
    out_end[1] = y
    out_end[2] = th
    for _ in range(n):
        mx, my = _map_cell(xi, yi, ox, oy, res, nx, ny)
        if mx < 0:
            return -1.0
        fc = footprint_cost(costs, ox, oy, res, fp, xi, yi, thi, near, near_k, occ)
        if fc < 0:
            return -1.0
        cc = float(costs[mx, my])
        if fc > occ:
            occ = fc
        if cc > occ:
            occ = cc
        if base + w_o * occ > bound:
            return PRUNED
        pd = pdist[mx, my]
        gd = gdist[mx, my]
        if impossible <= gd or impossible <= pd:
            return -2.0
        out_end[0] = xi
        out_end[1] = yi
        out_end[2] = thi
        xi, yi, thi, vxi, vthi = _advance(xi, yi, thi, vxi, vthi, sx, sth, acc_x, acc_th, dt)
    return w_p * pd + w_g * gd + w_o * occ


@nb.njit(cache=True, error_model="numpy")
def end_bound(costs, pdist, gdist, ox, oy, res, x, y, th, vx, vth, sx, sth, acc_x, acc_th, sim_time, gran,
              ang_gran, w_p, w_g):
    """`rollout`'s kinematics alone (the same arithmetic, so the same poses bit for bit): w_p pd + w_g gd at the
    last scored pose, which bounds the rollout's cost from below (occ >= 0); -1 when the rollout cannot be valid
    (a pose off the map, or an end cell with no path)."""
    nx, ny = costs.shape
    impossible = nx * ny
    n = _n_steps(sx, sth, sim_time, gran, ang_gran)
    dt = sim_time / n
    xi = x
    yi = y
    thi = th
    vxi = vx
    vthi = vth
    mx = 0
    my = 0
    for _ in range(n):
        mx, my = _map_cell(xi, yi, ox, oy, res, nx, ny)
        if mx < 0:
            return -1.0
        xi, yi, thi, vxi, vthi = _advance(xi, yi, thi, vxi, vthi, sx, sth, acc_x, acc_th, dt)
    pd = pdist[mx, my]
    gd = gdist[mx, my]
    if impossible <= gd or impossible <= pd:
        return -1.0
    return w_p * pd + w_g * gd


@nb.njit(cache=True, error_model="numpy")
def _shortest_angle(a, b):
    d = b - a
    return math.atan2(math.sin(d), math.cos(d))


@nb.njit(cache=True, error_model="numpy")
def _forward_best_first(costs, pdist, gdist, ox, oy, res, fp, near, near_k, x, y, th, vx, vth, vmin_x, dvx,
                        vmin_th, dvth, acc_x, acc_th, vx_samples, vth_samples, sim_time, gran, ang_gran, w_p, w_g,
                        w_o, counts):
    """The forward samples of createTrajectories, with the same winner as ROS's loop (the lowest cost, the
    earliest sample among equal costs), found best-first: every sample's end-cell bound (`end_bound`) first,
    then full rollouts in increasing bound order, skipping a sample once its bound shows it cannot be that winner."""
    nf = vx_samples * vth_samples
    lbs = np.empty(nf)
    svx = np.empty(nf)
    sth = np.empty(nf)
    k = 0
    vx_s = vmin_x
    for _i in range(vx_samples):
        th_s = 0.0
        for j in range(vth_samples):
            svx[k] = vx_s
            sth[k] = th_s
            lbs[k] = end_bound(costs, pdist, gdist, ox, oy, res, x, y, th, vx, vth, vx_s, th_s, acc_x, acc_th,
                               sim_time, gran, ang_gran, w_p, w_g)
            k += 1
            th_s = vmin_th + j * dvth  # straight first, then omega_min + k*dvth, as in the plain loop
        vx_s += dvx
    order = np.argsort(lbs, kind="mergesort")  # stable: equal bounds keep the sample order
    end = np.empty(3)
    best_cost = -1.0
    best_k = -1
    for q in range(nf):
        i = order[q]
        lb = lbs[i]
        if lb < 0:  # cannot be valid
            counts[1] += 1
            continue
        if best_cost >= 0:
            if lb > best_cost:  # every later bound is at least this one
                counts[1] += nf - q
                break
            if lb == best_cost and i > best_k:
                counts[1] += 1
                continue
        bound = best_cost if best_cost >= 0 else np.inf
        c = rollout(costs, pdist, gdist, ox, oy, res, fp, near, near_k, x, y, th, vx, vth, svx[i], sth[i],
                    acc_x, acc_th, sim_time, gran, ang_gran, w_p, w_g, w_o, bound, end, lb)
        counts[0] += 1
        if c == PRUNED:
            counts[1] += 1
        if c >= 0 and (best_cost < 0 or c < best_cost or (c == best_cost and i < best_k)):
            best_cost = c
            best_k = i
    if best_k < 0:
        return -1.0, 0.0, 0.0
    return best_cost, svx[best_k], sth[best_k]


@nb.njit(cache=True, error_model="numpy")
def create_trajectories(costs, pdist, gdist, ox, oy, res, fp, near, near_k, x, y, th, vx, vth,
                        max_vel_x, min_vel_x, max_vel_th, min_vel_th, min_in_place, acc_x, acc_th, sim_period,
                        vx_samples, vth_samples, sim_time, gran, ang_gran, w_p, w_g, w_o, heading_lookahead,
                        escape_vel, final_valid, fgx, fgy, flags, fstate, prune, counts):
    """TrajectoryPlanner::createTrajectories (dwa, non-holonomic). Returns (cost, vx, vtheta).

    flags: int64[5] rotating_left, rotating_right, stuck_left, stuck_right, escaping (updated in place)
    fstate: float64[8] prev_x, prev_y, escape_x, escape_y, escape_th, oscillation_reset_dist,
            escape_reset_dist, escape_reset_theta
    counts: int64[2] rollouts evaluated, rollouts pruned (statistics)"""
    nx, ny = costs.shape
    end = np.empty(3)
    vmax_x = max_vel_x
    if final_valid:
        vmax_x = min(vmax_x, math.hypot(fgx - x, fgy - y) / sim_time)
    vmax_x = max(min(vmax_x, vx + acc_x * sim_period), min_vel_x)
    vmin_x = max(min_vel_x, vx - acc_x * sim_period)
    vmax_th = min(max_vel_th, vth + acc_th * sim_period)
    vmin_th = max(min_vel_th, vth - acc_th * sim_period)
    dvx = (vmax_x - vmin_x) / (vx_samples - 1) if vx_samples > 1 else 0.0
    dvth = (vmax_th - vmin_th) / (vth_samples - 1) if vth_samples > 1 else 0.0
    best_cost = -1.0
    best_vx = 0.0
    best_vth = 0.0
    inf = np.inf
    if flags[4] == 0 and prune:  # not escaping; exact best-first order (see below)
        best_cost, best_vx, best_vth = _forward_best_first(
            costs, pdist, gdist, ox, oy, res, fp, near, near_k, x, y, th, vx, vth, vmin_x, dvx, vmin_th, dvth,
            acc_x, acc_th, vx_samples, vth_samples, sim_time, gran, ang_gran, w_p, w_g, w_o, counts)
    elif flags[4] == 0:  # not escaping
        vx_s = vmin_x
        for _i in range(vx_samples):
            th_s = 0.0
            for j in range(vth_samples):
                bound = best_cost if (prune and best_cost >= 0) else inf
                c = rollout(costs, pdist, gdist, ox, oy, res, fp, near, near_k, x, y, th, vx, vth, vx_s, th_s,
                            acc_x, acc_th, sim_time, gran, ang_gran, w_p, w_g, w_o, bound, end)
                counts[0] += 1
                if c == PRUNED:
                    counts[1] += 1
                if c >= 0 and (c < best_cost or best_cost < 0):
                    best_cost = c
                    best_vx = vx_s
                    best_vth = th_s
                # straight first, then omega_min + k*dvth for k = 0 .. vth_samples-2
                th_s = vmin_th + j * dvth
            vx_s += dvx
    # in-place rotations
    heading_dist = inf
    th_s = vmin_th
    for _i in range(vth_samples):
        lim = max(th_s, min_in_place) if th_s > 0 else min(th_s, -min_in_place)
        bound = best_cost if (prune and best_cost >= 0) else inf
        base = 0.0
        if bound < inf:
            base = end_bound(costs, pdist, gdist, ox, oy, res, x, y, th, vx, vth, 0.0, lim, acc_x, acc_th,
                             sim_time, gran, ang_gran, w_p, w_g)
            if base < 0 or base > bound:  # invalid, or its cost exceeds the best: it cannot be accepted (<=)
                counts[1] += 1
                th_s += dvth
                continue
        c = rollout(costs, pdist, gdist, ox, oy, res, fp, near, near_k, x, y, th, vx, vth, 0.0, lim,
                    acc_x, acc_th, sim_time, gran, ang_gran, w_p, w_g, w_o, bound, end, base)
        counts[0] += 1
        if c == PRUNED:
            counts[1] += 1
        if c >= 0 and (c <= best_cost or best_cost < 0) and (th_s > dvth or th_s < -dvth):
            xr = end[0] + heading_lookahead * math.cos(end[2])
            yr = end[1] + heading_lookahead * math.sin(end[2])
            mx, my = _map_cell(xr, yr, ox, oy, res, nx, ny)
            if mx >= 0:
                ahead = float(gdist[mx, my])
                # a rotation away from a side flagged as stuck is not taken
                if ahead < heading_dist and ((th_s < 0 and flags[2] == 0) or (th_s > 0 and flags[3] == 0)):
                    best_cost = c
                    best_vx = 0.0
                    best_vth = lim
                    heading_dist = ahead
        th_s += dvth
    if best_cost >= 0:
        if not best_vx > 0:
            if best_vth < 0:
                if flags[1]:
                    flags[3] = 1
                flags[1] = 1
            elif best_vth > 0:
                if flags[0]:
                    flags[2] = 1
                flags[0] = 1
            fstate[0] = x
            fstate[1] = y
        if math.hypot(x - fstate[0], y - fstate[1]) > fstate[5]:
            flags[0] = 0
            flags[1] = 0
            flags[2] = 0
            flags[3] = 0
        if math.hypot(x - fstate[2], y - fstate[3]) > fstate[6] or abs(_shortest_angle(fstate[4], th)) > fstate[7]:
            flags[4] = 0
        return best_cost, best_vx, best_vth
    # nothing valid: back up at escape_vel, even through a footprint collision
    c = rollout(costs, pdist, gdist, ox, oy, res, fp, near, near_k, x, y, th, vx, vth, escape_vel, 0.0,
                acc_x, acc_th, sim_time, gran, ang_gran, w_p, w_g, w_o, inf, end)
    counts[0] += 1
    if math.hypot(x - fstate[0], y - fstate[1]) > fstate[5]:
        flags[0] = 0
        flags[1] = 0
        flags[2] = 0
        flags[3] = 0
    if flags[4] == 0 and c > -2.0:
        fstate[2] = x
        fstate[3] = y
        fstate[4] = th
        flags[4] = 1
    if math.hypot(x - fstate[2], y - fstate[3]) > fstate[6] or abs(_shortest_angle(fstate[4], th)) > fstate[7]:
        flags[4] = 0
    if c == -1.0:
        c = 1.0
    return c, escape_vel, 0.0


# ------------------------------------------------------------------------------------------ python wrapper
def transform_and_prune(plan: np.ndarray, x: float, y: float, half_size: float, prune: bool
                        ) -> tuple[np.ndarray, np.ndarray]:
    """goal_functions transformGlobalPlan (the frames coincide here) then prunePlan.

    Returns (transformed plan, the stored global plan after pruning)."""
    d2 = (plan[:, 0] - x) ** 2 + (plan[:, 1] - y) ** 2
    thr = half_size * half_size
    i = 0
    n = len(plan)
    while i < n and d2[i] > thr:
        i += 1
    j = i
    while j < n:
        j += 1
        if d2[j - 1] > thr:
            break
    transformed = plan[i:j]
    if prune and len(transformed):
        # prunePlan erases from the front of both lists in lockstep until a point is within 1 m
        td2 = d2[i:j]
        k = 0
        while k < len(transformed) and td2[k] >= 1.0:
            k += 1
        transformed = transformed[k:]
        plan = plan[k:]
    return transformed, plan


class TrajectoryPlanner:
    """TrajectoryPlannerROS + TrajectoryPlanner state (oscillation and escape flags, goal latch)."""

    def __init__(self, cfg: TrajectoryPlannerConfig, padded_footprint: np.ndarray, params: PlannerParams):
        self.cfg = cfg
        self.footprint = np.ascontiguousarray(padded_footprint, dtype=np.float64)
        self.params = params
        self.flags = np.zeros(5, dtype=np.int64)
        self.fstate = np.zeros(8)
        self.fstate[5] = cfg.oscillation_reset_dist
        self.fstate[6] = cfg.escape_reset_dist
        self.fstate[7] = cfg.escape_reset_theta
        self.plan: np.ndarray | None = None  # stored global plan (pruned in place like ROS)
        self.plan_goal_yaw = 0.0
        self.reached_goal = False
        self.rotating_to_goal = False
        self.xy_latch = False
        self.counts = np.zeros(2, dtype=np.int64)
        self.last_path_field: np.ndarray | None = None
        self.last_goal_field: np.ndarray | None = None
        self._circ = float(np.max(np.hypot(self.footprint[:, 0], self.footprint[:, 1])))
        self._buf: tuple | None = None  # reused work arrays for the distance fields

    def reconfigure(self) -> None:
        """TrajectoryPlannerROS::reconfigureCB: TrajectoryPlanner::reconfigure copies every cfg value (the biases
        re-scaled as `meter_scoring_effective` says, which this planner applies at scoring time), then the wrapper
        clears `reached_goal_`. No other planner state (oscillation, stuck and escape flags, the plan, the goal
        rotation) is touched. docs/ros_source_notes.md has the source lines."""
        self.reached_goal = False

    def set_plan(self, plan: np.ndarray, goal_yaw: float) -> None:
        """setPlan: a new global plan; clears the goal latch (not the oscillation/escape flags)."""
        self.plan = plan
        self.plan_goal_yaw = goal_yaw
        self.reached_goal = False
        self.xy_latch = False

    def compute_velocity(self, costmap, pose: np.ndarray, vel: tuple[float, float]) -> tuple[bool, float, float]:
        """computeVelocityCommands: (ok, v, w). ok False -> move_base replans / goes to recovery."""
        if self.plan is None or len(self.plan) == 0:
            return False, 0.0, 0.0
        cfg = self.cfg
        x, y = float(pose[0]), float(pose[1])
        half = max(costmap.nx, costmap.ny) * costmap.res / 2.0
        transformed, self.plan = transform_and_prune(self.plan, x, y, half, cfg.prune_plan)
        if len(transformed) == 0:
            return False, 0.0, 0.0
        gx, gy = float(transformed[-1, 0]), float(transformed[-1, 1])
        goal_is_final = len(self.plan) > 0 and self.plan[-1, 0] == gx and self.plan[-1, 1] == gy
        goal_yaw = self.plan_goal_yaw if goal_is_final else 0.0
        if self.xy_latch or math.hypot(gx - x, gy - y) <= cfg.xy_goal_tolerance:
            return self._goal_handling(costmap, transformed, pose, vel, goal_yaw)
        cost, v, w = self.find_best_path(costmap, transformed, pose, vel)
        if cost < 0:
            return False, 0.0, 0.0
        if cfg.enforce_velocity_limits:
            p = self.params
            v = min(max(v, min(cfg.escape_vel, 0.0)), max(p.max_vel_x, cfg.min_vel_x))
            wmax = max(p.max_vel_theta, cfg.min_in_place_vel_theta)
            w = min(max(w, -wmax), wmax)
        return True, v, w

    def find_best_path(self, costmap, plan: np.ndarray, pose: np.ndarray, vel: tuple[float, float]
                       ) -> tuple[float, float, float]:
        cfg, p = self.cfg, self.params
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        costs = costmap.costs
        res = costmap.res

        c, s = math.cos(th), math.sin(th)
        fx = x + c * self.footprint[:, 0] - s * self.footprint[:, 1]
        fy = y + s * self.footprint[:, 0] + c * self.footprint[:, 1]
        if self._buf is None or self._buf[0].shape != costs.shape:
            self._buf = (np.empty(costs.shape, np.int32), np.empty(costs.shape, np.int32),
                         np.empty(costs.size, np.int32), np.empty(costs.size, np.int32),
                         np.zeros(costs.shape, np.bool_))
        pdist, gdist, qx, qy, within = self._buf
        cells = polygon_cells(fx, fy, costmap.ox, costmap.oy, res, costmap.nx, costmap.ny, True)
        within[:, :] = False
        within[cells[:, 0], cells[:, 1]] = True
        px, py = densify_plan(np.ascontiguousarray(plan[:, 0]), np.ascontiguousarray(plan[:, 1]), res)
        map_grid(costs, px, py, costmap.ox, costmap.oy, res, within, False, pdist, qx, qy)
        map_grid(costs, px, py, costmap.ox, costmap.oy, res, within, True, gdist, qx, qy)
        self.last_path_field = pdist
        self.last_goal_field = gdist
        if cfg.exact_pruning:
            k = int(math.ceil(self._circ / res)) + 1
            near = cost_sats(costs)
        else:
            k = 0
            near = np.zeros((2, 1, 1), dtype=np.int32)
        scale = res if cfg.meter_scoring_effective else 1.0
        fgx, fgy = float(plan[-1, 0]), float(plan[-1, 1])
        cost, v, w = create_trajectories(
            costs, pdist, gdist, costmap.ox, costmap.oy, res, self.footprint, near, k, x, y, th,
            float(vel[0]), float(vel[1]), float(p.max_vel_x), cfg.min_vel_x, float(p.max_vel_theta),
            -float(p.max_vel_theta), cfg.min_in_place_vel_theta, cfg.acc_lim_x, cfg.acc_lim_theta,
            1.0 / cfg.controller_frequency, int(p.vx_samples), int(p.vtheta_samples), cfg.sim_time,
            cfg.sim_granularity, cfg.angular_sim_granularity, p.pdist_scale * scale, p.gdist_scale * scale,
            p.occdist_scale, cfg.heading_lookahead, cfg.escape_vel, True, fgx, fgy, self.flags, self.fstate,
            cfg.exact_pruning, self.counts)
        if cost < 0:
            return cost, 0.0, 0.0
        return cost, v, w

    def check_trajectory(self, costmap, pose: np.ndarray, vel: tuple[float, float], v: float, w: float) -> bool:
        """checkTrajectory: score (v, w) alone with the full cost function; valid if cost >= 0."""
        cfg, p = self.cfg, self.params
        if self.last_path_field is None:
            return False
        res = costmap.res
        scale = res if cfg.meter_scoring_effective else 1.0
        end = np.empty(3)
        c = rollout(costmap.costs, self.last_path_field, self.last_goal_field, costmap.ox, costmap.oy, res,
                    self.footprint, np.zeros((2, 1, 1), dtype=np.int32), 0, float(pose[0]), float(pose[1]),
                    float(pose[2]), float(vel[0]), float(vel[1]), float(v), float(w), cfg.acc_lim_x,
                    cfg.acc_lim_theta, cfg.sim_time, cfg.sim_granularity, cfg.angular_sim_granularity,
                    p.pdist_scale * scale, p.gdist_scale * scale, p.occdist_scale, np.inf, end)
        return c >= 0

    def _goal_handling(self, costmap, plan, pose, vel, goal_yaw) -> tuple[bool, float, float]:
        cfg = self.cfg
        if cfg.latch_xy_goal_tolerance:
            self.xy_latch = True
        err = _shortest_angle(float(pose[2]), goal_yaw)
        if abs(err) <= cfg.yaw_goal_tolerance:
            self.rotating_to_goal = False
            self.xy_latch = False
            self.reached_goal = True
            return True, 0.0, 0.0
        # refresh the distance grids (result discarded), as the wrapper does
        self.find_best_path(costmap, plan, pose, vel)
        vx, w = float(vel[0]), float(vel[1])
        dt = 1.0 / cfg.controller_frequency
        stopped = abs(w) <= 0.01 and abs(vx) <= 0.01
        if not self.rotating_to_goal and not stopped:
            nv = math.copysign(max(0.0, abs(vx) - cfg.acc_lim_x * dt), vx)
            nw = math.copysign(max(0.0, abs(w) - cfg.acc_lim_theta * dt), w)
            if not self.check_trajectory(costmap, pose, vel, nv, nw):
                return False, 0.0, 0.0
            return True, nv, nw
        self.rotating_to_goal = True
        lo, hi = cfg.min_in_place_vel_theta, cfg.max_rotational_vel
        ws = math.copysign(min(max(abs(err), lo), hi), err)
        ws = min(max(ws, w - cfg.acc_lim_theta * dt), w + cfg.acc_lim_theta * dt)
        ws = math.copysign(min(abs(ws), math.sqrt(2 * cfg.acc_lim_theta * abs(err))), ws)
        ws = math.copysign(min(max(abs(ws), lo), hi), err)
        if not self.check_trajectory(costmap, pose, vel, 0.0, ws):
            return False, 0.0, 0.0
        return True, 0.0, ws
