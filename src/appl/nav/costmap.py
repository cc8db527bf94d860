"""costmap_2d: an obstacle layer built from the laser and an inflation layer (ros nav reference, sections C.1, 3).

Arrays are indexed [mx, my]. Cost values: 0 free, 253 inscribed, 254 lethal, 255 no information. As in BARN's
odom navigation (`track_unknown_space: false`), unknown space is free (0), so a fresh costmap is all free and the
robot discovers obstacles as it drives.

Per update (`update`): move the rolling window, raytrace-clear along every valid beam (up to raytrace_range),
mark returns closer than obstacle_range as lethal, clear the padded footprint, then re-inflate the touched bounds.

Named deviations (exact, not approximate): inflation writes, for every cell, the cost of its *nearest* lethal cell
within `ceil(inflation_radius / res)` cells (a max-stamp of the precomputed kernel). ROS's breadth-first inflation
takes the cost of the first seed that reaches a cell, which approximates the nearest one; the two differ only in
rare cells where that approximation errs. Costs are always the inflation of the current obstacle layer: an update
re-inflates around the cells it changed, and a rolling-window shift re-inflates the border bands (ROS keeps, just
beyond its update bounds near the window's border, inflation of cells that have left the window).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

FREE = 0
INSCRIBED = 253
LETHAL = 254
NO_INFO = 255


@dataclass
class CostmapConfig:
    resolution: float = 0.05
    obstacle_range: float = 2.5
    raytrace_range: float = 3.0
    inflation_radius: float = 0.30
    cost_scaling_factor: float = 10.0
    update_frequency: float = 20.0


def cell_distance(d: float, res: float) -> int:
    """costmap_2d's cellDistance: ceil(d / res), with ROS's floating point (0.30/0.05 -> 6)."""
    return max(0, int(math.ceil(d / res)))


def inflation_cost(distance_cells: float, res: float, inscribed_radius: float, csf: float) -> int:
    """InflationLayer::computeCost for a distance in cells."""
    if distance_cells == 0:
        return LETHAL
    if distance_cells * res <= inscribed_radius:
        return INSCRIBED
    return int(252.0 * math.exp(-csf * (distance_cells * res - inscribed_radius)))


def inflation_kernel(inflation_radius: float, res: float, inscribed_radius: float, csf: float) -> np.ndarray:
    """(2R+1, 2R+1) uint8 kernel of costs around a lethal cell; cells beyond R cells get 0."""
    r = cell_distance(inflation_radius, res)
    k = np.zeros((2 * r + 1, 2 * r + 1), dtype=np.uint8)
    for dx in range(-r, r + 1):
        for dy in range(-r, r + 1):
            d = math.hypot(dx, dy)
            if d <= r:
                k[dx + r, dy + r] = inflation_cost(d, res, inscribed_radius, csf)
    return k


def polygon_radii(polygon: np.ndarray) -> tuple[float, float]:
    """(inscribed, circumscribed) radius of a footprint polygon about the origin (costmap_2d footprint.cpp)."""
    dists = [float(np.hypot(*p)) for p in polygon]
    n = len(polygon)
    for i in range(n):
        a, b = polygon[i], polygon[(i + 1) % n]
        e = b - a
        t = np.clip(-(a @ e) / max(e @ e, 1e-12), 0.0, 1.0)
        dists.append(float(np.hypot(*(a + t * e))))
    return min(dists), max(dists)


def pad_footprint(polygon: np.ndarray, padding: float) -> np.ndarray:
    return polygon + np.sign(polygon) * padding


# --------------------------------------------------------------------------------------------------- kernels
@nb.njit(cache=True, error_model="numpy")
def _shift(grid, sx, sy, fill):
    """Move content so that new[i, j] = old[i + sx, j + sy]; exposed cells get `fill`."""
    nx, ny = grid.shape
    out = np.full_like(grid, fill)
    for i in range(max(0, -sx), min(nx, nx - sx)):
        for j in range(max(0, -sy), min(ny, ny - sy)):
            out[i, j] = grid[i + sx, j + sy]
    return out


@nb.njit(cache=True, error_model="numpy")
def _bresenham_set(grid, x0, y0, x1, y1, max_len, value):
    """costmap_2d raytraceLine with a MarkCell action (includes the final cell)."""
    dx = x1 - x0
    dy = y1 - y0
    adx = abs(dx)
    ady = abs(dy)
    sx = 1 if dx > 0 else (-1 if dx < 0 else 0)
    sy = 1 if dy > 0 else (-1 if dy < 0 else 0)
    dist = math.sqrt(dx * dx + dy * dy)
    scale = 1.0 if dist == 0.0 else min(1.0, max_len / dist)
    x = x0
    y = y0
    if adx >= ady:
        err = adx // 2
        end = int(scale * adx)
        for _ in range(end):
            grid[x, y] = value
            x += sx
            err += ady
            if err >= adx:
                y += sy
                err -= adx
        grid[x, y] = value
    else:
        err = ady // 2
        end = int(scale * ady)
        for _ in range(end):
            grid[x, y] = value
            y += sy
            err += adx
            if err >= ady:
                x += sx
                err -= ady
        grid[x, y] = value


@nb.njit(cache=True, error_model="numpy")
def _clear_and_mark(obst, ox, oy, res, sx, sy, px, py, raytrace_cells, obstacle_range):
    """Raytrace-clear every ray sensor->point (clipped to the map), then mark points within obstacle_range."""
    nx, ny = obst.shape
    endx = ox + nx * res
    endy = oy + ny * res
    if sx < ox or sy < oy or sx >= endx or sy >= endy:
        return
    x0 = int((sx - ox) / res)
    y0 = int((sy - oy) / res)
    for k in range(px.shape[0]):
        wx = px[k]
        wy = py[k]
        a = wx - sx
        b = wy - sy
        if wx < ox:
            t = (ox - sx) / a
            wx = ox
            wy = sy + b * t
        if wy < oy:
            t = (oy - sy) / b
            wx = sx + a * t
            wy = oy
        if wx > endx:
            t = (endx - sx) / a
            wx = endx - 0.001
            wy = sy + b * t
        if wy > endy:
            t = (endy - sy) / b
            wx = sx + a * t
            wy = endy - 0.001
        if wx < ox or wy < oy or wx >= endx or wy >= endy:
            continue
        x1 = int((wx - ox) / res)
        y1 = int((wy - oy) / res)
        _bresenham_set(obst, x0, y0, x1, y1, raytrace_cells, 0)
    r2 = obstacle_range * obstacle_range
    for k in range(px.shape[0]):
        dx = px[k] - sx
        dy = py[k] - sy
        if dx * dx + dy * dy >= r2:
            continue
        if px[k] < ox or py[k] < oy or px[k] >= endx or py[k] >= endy:
            continue
        obst[int((px[k] - ox) / res), int((py[k] - oy) / res)] = 254


@nb.njit(cache=True, error_model="numpy")
def _inflate(obst, master, kernel, x0, x1, y0, y1):
    """Recompute master[x0:x1, y0:y1] from lethal cells of obst within the window grown by the kernel radius."""
    nx, ny = obst.shape
    r = (kernel.shape[0] - 1) // 2
    for i in range(x0, x1):
        for j in range(y0, y1):
            master[i, j] = 0
    for i in range(max(0, x0 - r), min(nx, x1 + r)):
        for j in range(max(0, y0 - r), min(ny, y1 + r)):
            if obst[i, j] != 254:
                continue
            for a in range(max(x0, i - r), min(x1, i + r + 1)):
                for b in range(max(y0, j - r), min(y1, j + r + 1)):
                    c = kernel[a - i + r, b - j + r]
                    if c > master[a, b]:
                        master[a, b] = c


@nb.njit(cache=True, error_model="numpy")
def polygon_cells(px, py, ox, oy, res, nx, ny, fill):
    """Cells of a polygon given in world coordinates: Bresenham outline (+ column fill if `fill`), clipped to the
    map (footprint_helper / Costmap2D::convexFillCells). Returns an (n, 2) int array."""
    n = px.shape[0]
    cap = 4096
    cells = np.empty((cap, 2), dtype=np.int64)
    m = 0
    for k in range(n):
        kk = (k + 1) % n
        x0 = int(math.floor((px[k] - ox) / res))
        y0 = int(math.floor((py[k] - oy) / res))
        x1 = int(math.floor((px[kk] - ox) / res))
        y1 = int(math.floor((py[kk] - oy) / res))
        dx = abs(x1 - x0)
        dy = abs(y1 - y0)
        sx = 1 if x1 > x0 else -1
        sy = 1 if y1 > y0 else -1
        x = x0
        y = y0
        if dx >= dy:
            err = dx // 2
            for _ in range(dx + 1):
                if m < cap:
                    cells[m, 0] = x
                    cells[m, 1] = y
                    m += 1
                x += sx
                err += dy
                if err >= dx:
                    y += sy
                    err -= dx
        else:
            err = dy // 2
            for _ in range(dy + 1):
                if m < cap:
                    cells[m, 0] = x
                    cells[m, 1] = y
                    m += 1
                y += sy
                err += dx
                if err >= dy:
                    x += sx
                    err -= dy
    out = cells[:m]
    if fill and m > 0:
        xmin = out[:, 0].min()
        xmax = out[:, 0].max()
        extra = np.empty(((xmax - xmin + 1) * 64, 2), dtype=np.int64)
        e = 0
        for x in range(xmin, xmax + 1):
            lo = 1 << 30
            hi = -(1 << 30)
            for q in range(m):
                if out[q, 0] == x:
                    lo = min(lo, out[q, 1])
                    hi = max(hi, out[q, 1])
            for y in range(lo, hi + 1):
                if e < extra.shape[0]:
                    extra[e, 0] = x
                    extra[e, 1] = y
                    e += 1
        out = extra[:e]
    # clip to the map
    keep = np.empty(out.shape[0], dtype=np.bool_)
    for q in range(out.shape[0]):
        keep[q] = 0 <= out[q, 0] < nx and 0 <= out[q, 1] < ny
    return out[keep]


class Costmap2D:
    """One costmap (local rolling window or fixed global map) with an obstacle and an inflation layer."""

    def __init__(self, nx: int, ny: int, origin: tuple[float, float], cfg: CostmapConfig, padded_footprint: np.ndarray,
                 rolling: bool):
        self.cfg = cfg
        self.res = cfg.resolution
        self.nx, self.ny = nx, ny
        self.ox, self.oy = float(origin[0]), float(origin[1])
        self.rolling = rolling
        self.footprint = padded_footprint
        self.inscribed_radius, self.circumscribed_radius = polygon_radii(padded_footprint)
        self.obstacles = np.zeros((nx, ny), dtype=np.uint8)
        self.costs = np.zeros((nx, ny), dtype=np.uint8)
        self.version = 0  # bumped whenever `costs` may have changed
        self.set_inflation_radius(cfg.inflation_radius)

    # ---------------------------------------------------------------------------------------------- config
    def set_inflation(self, inflation_radius: float | None = None, cost_scaling_factor: float | None = None,
                      force: bool = False) -> None:
        """dynamic_reconfigure of inflater_layer: a changed inflation_radius or cost_scaling_factor (or `force`)
        re-inflates the whole map; unchanged values do nothing."""
        radius = self.cfg.inflation_radius if inflation_radius is None else float(inflation_radius)
        csf = self.cfg.cost_scaling_factor if cost_scaling_factor is None else float(cost_scaling_factor)
        if not force and radius == self.cfg.inflation_radius and csf == self.cfg.cost_scaling_factor:
            return
        self.cfg.inflation_radius, self.cfg.cost_scaling_factor = radius, csf
        self.kernel = inflation_kernel(radius, self.res, self.inscribed_radius, csf)
        self.kernel_radius = (self.kernel.shape[0] - 1) // 2
        _inflate(self.obstacles, self.costs, self.kernel, 0, self.nx, 0, self.ny)
        self.version += 1

    def set_inflation_radius(self, radius: float) -> None:
        """dynamic_reconfigure of inflater_layer/inflation_radius: re-inflates the whole map."""
        self.set_inflation(inflation_radius=radius, force=True)

    # ---------------------------------------------------------------------------------------------- coords
    def world_to_map(self, wx: float, wy: float) -> tuple[int, int] | None:
        if wx < self.ox or wy < self.oy:
            return None
        mx, my = int((wx - self.ox) / self.res), int((wy - self.oy) / self.res)
        if mx >= self.nx or my >= self.ny:
            return None
        return mx, my

    def map_to_world(self, mx: int, my: int) -> tuple[float, float]:
        return self.ox + (mx + 0.5) * self.res, self.oy + (my + 0.5) * self.res

    # ---------------------------------------------------------------------------------------------- update
    def update_origin(self, robot_x: float, robot_y: float) -> None:
        new_ox = robot_x - self.nx * self.res / 2
        new_oy = robot_y - self.ny * self.res / 2
        cx = int((new_ox - self.ox) / self.res)
        cy = int((new_oy - self.oy) / self.res)
        if cx == 0 and cy == 0:
            return
        self.ox += cx * self.res
        self.oy += cy * self.res
        self.obstacles = _shift(self.obstacles, cx, cy, 0)
        self.costs = _shift(self.costs, cx, cy, 0)
        # cells near the borders may hold inflation of cells that just left the window, and the exposed cells
        # none of the lethal cells next to them: recompute those bands so costs stay the inflation of obstacles
        r = self.kernel_radius
        if cx:
            w = min(self.nx, r + abs(cx))
            _inflate(self.obstacles, self.costs, self.kernel, 0, w, 0, self.ny)
            _inflate(self.obstacles, self.costs, self.kernel, self.nx - w, self.nx, 0, self.ny)
        if cy:
            w = min(self.ny, r + abs(cy))
            _inflate(self.obstacles, self.costs, self.kernel, 0, self.nx, 0, w)
            _inflate(self.obstacles, self.costs, self.kernel, 0, self.nx, self.ny - w, self.ny)
        self.version += 1

    def update(self, robot_pose: np.ndarray, sensor_xy: tuple[float, float], hits_x: np.ndarray,
               hits_y: np.ndarray) -> None:
        """One costmap cycle. hits_*: world coordinates of the valid laser returns (range_min <= r < range_max)."""
        x, y, yaw = float(robot_pose[0]), float(robot_pose[1]), float(robot_pose[2])
        if self.rolling:
            self.update_origin(x, y)
        rt_cells = cell_distance(self.cfg.raytrace_range, self.res)
        # the bounds this update can touch: raytrace/obstacle range (+ the footprint) around the sensor
        reach = max(self.cfg.raytrace_range, self.cfg.obstacle_range) + 1.0
        mx, my = int((sensor_xy[0] - self.ox) / self.res), int((sensor_xy[1] - self.oy) / self.res)
        span = cell_distance(reach, self.res)
        bx0, bx1 = max(0, mx - span), min(self.nx, mx + span + 1)
        by0, by1 = max(0, my - span), min(self.ny, my + span + 1)
        if bx0 >= bx1 or by0 >= by1:
            return
        before = self.obstacles[bx0:bx1, by0:by1].copy()
        _clear_and_mark(self.obstacles, self.ox, self.oy, self.res, sensor_xy[0], sensor_xy[1], hits_x, hits_y,
                        rt_cells, self.cfg.obstacle_range)
        # footprint clearing (ObstacleLayer::updateCosts with footprint_clearing_enabled)
        c, s = math.cos(yaw), math.sin(yaw)
        fx = x + c * self.footprint[:, 0] - s * self.footprint[:, 1]
        fy = y + s * self.footprint[:, 0] + c * self.footprint[:, 1]
        cells = polygon_cells(fx, fy, self.ox, self.oy, self.res, self.nx, self.ny, True)
        self.obstacles[cells[:, 0], cells[:, 1]] = 0
        changed = before != self.obstacles[bx0:bx1, by0:by1]
        if not changed.any():
            return  # nothing changed: the inflated costs are the same (exact skip)
        # re-inflate only the cells within the kernel radius of a changed cell (inflation is local, so exact)
        cx = np.flatnonzero(changed.any(axis=1))
        cy = np.flatnonzero(changed.any(axis=0))
        r = self.kernel_radius
        _inflate(self.obstacles, self.costs, self.kernel, max(0, bx0 + cx[0] - r), min(self.nx, bx0 + cx[-1] + r + 1),
                 max(0, by0 + cy[0] - r), min(self.ny, by0 + cy[-1] + r + 1))
        self.version += 1

    def reset(self) -> None:
        """clear_costmaps: forget every obstacle."""
        self.obstacles[:] = 0
        self.costs[:] = 0
        self.version += 1

    def clear_outside(self, x: float, y: float, size: float) -> None:
        """ClearCostmapRecovery on the obstacle layer: reset cells outside the square of side `size` around (x, y)."""
        xs = self.ox + (np.arange(self.nx) + 0.5) * self.res
        ys = self.oy + (np.arange(self.ny) + 0.5) * self.res
        inside = (np.abs(xs - x)[:, None] < size / 2) & (np.abs(ys - y)[None, :] < size / 2)
        self.obstacles[~inside] = 0
        _inflate(self.obstacles, self.costs, self.kernel, 0, self.nx, 0, self.ny)
        self.version += 1
