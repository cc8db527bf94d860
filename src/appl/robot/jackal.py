"""The Jackal: a differential-drive base with its hardware limits and its real footprint.

Limits are those of the Jackal's diff_drive_controller (2.0 m/s with 20 m/s^2, 4.0 rad/s with 25 rad/s^2,
cmd_vel_timeout 0.25 s). The simulation step is 10 ms by default. The base follows the limited command, with an
optional first-order actuation lag (`lag_tau` seconds) and an optional pure delay (`delay` seconds) for users who
want the sluggishness of a real base; both are 0 by default, as in the Gazebo diff-drive plugin's ideal tracking.
Collision is the *unpadded* footprint (0.42 x 0.33 m) touching an obstacle.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass
class JackalConfig:
    length: float = 0.42  # footprint along x (m)
    width: float = 0.33  # footprint along y (m)
    max_v: float = 2.0  # m/s
    max_w: float = 4.0  # rad/s
    acc_v: float = 20.0  # m/s^2
    acc_w: float = 25.0  # rad/s^2
    cmd_timeout: float = 0.25  # s: zero velocity when no command arrives for this long
    dt: float = 0.01  # physics step (s)
    lag_tau: float = 0.0  # first-order actuation lag time constant (s); 0 = none
    delay: float = 0.0  # pure command delay (s); 0 = none
    # Imperfect velocity tracking of the skid-steered base (Gazebo's Jackal slips and wobbles, its in-place
    # rotations drift by centimetres): an Ornstein-Uhlenbeck disturbance on the executed (v, w). Without it a
    # perfect base can sit forever in a spot where the TrajectoryPlanner's in-place rotation is free and every
    # forward rollout touches the inflation band (it then spins in place); in Gazebo the drift breaks that tie.
    # Calibrated on the 300 BARN worlds with the scaled planner biases; the calibration, its measured effect and
    # what the unscaled biases change are in docs/deviations.md and docs/fidelity.md.
    motion_noise_v: float = 0.04  # stationary std (m/s); 0 = perfect tracking
    motion_noise_w: float = 0.1  # stationary std (rad/s)
    motion_noise_tau: float = 0.4  # correlation time (s)

    @property
    def footprint(self) -> np.ndarray:
        hl, hw = self.length / 2, self.width / 2
        return np.array([[-hl, -hw], [-hl, hw], [hl, hw], [hl, -hw]])


@dataclass
class RobotState:
    x: float
    y: float
    yaw: float
    v: float = 0.0
    w: float = 0.0

    def pose(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw])


class Jackal:
    """Kinematic differential-drive base. `command(v, w, t)` sets cmd_vel; `step()` advances one physics step."""

    def __init__(self, config: JackalConfig, state: RobotState, rng: np.random.Generator | None = None):
        self.cfg = config
        self.state = state
        self.rng = rng or np.random.default_rng(0)
        self._nv = 0.0  # disturbance state
        self._nw = 0.0
        self._v = state.v  # ideal (tracked) velocities before the disturbance
        self._w = state.w
        self.t = 0.0
        self._cmd = (0.0, 0.0)
        self._cmd_time = -1e9
        self._queue: deque[tuple[float, float, float]] = deque()

    def command(self, v: float, w: float) -> None:
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f"cmd_vel must be finite (got v={v}, w={w})")
        if self.cfg.delay > 0:
            self._queue.append((self.t + self.cfg.delay, v, w))
        else:
            self._cmd = (v, w)
            self._cmd_time = self.t

    def step(self) -> None:
        cfg = self.cfg
        dt = cfg.dt
        while self._queue and self._queue[0][0] <= self.t + 1e-12:
            _, v, w = self._queue.popleft()
            self._cmd = (v, w)
            self._cmd_time = self.t
        v_cmd, w_cmd = self._cmd
        if self.t - self._cmd_time > cfg.cmd_timeout + 1e-9:
            v_cmd, w_cmd = 0.0, 0.0
        v_cmd = min(max(v_cmd, -cfg.max_v), cfg.max_v)
        w_cmd = min(max(w_cmd, -cfg.max_w), cfg.max_w)
        s = self.state
        if cfg.lag_tau > 0:
            a = 1.0 - math.exp(-dt / cfg.lag_tau)
            v_cmd = self._v + a * (v_cmd - self._v)
            w_cmd = self._w + a * (w_cmd - self._w)
        self._v += min(max(v_cmd - self._v, -cfg.acc_v * dt), cfg.acc_v * dt)
        self._w += min(max(w_cmd - self._w, -cfg.acc_w * dt), cfg.acc_w * dt)
        if cfg.motion_noise_v > 0 or cfg.motion_noise_w > 0:
            decay = math.exp(-dt / cfg.motion_noise_tau)
            kick = math.sqrt(1.0 - decay * decay)
            z = self.rng.standard_normal(2)
            self._nv = decay * self._nv + kick * cfg.motion_noise_v * z[0]
            self._nw = decay * self._nw + kick * cfg.motion_noise_w * z[1]
        # a base at rest stays at rest: the disturbance fades in with the tracked motion
        moving = min(1.0, abs(self._v) / 0.1 + abs(self._w) / 0.3)
        s.v = min(max(self._v + moving * self._nv, -cfg.max_v), cfg.max_v)
        s.w = min(max(self._w + moving * self._nw, -cfg.max_w), cfg.max_w)
        # exact unicycle integration over the step (arc)
        if abs(s.w) > 1e-9:
            r = s.v / s.w
            nyaw = s.yaw + s.w * dt
            s.x += r * (math.sin(nyaw) - math.sin(s.yaw))
            s.y -= r * (math.cos(nyaw) - math.cos(s.yaw))
            s.yaw = math.atan2(math.sin(nyaw), math.cos(nyaw))
        else:
            s.x += s.v * dt * math.cos(s.yaw)
            s.y += s.v * dt * math.sin(s.yaw)
        self.t += dt
