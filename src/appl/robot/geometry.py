"""Exact geometry against a world's obstacles: laser raycasting and footprint collision.

Obstacles are bucketed in a uniform grid (CSR layout) so a ray or a footprint only tests the few
primitives near it. Everything hot is compiled with numba.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from appl.world.world import World


@dataclass
class ObstacleIndex:
    circles: np.ndarray  # (N, 3)
    segments: np.ndarray  # (M, 4)
    origin: np.ndarray  # (2,) lower-left corner of the bucket grid
    cell: float
    nx: int
    ny: int
    c_start: np.ndarray  # (nx*ny + 1,) CSR offsets into c_items
    c_items: np.ndarray
    s_start: np.ndarray
    s_items: np.ndarray


def build_index(world: World, cell: float = 0.3, margin: float = 0.5) -> ObstacleIndex:
    xmin, ymin, xmax, ymax = world.compute_bounds(margin)
    nx = max(1, int(np.ceil((xmax - xmin) / cell)))
    ny = max(1, int(np.ceil((ymax - ymin) / cell)))
    origin = np.array([xmin, ymin])
    c_buckets: list[list[int]] = [[] for _ in range(nx * ny)]
    for i, (x, y, r) in enumerate(world.circles):
        for ix in range(int((x - r - xmin) // cell), int((x + r - xmin) // cell) + 1):
            for iy in range(int((y - r - ymin) // cell), int((y + r - ymin) // cell) + 1):
                if 0 <= ix < nx and 0 <= iy < ny:
                    c_buckets[iy * nx + ix].append(i)
    s_buckets: list[list[int]] = [[] for _ in range(nx * ny)]
    for i, (x1, y1, x2, y2) in enumerate(world.segments):
        # conservative: every bucket touched by the segment's samples (step < cell/2) and their neighbours
        n = max(2, int(np.hypot(x2 - x1, y2 - y1) / (cell * 0.25)) + 2)
        seen = set()
        for t in np.linspace(0.0, 1.0, n):
            ix = int((x1 + t * (x2 - x1) - xmin) // cell)
            iy = int((y1 + t * (y2 - y1) - ymin) // cell)
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    jx, jy = ix + dx, iy + dy
                    if 0 <= jx < nx and 0 <= jy < ny and (jx, jy) not in seen:
                        seen.add((jx, jy))
                        s_buckets[jy * nx + jx].append(i)

    def csr(buckets: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
        start = np.zeros(len(buckets) + 1, dtype=np.int64)
        start[1:] = np.cumsum([len(b) for b in buckets])
        items = np.array([i for b in buckets for i in b], dtype=np.int64)
        return start, items

    c_start, c_items = csr(c_buckets)
    s_start, s_items = csr(s_buckets)
    return ObstacleIndex(world.circles, world.segments, origin, cell, nx, ny, c_start, c_items, s_start, s_items)


@nb.njit(cache=True, inline="always", error_model="numpy")
def _ray_circle(ox, oy, dx, dy, cx, cy, r):
    fx = ox - cx
    fy = oy - cy
    b = fx * dx + fy * dy
    c = fx * fx + fy * fy - r * r
    disc = b * b - c
    if disc < 0.0:
        return np.inf
    sq = np.sqrt(disc)
    t = -b - sq
    if t >= 0.0:
        return t
    t = -b + sq  # origin inside the circle
    if t >= 0.0:
        return 0.0
    return np.inf


@nb.njit(cache=True, inline="always", error_model="numpy")
def _ray_segment(ox, oy, dx, dy, x1, y1, x2, y2):
    ex = x2 - x1
    ey = y2 - y1
    den = dx * ey - dy * ex
    if abs(den) < 1e-12:
        return np.inf
    wx = x1 - ox
    wy = y1 - oy
    t = (wx * ey - wy * ex) / den
    u = (wx * dy - wy * dx) / den
    if t >= 0.0 and 0.0 <= u <= 1.0:
        return t
    return np.inf


@nb.njit(cache=True, error_model="numpy")
def raycast(ox, oy, angles, max_range, circles, segments, origin, cell, nx, ny, c_start, c_items, s_start, s_items,
            out):
    """Distance along each ray to the first obstacle, inf when none within max_range (DDA over buckets)."""
    gx0 = origin[0]
    gy0 = origin[1]
    gx1 = gx0 + nx * cell
    gy1 = gy0 + ny * cell
    for k in range(angles.shape[0]):
        dx = np.cos(angles[k])
        dy = np.sin(angles[k])
        # clip the ray to the bucket grid's box: nothing exists outside it
        t0 = 0.0
        t1 = max_range
        if abs(dx) < 1e-12:
            if ox < gx0 or ox > gx1:
                out[k] = np.inf
                continue
        else:
            ta = (gx0 - ox) / dx
            tb = (gx1 - ox) / dx
            if ta > tb:
                ta, tb = tb, ta
            t0 = max(t0, ta)
            t1 = min(t1, tb)
        if abs(dy) < 1e-12:
            if oy < gy0 or oy > gy1:
                out[k] = np.inf
                continue
        else:
            ta = (gy0 - oy) / dy
            tb = (gy1 - oy) / dy
            if ta > tb:
                ta, tb = tb, ta
            t0 = max(t0, ta)
            t1 = min(t1, tb)
        best = np.inf
        if t0 <= t1:
            px = ox + dx * (t0 + 1e-9)
            py = oy + dy * (t0 + 1e-9)
            ix = min(max(int((px - gx0) / cell), 0), nx - 1)
            iy = min(max(int((py - gy0) / cell), 0), ny - 1)
            stepx = 1 if dx > 0 else -1
            stepy = 1 if dy > 0 else -1
            if abs(dx) > 1e-12:
                nxb = gx0 + (ix + (1 if dx > 0 else 0)) * cell
                tmaxx = (nxb - ox) / dx
                tdx = cell / abs(dx)
            else:
                tmaxx = np.inf
                tdx = np.inf
            if abs(dy) > 1e-12:
                nyb = gy0 + (iy + (1 if dy > 0 else 0)) * cell
                tmaxy = (nyb - oy) / dy
                tdy = cell / abs(dy)
            else:
                tmaxy = np.inf
                tdy = np.inf
            while True:
                b = iy * nx + ix
                for j in range(c_start[b], c_start[b + 1]):
                    i = c_items[j]
                    t = _ray_circle(ox, oy, dx, dy, circles[i, 0], circles[i, 1], circles[i, 2])
                    if t < best:
                        best = t
                for j in range(s_start[b], s_start[b + 1]):
                    i = s_items[j]
                    t = _ray_segment(ox, oy, dx, dy, segments[i, 0], segments[i, 1], segments[i, 2], segments[i, 3])
                    if t < best:
                        best = t
                texit = min(tmaxx, tmaxy)
                if best <= texit or texit > t1:
                    break
                if tmaxx < tmaxy:
                    ix += stepx
                    tmaxx += tdx
                    if ix < 0 or ix >= nx:
                        break
                else:
                    iy += stepy
                    tmaxy += tdy
                    if iy < 0 or iy >= ny:
                        break
        out[k] = best if best <= max_range else np.inf
    return out


@nb.njit(cache=True, error_model="numpy")
def _seg_seg_dist2(ax, ay, bx, by, cx, cy, dx, dy):
    # squared distance between segments AB and CD (0 when they cross)
    def cross(ux, uy, vx, vy):
        return ux * vy - uy * vx

    d1 = cross(bx - ax, by - ay, cx - ax, cy - ay)
    d2 = cross(bx - ax, by - ay, dx - ax, dy - ay)
    d3 = cross(dx - cx, dy - cy, ax - cx, ay - cy)
    d4 = cross(dx - cx, dy - cy, bx - cx, by - cy)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)):
        return 0.0
    best = _pt_seg_dist2(ax, ay, cx, cy, dx, dy)
    best = min(best, _pt_seg_dist2(bx, by, cx, cy, dx, dy))
    best = min(best, _pt_seg_dist2(cx, cy, ax, ay, bx, by))
    best = min(best, _pt_seg_dist2(dx, dy, ax, ay, bx, by))
    return best


@nb.njit(cache=True, inline="always", error_model="numpy")
def _pt_seg_dist2(px, py, x1, y1, x2, y2):
    ex = x2 - x1
    ey = y2 - y1
    l2 = ex * ex + ey * ey
    t = 0.0
    if l2 > 0.0:
        t = ((px - x1) * ex + (py - y1) * ey) / l2
        t = min(max(t, 0.0), 1.0)
    qx = x1 + t * ex - px
    qy = y1 + t * ey - py
    return qx * qx + qy * qy


@nb.njit(cache=True, error_model="numpy")
def footprint_clearance(x, y, yaw, half_l, half_w, circles, segments, origin, cell, nx, ny, c_start, c_items,
                        s_start, s_items, search):
    """Smallest distance between the rectangle (centred, half extents half_l x half_w, rotated by yaw) and any
    obstacle within `search` metres; negative when they overlap (value = -1), `search` when nothing is near."""
    c = np.cos(yaw)
    s = np.sin(yaw)
    reach = np.sqrt(half_l * half_l + half_w * half_w) + search
    ix0 = max(int((x - reach - origin[0]) / cell), 0)
    ix1 = min(int((x + reach - origin[0]) / cell), nx - 1)
    iy0 = max(int((y - reach - origin[1]) / cell), 0)
    iy1 = min(int((y + reach - origin[1]) / cell), ny - 1)
    best = search
    # rectangle corners in world frame
    cxs = np.empty(4)
    cys = np.empty(4)
    sx = (1.0, 1.0, -1.0, -1.0)
    sy = (1.0, -1.0, -1.0, 1.0)
    for k in range(4):
        lx = sx[k] * half_l
        ly = sy[k] * half_w
        cxs[k] = x + c * lx - s * ly
        cys[k] = y + s * lx + c * ly
    for iy in range(iy0, iy1 + 1):
        for ix in range(ix0, ix1 + 1):
            b = iy * nx + ix
            for j in range(c_start[b], c_start[b + 1]):
                i = c_items[j]
                # circle centre in the body frame
                ddx = circles[i, 0] - x
                ddy = circles[i, 1] - y
                bx = c * ddx + s * ddy
                by = -s * ddx + c * ddy
                qx = max(abs(bx) - half_l, 0.0)
                qy = max(abs(by) - half_w, 0.0)
                d = np.sqrt(qx * qx + qy * qy) - circles[i, 2]
                if d < best:
                    best = d
            for j in range(s_start[b], s_start[b + 1]):
                i = s_items[j]
                x1 = segments[i, 0]
                y1 = segments[i, 1]
                x2 = segments[i, 2]
                y2 = segments[i, 3]
                # segment endpoint inside the rectangle?
                inside = False
                for (px, py) in ((x1, y1), (x2, y2)):
                    bx = c * (px - x) + s * (py - y)
                    by = -s * (px - x) + c * (py - y)
                    if abs(bx) <= half_l and abs(by) <= half_w:
                        inside = True
                if inside:
                    return -1.0
                for k in range(4):
                    kk = (k + 1) % 4
                    d2 = _seg_seg_dist2(cxs[k], cys[k], cxs[kk], cys[kk], x1, y1, x2, y2)
                    d = np.sqrt(d2)
                    if d < best:
                        best = d
    if best <= 0.0:
        return -1.0
    return best


class Geometry:
    """World geometry queries bound to one world."""

    def __init__(self, world: World, cell: float = 0.3):
        self.world = world
        self.index = build_index(world, cell)

    def _args(self) -> tuple:
        ix = self.index
        return (ix.circles, ix.segments, ix.origin, ix.cell, ix.nx, ix.ny, ix.c_start, ix.c_items, ix.s_start,
                ix.s_items)

    def raycast(self, x: float, y: float, angles: np.ndarray, max_range: float, out: np.ndarray | None = None
                ) -> np.ndarray:
        if out is None:
            out = np.empty(len(angles))
        return raycast(float(x), float(y), angles, float(max_range), *self._args(), out)

    def clearance(self, x: float, y: float, yaw: float, half_l: float, half_w: float, search: float = 1.0) -> float:
        """Distance from the rectangle footprint to the nearest obstacle (-1 on contact, `search` if none near)."""
        return footprint_clearance(float(x), float(y), float(yaw), half_l, half_w, *self._args(), float(search))
