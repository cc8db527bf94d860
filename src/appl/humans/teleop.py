"""Simulated human teleoperators: repeatable people for experiments (APPLD demonstrations, APPLI segments).

The teleoperator has privileged knowledge of the map: it follows a clearance-aware shortest path (Dijkstra on a
5 cm raster of the world, cells closer than `robot_radius` to an obstacle excluded, a cost that grows near
obstacles) with pure pursuit, and sets its speed from the clearance around the robot. Human traits, all seeded:
  max_speed          the fastest the person drives (m/s)
  conservative       fraction of the speed the clearance would allow (the seed's demonstrators were slower than
                     the robot could be in places)
  reaction_delay     seconds between deciding and the command reaching the robot
  speed_noise        relative std of an Ornstein-Uhlenbeck wobble on the speed
  lookahead, turn_gain, max_turn: the pursuit controller
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from appl.world.validate import rasterize
from appl.world.world import World, WorldError


@dataclass
class HumanTraits:
    max_speed: float = 1.2
    conservative: float = 0.8
    reaction_delay: float = 0.2
    speed_noise: float = 0.05
    lookahead: float = 0.6
    turn_gain: float = 2.0
    max_turn: float = 2.0
    slow_clearance: float = 0.2  # clearance (m) at which the person creeps
    fast_clearance: float = 1.0  # clearance (m) at which the person drives at full speed
    robot_radius: float = 0.25


def clearance_path(world: World, robot_radius: float = 0.25, res: float = 0.05) -> tuple[np.ndarray, callable]:
    """A path start -> goal that keeps away from obstacles, and a clearance lookup clearance(x, y) in metres."""
    occ, (x0, y0) = rasterize(world, res, 1.0)
    dist = ndimage.distance_transform_edt(~occ) * res  # occ is [iy, ix]
    ny, nx = occ.shape
    free = dist > robot_radius

    def cell(x: float, y: float) -> tuple[int, int]:
        return int(np.clip((y - y0) / res, 0, ny - 1)), int(np.clip((x - x0) / res, 0, nx - 1))

    def clearance(x: float, y: float) -> float:
        return float(dist[cell(x, y)])

    s, g = cell(world.start.x, world.start.y), cell(*world.goal)
    for name, c in (("start", s), ("goal", g)):
        if not free[c]:
            raise WorldError(f"{world.name}: the {name} is within {robot_radius} m of an obstacle; a teleoperator "
                             "cannot drive from there")
    idx = -np.ones(occ.shape, dtype=np.int64)
    idx[free] = np.arange(int(free.sum()))
    w_cell = 1.0 + 0.5 / np.maximum(dist, 0.05)  # prefer the middle of passages
    rows, cols, vals = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = free[max(0, -dy):ny - max(0, dy), max(0, -dx):nx - max(0, dx)]
        b = free[max(0, dy):ny - max(0, -dy) or None, max(0, dx):nx - max(0, -dx) or None]
        both = a & b
        ia = idx[max(0, -dy):ny - max(0, dy), max(0, -dx):nx - max(0, dx)][both]
        ib = idx[max(0, dy):ny - max(0, -dy) or None, max(0, dx):nx - max(0, -dx) or None][both]
        wa = w_cell[max(0, -dy):ny - max(0, dy), max(0, -dx):nx - max(0, dx)][both]
        wb = w_cell[max(0, dy):ny - max(0, -dy) or None, max(0, dx):nx - max(0, -dx) or None][both]
        step = math.hypot(dx, dy) * res
        rows += [ia, ib]
        cols += [ib, ia]
        vals += [step * (wa + wb) / 2] * 2
    n = int(free.sum())
    graph = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    d, pred = dijkstra(graph, indices=idx[s], return_predecessors=True)
    if not np.isfinite(d[idx[g]]):
        raise WorldError(f"{world.name}: no path from start to goal with {robot_radius} m clearance")
    iy, ix = np.nonzero(free)
    node, path = idx[g], []
    while node >= 0:
        path.append((x0 + (ix[node] + 0.5) * res, y0 + (iy[node] + 0.5) * res))
        node = pred[node]
    path = np.array(path[::-1])
    path[0] = (world.start.x, world.start.y)
    path[-1] = world.goal
    return path, clearance


class SimulatedTeleoperator:
    """Drives the robot along a clearance-aware path with human traits. Call `command(t, pose, vel)` at the
    controller rate; it returns the cmd_vel that reaches the robot now (after the reaction delay)."""

    def __init__(self, world: World, traits: HumanTraits | None = None, seed: int = 0):
        self.world = world
        self.traits = tr = traits or HumanTraits()
        self.rng = np.random.default_rng(seed)
        self.path, self.clearance = clearance_path(world, tr.robot_radius)
        self._seg = np.hypot(np.diff(self.path[:, 0]), np.diff(self.path[:, 1]))
        self._s = np.concatenate([[0.0], np.cumsum(self._seg)])
        self._queue: deque[tuple[float, float, float]] = deque()
        self._noise = 0.0
        self._last_t: float | None = None
        self._progress = 0.0
        self._current = (0.0, 0.0)  # the command reaching the robot (before the first delayed one: stand still)

    def decide(self, pose: np.ndarray) -> tuple[float, float]:
        tr = self.traits
        x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
        # nearest path point at or beyond the progress so far (no jumping back along the path)
        lo = int(np.searchsorted(self._s, self._progress))
        window = slice(max(0, lo - 5), min(len(self.path), lo + 60))
        d = np.hypot(self.path[window, 0] - x, self.path[window, 1] - y)
        i = window.start + int(np.argmin(d))
        self._progress = max(self._progress, self._s[i])
        k = min(int(np.searchsorted(self._s, self._s[i] + tr.lookahead)), len(self.path) - 1)
        tx, ty = self.path[k]
        err = math.atan2(ty - y, tx - x) - yaw
        err = math.atan2(math.sin(err), math.cos(err))
        c = self.clearance(x, y)
        frac = np.clip((c - tr.slow_clearance) / (tr.fast_clearance - tr.slow_clearance), 0.15, 1.0)
        v = tr.max_speed * tr.conservative * frac * max(0.0, math.cos(err)) ** 2
        w = float(np.clip(tr.turn_gain * err, -tr.max_turn, tr.max_turn))
        return v, w

    def command(self, t: float, pose: np.ndarray, vel: np.ndarray | None = None) -> tuple[float, float]:
        tr = self.traits
        dt = 0.05 if self._last_t is None else max(t - self._last_t, 1e-3)
        self._last_t = t
        decay = math.exp(-dt / 0.5)
        self._noise = decay * self._noise + math.sqrt(1 - decay * decay) * tr.speed_noise * self.rng.standard_normal()
        v, w = self.decide(pose)
        v *= max(0.0, 1.0 + self._noise)
        self._queue.append((t + tr.reaction_delay, v, w))
        while self._queue and self._queue[0][0] <= t + 1e-9:
            _, cv, cw = self._queue.popleft()
            self._current = (cv, cw)
        return self._current
