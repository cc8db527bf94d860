"""A 2D laser like the Jackal's Hokuyo UST-10 (as launched by the BARN Challenge).

720 beams over 270 degrees (+-2.35619 rad), 0.1 to 30 m, Gaussian range noise (sigma 0.001 in the Gazebo URDF;
configurable), mounted at `offset_x` in front of base_link. A beam with no return reports +inf, like Gazebo's
ray sensor; a return closer than range_min also reports +inf (the ROS convention for an invalid reading).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from appl.robot.geometry import Geometry


@dataclass
class LaserConfig:
    beams: int = 720
    angle_min: float = -2.35619
    angle_max: float = 2.35619
    range_min: float = 0.1
    range_max: float = 30.0
    noise_std: float = 0.001
    offset_x: float = 0.055  # front mount (0.12 m) + BARN's JACKAL_LASER_OFFSET (-0.065 m)
    offset_y: float = 0.0

    @property
    def angles(self) -> np.ndarray:
        return np.linspace(self.angle_min, self.angle_max, self.beams)

    @property
    def angle_increment(self) -> float:
        return (self.angle_max - self.angle_min) / max(self.beams - 1, 1)


def laser_origin(cfg: LaserConfig, x: float, y: float, yaw: float) -> tuple[float, float]:
    """World position of the laser mounted on a robot at (x, y, yaw)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * cfg.offset_x - s * cfg.offset_y, y + s * cfg.offset_x + c * cfg.offset_y


def scan_points(cfg: LaserConfig, scan: np.ndarray, x: float, y: float, yaw: float
                ) -> tuple[tuple[float, float], np.ndarray]:
    """The laser origin and the (n, 2) world points of the valid returns of `scan` taken at (x, y, yaw)."""
    ox, oy = laser_origin(cfg, x, y, yaw)
    ok = np.isfinite(scan)
    a = cfg.angles[ok] + yaw
    r = np.asarray(scan[ok], dtype=np.float64)
    return (ox, oy), np.column_stack([ox + r * np.cos(a), oy + r * np.sin(a)])


class Laser:
    def __init__(self, config: LaserConfig, geometry: Geometry, rng: np.random.Generator):
        self.cfg = config
        self.geometry = geometry
        self.rng = rng
        self._angles = config.angles
        self._buf = np.empty(config.beams)

    def origin(self, x: float, y: float, yaw: float) -> tuple[float, float]:
        return laser_origin(self.cfg, x, y, yaw)

    def scan(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Ranges in the laser frame (angle 0 = robot heading)."""
        ox, oy = self.origin(x, y, yaw)
        r = self.geometry.raycast(ox, oy, self._angles + yaw, self.cfg.range_max, self._buf).copy()
        if self.cfg.noise_std > 0:
            r += self.rng.normal(0.0, self.cfg.noise_std, r.shape)
        r[(r < self.cfg.range_min) | (r > self.cfg.range_max)] = np.inf
        return r
