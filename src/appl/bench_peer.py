"""Peer benchmark: the same world and laser run in ir-sim (PyPI ``ir-sim``, module ``irsim``).

`irsim_rtf` builds an ir-sim scene equivalent to an `appl.world.world.World` and reports its real-time factor,
so appl's simulator can be compared with a maintained peer on identical obstacles and an identical laser.

The ir-sim scene (written as a YAML world file to a temporary directory and loaded with ``irsim.make``):

- ``world``: offset/width/height cover ``world.bounds`` plus 1 m on every side; ``step_time = dt``;
  ``collision_mode: stop`` (ir-sim's default: a colliding robot is halted, its sensors keep running).
- one robot: ``kinematics: diff``, ``shape: rectangle`` 0.42 x 0.33 m (the Jackal footprint), state
  ``world.start`` (x, y, yaw), goal ``world.goal``, ``vel_min/vel_max`` = -/+ (2 m/s, 4 rad/s), unbounded
  acceleration (ir-sim's default).
- a ``lidar2d`` sensor like `appl.robot.laser.LaserConfig`: ``beams`` beams over 270 degrees (ir-sim takes the
  total ``angle_range`` = 4.71238 rad, centred on the heading, so -2.35619..2.35619), range 0.1..30 m, Gaussian
  range noise sigma 0.001 m (``noise: true, std: 0.001``), mounted 0.055 m ahead of the robot centre
  (``offset: [0.055, 0, 0]``).
- static obstacles (no kinematics, so immovable): every ``world.circles`` row as ``shape: circle``, every
  ``world.segments`` row as ``shape: linestring`` (zero-thickness wall, native in ir-sim).

What ir-sim cannot represent exactly: its circles are shapely buffers, i.e. 64-sided polygons (radial error
<= r * (1 - cos(pi / 64)), 0.12 mm for a 0.1 m cylinder); ir-sim's lidar clips a return closer than
range_min to range_min and a miss to range_max, where appl reports +inf for both.
Cost note: ir-sim's lidar tests every beam against every boundary edge of each object whose bounding box meets
the 30 m beam fan, so BARN (209 cylinders x 64 edges, 720 beams) is ~9.6 M beam-edge tests per step, done in numpy;
that ray casting is ~95% of ir-sim's step time (cProfile).

Command: a heading-to-goal rule from the robot's state each step, v = 0.5 m/s and
w = clip(2 * wrap(bearing_to_goal - yaw), -4, 4) rad/s (zero once within 0.1 m of the goal). Every step the lidar
scan is read back with ``env.get_lidar_scan()`` (ir-sim ray-casts every object's sensors inside ``env.step``).

Headless: matplotlib is put on Agg before ir-sim is imported, ``irsim.make(..., headless=True)`` creates no
figure, window, keyboard or mouse handler, nothing is rendered or saved. ir-sim's output is silenced: its
import-time backend probe prints to stdout, so import, construction and stepping run with stdout/stderr redirected to a
null stream; the environment logger gets ``log_level="CRITICAL"`` and no log file, and its loguru sink (bound to
the redirected stdout) is removed by ``env.end()``.
"""

from __future__ import annotations

import contextlib
import io
import math
import tempfile
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from appl.world.world import World

JACKAL_LENGTH = 0.42
JACKAL_WIDTH = 0.33
LASER_HALF_ANGLE = 2.35619
LASER_RANGE_MIN = 0.1
LASER_RANGE_MAX = 30.0
LASER_NOISE_STD = 0.001
LASER_OFFSET_X = 0.055
V_MAX = 2.0
W_MAX = 4.0
CRUISE_V = 0.5
HEADING_GAIN = 2.0
GOAL_TOLERANCE = 0.1

_irsim: Any = None


class _NullStream(io.TextIOBase):
    """A text stream that swallows everything and is never closed (loguru sinks may keep a reference to it)."""

    def writable(self) -> bool:
        return True

    def write(self, s: str) -> int:
        return len(s)


_NULL = _NullStream()


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Swallow stdout/stderr and Python warnings for the duration."""
    with contextlib.redirect_stdout(_NULL), contextlib.redirect_stderr(_NULL), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def _import_irsim() -> Any:
    """Import irsim once, silently, with matplotlib on the Agg backend before and after."""
    global _irsim
    if _irsim is None:
        import matplotlib

        if matplotlib.get_backend().lower() != "agg":
            matplotlib.use("Agg")
        with _quiet():
            import irsim  # its import probes TkAgg/Qt5Agg and prints the failures
        if matplotlib.get_backend().lower() != "agg":  # on a machine with a display the probe may succeed
            matplotlib.use("Agg")
        _irsim = irsim
    return _irsim


def irsim_available() -> bool:
    """True when ir-sim imports (installed with all its dependencies)."""
    try:
        _import_irsim()
    except Exception:
        return False
    return True


def _scene(world: World, dt: float, beams: int) -> dict[str, Any]:
    xmin, ymin, xmax, ymax = (float(v) for v in world.bounds)
    margin = 1.0
    lidar = {
        "name": "lidar2d",
        "range_min": LASER_RANGE_MIN,
        "range_max": LASER_RANGE_MAX,
        "angle_range": 2.0 * LASER_HALF_ANGLE,
        "number": int(beams),
        "noise": True,
        "std": LASER_NOISE_STD,
        "angle_std": 0.0,
        "offset": [LASER_OFFSET_X, 0.0, 0.0],
    }
    robot = {
        "name": "jackal",
        "kinematics": {"name": "diff"},
        "shape": {"name": "rectangle", "length": JACKAL_LENGTH, "width": JACKAL_WIDTH},
        "state": [float(world.start.x), float(world.start.y), float(world.start.yaw)],
        "goal": [float(world.goal[0]), float(world.goal[1]), 0.0],
        "goal_threshold": GOAL_TOLERANCE,
        "vel_min": [-V_MAX, -W_MAX],
        "vel_max": [V_MAX, W_MAX],
        "sensors": [lidar],
    }
    obstacles: list[dict[str, Any]] = []
    if len(world.circles):
        obstacles.append({
            "number": len(world.circles),
            "distribution": {"name": "manual"},
            "state": [[float(x), float(y), 0.0] for x, y, _ in world.circles],
            "shape": [{"name": "circle", "radius": float(r)} for _, _, r in world.circles],
        })
    if len(world.segments):
        obstacles.append({
            "number": len(world.segments),
            "distribution": {"name": "manual"},
            "state": [[0.0, 0.0, 0.0]] * len(world.segments),
            "shape": [{"name": "linestring", "vertices": [[float(x1), float(y1)], [float(x2), float(y2)]]}
                      for x1, y1, x2, y2 in world.segments],
        })
    scene: dict[str, Any] = {
        "world": {
            "offset": [xmin - margin, ymin - margin],
            "width": (xmax - xmin) + 2 * margin,
            "height": (ymax - ymin) + 2 * margin,
            "step_time": float(dt),
            "sample_time": float(dt),
            "control_mode": "auto",
            "collision_mode": "stop",
        },
        "robot": [robot],
    }
    if obstacles:
        scene["obstacle"] = obstacles
    return scene


def _make_env(world: World, dt: float, beams: int, seed: int, tmp: str) -> Any:
    irsim = _import_irsim()
    path = Path(tmp) / "appl_peer.yaml"
    path.write_text(yaml.safe_dump(_scene(world, dt, beams), sort_keys=False))
    with _quiet():
        return irsim.make(str(path), headless=True, display=False, save_ani=False,
                          log_file=None, log_level="CRITICAL", seed=int(seed))


def _end(env: Any) -> None:
    with _quiet():
        env.end(ending_time=0.0)


def irsim_first_scan(world: World, beams: int = 720, seed: int = 0) -> dict[str, np.ndarray]:
    """The lidar scan ir-sim takes at construction, robot at world.start: {"angles", "ranges", "valid"}."""
    with tempfile.TemporaryDirectory(prefix="appl_irsim_") as tmp:
        env = _make_env(world, 0.1, beams, seed, tmp)
        try:
            scan = env.get_lidar_scan()
            angles = np.linspace(scan["angle_min"], scan["angle_max"], len(scan["ranges"]))
            return {"angles": angles, "ranges": np.array(scan["ranges"], dtype=np.float64),
                    "valid": np.array(scan["valid"], dtype=bool)}
        finally:
            _end(env)


def irsim_rtf(world: World, sim_seconds: float = 20.0, dt: float = 0.1, beams: int = 720, seed: int = 0) -> dict:
    """Real-time factor of ir-sim on `world`: the robot drives heading-to-goal at 0.5 m/s, lidar read every step.

    Only the stepping loop is timed (time.perf_counter), not the YAML writing or the scene construction.
    See the module docstring for the scene, the command and what ir-sim approximates.
    """
    if not (sim_seconds > 0 and dt > 0 and math.isfinite(sim_seconds) and math.isfinite(dt)):
        raise ValueError(f"sim_seconds and dt must be positive finite numbers (got {sim_seconds!r}, {dt!r})")
    if int(beams) < 1:
        raise ValueError(f"beams must be at least 1 (got {beams!r})")
    steps = max(1, int(round(sim_seconds / dt)))
    gx, gy = float(world.goal[0]), float(world.goal[1])
    irsim = _import_irsim()
    with tempfile.TemporaryDirectory(prefix="appl_irsim_") as tmp:
        env = _make_env(world, dt, beams, seed, tmp)
        try:
            action = np.zeros((2, 1))
            closest = math.inf
            with _quiet():
                t0 = time.perf_counter()
                for _ in range(steps):
                    x, y, yaw = (float(v) for v in env.get_robot_state()[:3, 0])
                    dx, dy = gx - x, gy - y
                    if dx * dx + dy * dy > GOAL_TOLERANCE * GOAL_TOLERANCE:
                        err = math.atan2(dy, dx) - yaw
                        err = math.atan2(math.sin(err), math.cos(err))
                        action[0, 0] = CRUISE_V
                        action[1, 0] = max(-W_MAX, min(W_MAX, HEADING_GAIN * err))
                    else:
                        action[:] = 0.0
                    env.step(action)
                    ranges = env.get_lidar_scan()["ranges"]
                    closest = min(closest, float(ranges.min()))
                wall = time.perf_counter() - t0
        finally:
            _end(env)
    sim = steps * dt
    wall = max(wall, 1e-12)
    return {
        "sim_seconds": sim,
        "steps": steps,
        "dt": float(dt),
        "wall_seconds": wall,
        "rtf": sim / wall,
        "us_per_step": wall / steps * 1e6,
        "beams": int(beams),
        "n_obstacles": int(len(world.circles) + len(world.segments)),
        "irsim_version": str(getattr(irsim, "__version__", "unknown")),
    }
