"""The world: static 2D obstacles, a start pose and a goal.

Every world source (BARN, the generator, hand-built courses, ROS maps, world files) produces this one type.
Obstacles are exact primitives, not a raster, so the laser and the collision check are exact:
circles (BARN's cylinders) and line segments (walls, map outlines).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from appl.errors import ApplError


class WorldError(ApplError):
    """A world is malformed or unsolvable. The message names the problem and the fix."""


@dataclass(frozen=True)
class Pose2D:
    x: float
    y: float
    yaw: float = 0.0

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw], dtype=np.float64)


@dataclass
class World:
    """A static world.

    circles:  (N, 3) float64, rows (x, y, radius) in metres.
    segments: (M, 4) float64, rows (x1, y1, x2, y2): zero-thickness walls.
    start:    robot start pose.
    goal:     goal position (x, y).
    bounds:   (xmin, ymin, xmax, ymax) box that contains every obstacle, the start and the goal.
    reference_path: optional (K, 2) path in metres from start to goal (BARN's A* path), used for scores.
    meta:     provenance (source, index, generator settings, region names ...).
    """

    name: str
    circles: np.ndarray
    segments: np.ndarray
    start: Pose2D
    goal: tuple[float, float]
    bounds: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    reference_path: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.circles = np.ascontiguousarray(np.asarray(self.circles, dtype=np.float64).reshape(-1, 3))
        self.segments = np.ascontiguousarray(np.asarray(self.segments, dtype=np.float64).reshape(-1, 4))
        if not np.all(np.isfinite(self.circles)) or not np.all(np.isfinite(self.segments)):
            raise WorldError(f"world {self.name!r}: obstacle coordinates must be finite numbers")
        if np.any(self.circles[:, 2] <= 0):
            raise WorldError(f"world {self.name!r}: every circle needs a positive radius")
        if self.bounds == (0.0, 0.0, 0.0, 0.0):
            self.bounds = self.compute_bounds()

    def compute_bounds(self, margin: float = 0.0) -> tuple[float, float, float, float]:
        xs = [self.start.x, self.goal[0]]
        ys = [self.start.y, self.goal[1]]
        if len(self.circles):
            c = self.circles
            xs += [float((c[:, 0] - c[:, 2]).min()), float((c[:, 0] + c[:, 2]).max())]
            ys += [float((c[:, 1] - c[:, 2]).min()), float((c[:, 1] + c[:, 2]).max())]
        if len(self.segments):
            xs += [float(self.segments[:, [0, 2]].min()), float(self.segments[:, [0, 2]].max())]
            ys += [float(self.segments[:, [1, 3]].min()), float(self.segments[:, [1, 3]].max())]
        return (min(xs) - margin, min(ys) - margin, max(xs) + margin, max(ys) + margin)

    def with_start_goal(self, start: Pose2D, goal: tuple[float, float]) -> World:
        return World(self.name, self.circles, self.segments, start, goal, (0.0, 0.0, 0.0, 0.0),
                     self.reference_path, dict(self.meta))

    def summary(self) -> str:
        b = self.bounds
        return (f"{self.name}: {len(self.circles)} circles, {len(self.segments)} segments, "
                f"start ({self.start.x:.2f}, {self.start.y:.2f}, {self.start.yaw:.2f}), "
                f"goal ({self.goal[0]:.2f}, {self.goal[1]:.2f}), "
                f"bounds x[{b[0]:.1f}, {b[2]:.1f}] y[{b[1]:.1f}, {b[3]:.1f}]")
