"""Solvability checks for worlds: start and goal clear of obstacles, goal reachable by a round robot.

Reachability is decided on a raster: obstacles are stamped into cells, free cells closer than the robot radius to
an occupied cell (distance between cell centres) are blocked, and the start and goal cells must share an
8-connected component. Distances are measured to occupied cell centres, so the test errs by at most about one cell
towards "solvable"; the start/goal clearance test uses the exact geometry.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from appl.world.world import World, WorldError

_EIGHT = np.ones((3, 3), dtype=bool)


def rasterize(world: World, resolution: float = 0.05, margin: float = 1.0) -> tuple[np.ndarray, tuple[float, float]]:
    """Occupancy of the world's obstacles over its bounds plus `margin`.

    Returns (occ, (x0, y0)): occ[iy, ix] is True when obstacle geometry covers cell
    [x0 + ix*res, x0 + (ix+1)*res) x [y0 + iy*res, y0 + (iy+1)*res).
    """
    if not resolution > 0:
        raise WorldError(f"raster resolution must be > 0 (got {resolution})")
    xmin, ymin, xmax, ymax = world.compute_bounds(margin)
    nx = max(1, math.ceil((xmax - xmin) / resolution))
    ny = max(1, math.ceil((ymax - ymin) / resolution))
    occ = np.zeros((ny, nx), dtype=bool)
    _stamp_circles(occ, world.circles, xmin, ymin, resolution)
    _stamp_segments(occ, world.segments, xmin, ymin, resolution)
    return occ, (xmin, ymin)


def _mark(occ: np.ndarray, ix: np.ndarray, iy: np.ndarray) -> None:
    ok = (ix >= 0) & (ix < occ.shape[1]) & (iy >= 0) & (iy < occ.shape[0])
    occ[iy[ok], ix[ok]] = True


def _stamp_circles(occ: np.ndarray, circles: np.ndarray, x0: float, y0: float, res: float) -> None:
    if not len(circles):
        return
    # The cell holding the centre is always marked, so circles smaller than a cell still block.
    _mark(occ, np.floor((circles[:, 0] - x0) / res).astype(np.int64),
          np.floor((circles[:, 1] - y0) / res).astype(np.int64))
    reach = np.ceil(circles[:, 2] / res).astype(np.int64) + 1
    for k in np.unique(reach):
        group = circles[reach == k]
        off = np.arange(-k, k + 1)
        cx = np.floor((group[:, 0] - x0) / res).astype(np.int64)
        cy = np.floor((group[:, 1] - y0) / res).astype(np.int64)
        ix = cx[:, None, None] + off[None, None, :]
        iy = cy[:, None, None] + off[None, :, None]
        dx = x0 + (ix + 0.5) * res - group[:, 0, None, None]
        dy = y0 + (iy + 0.5) * res - group[:, 1, None, None]
        inside = dx * dx + dy * dy <= (group[:, 2, None, None]) ** 2
        ix, iy = np.broadcast_arrays(ix, iy)
        _mark(occ, ix[inside], iy[inside])


def _stamp_segments(occ: np.ndarray, segments: np.ndarray, x0: float, y0: float, res: float) -> None:
    if not len(segments):
        return
    lengths = np.hypot(segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1])
    counts = np.ceil(lengths / (0.4 * res)).astype(np.int64) + 1
    seg_of = np.repeat(np.arange(len(segments)), counts)
    first = np.cumsum(counts) - counts
    t = (np.arange(counts.sum()) - first[seg_of]) / np.maximum(counts[seg_of] - 1, 1)
    s = segments[seg_of]
    px = s[:, 0] + t * (s[:, 2] - s[:, 0])
    py = s[:, 1] + t * (s[:, 3] - s[:, 1])
    _mark(occ, np.floor((px - x0) / res).astype(np.int64), np.floor((py - y0) / res).astype(np.int64))


def clearance(world: World, x: float, y: float) -> float:
    """Exact distance from (x, y) to the nearest obstacle surface (negative inside a circle; inf if none)."""
    best = math.inf
    if len(world.circles):
        c = world.circles
        best = float((np.hypot(c[:, 0] - x, c[:, 1] - y) - c[:, 2]).min())
    if len(world.segments):
        s = world.segments
        d = s[:, 2:] - s[:, :2]
        den = np.maximum((d * d).sum(axis=1), 1e-18)
        t = np.clip(((x - s[:, 0]) * d[:, 0] + (y - s[:, 1]) * d[:, 1]) / den, 0.0, 1.0)
        best = min(best, float(np.hypot(s[:, 0] + t * d[:, 0] - x, s[:, 1] + t * d[:, 1] - y).min()))
    return best


def world_problems(world: World, robot_radius: float = 0.2, resolution: float = 0.05) -> list[str]:
    """Human-readable reasons why `world` cannot be solved (empty when it can)."""
    problems = []
    points = {"start": (world.start.x, world.start.y), "goal": (float(world.goal[0]), float(world.goal[1]))}
    for label, (x, y) in points.items():
        if not (math.isfinite(x) and math.isfinite(y)):
            problems.append(f"the {label} ({x}, {y}) must be finite numbers")
            continue
        d = clearance(world, x, y)
        if d < 0:
            problems.append(f"the {label} ({x:.2f}, {y:.2f}) lies inside an obstacle; move the {label}")
        elif d < robot_radius:
            problems.append(f"the {label} ({x:.2f}, {y:.2f}) is {d:.2f} m from an obstacle, closer than the robot "
                            f"radius {robot_radius:g} m; move the {label}")
    if problems:
        return problems
    occ, (x0, y0) = rasterize(world, resolution, margin=1.0)
    dist = ndimage.distance_transform_edt(~occ) * resolution
    labels, _ = ndimage.label(dist >= robot_radius, structure=_EIGHT)
    start_label = _label_near(labels, world.start.x, world.start.y, x0, y0, resolution)
    goal_label = _label_near(labels, points["goal"][0], points["goal"][1], x0, y0, resolution)
    if start_label == 0 or start_label != goal_label:
        gx, gy = points["goal"]
        problems.append(f"the goal ({gx:.2f}, {gy:.2f}) cannot be reached from the start by a robot of radius "
                        f"{robot_radius:g} m; widen the passages or move the goal")
    return problems


def _label_near(labels: np.ndarray, x: float, y: float, x0: float, y0: float, res: float) -> int:
    ix = math.floor((x - x0) / res)
    iy = math.floor((y - y0) / res)
    if labels[iy, ix]:
        return int(labels[iy, ix])
    # The exact clearance already passed, so a blocked cell here is raster error: look one cell around.
    window = labels[max(iy - 1, 0):iy + 2, max(ix - 1, 0):ix + 2]
    return int(window.max())


def check_world(world: World, robot_radius: float = 0.2, resolution: float = 0.05) -> None:
    """Raise WorldError if the start or goal is blocked or the goal is unreachable for a round robot."""
    problems = world_problems(world, robot_radius, resolution)
    if problems:
        raise WorldError(f"world {world.name!r}: " + "; ".join(problems))
