"""The Jackal: a differential-drive base with its hardware limits and its real footprint.

Limits are those of the Jackal's diff_drive_controller (2.0 m/s with 20 m/s^2, 4.0 rad/s with 25 rad/s^2,
cmd_vel_timeout 0.25 s). The simulation step is 10 ms by default. The base follows the limited command, with an
optional first-order actuation lag (`lag_tau` seconds) and an optional pure delay (`delay` seconds) for users who
want the sluggishness of a real base; both are 0 by default, as in the Gazebo diff-drive plugin's ideal tracking.
Collision is the *unpadded* footprint (0.42 x 0.33 m) touching an obstacle.

`base="skid-steer"` replaces the kinematic base with the rigid body Gazebo simulates: the controller's wheel
speeds (wheel separation x 1.5, as jackal_control sets) are imposed on four wheels, and the chassis (the
jackal_description mass and yaw inertia) moves under the Coulomb friction of their ground contacts (the wheels'
mu1 = mu2 = 0.5 of jackal.urdf.xacro; Gazebo takes the smaller of the two surfaces' coefficients). It slips in
turns, drifts sideways at speed and accelerates no faster than friction allows (docs/fidelity.md, "the base at
APPLR speeds").
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numba as nb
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
    base: str = "kinematic"  # "kinematic": the body follows the limited command; "skid-steer": a friction model
    # the skid-steer model's physical constants (jackal_description/urdf/jackal.urdf.xacro, jackal_control)
    mass: float = 19.53  # kg: the chassis (16.523) with the front laser (17.62 lumped) and four 0.477 kg wheels
    inertia_z: float = 0.57  # kg m^2 about the vertical axis, wheels included
    wheelbase: float = 0.262  # m between the front and rear axles
    track: float = 0.37559  # m between the left and right wheels
    wheel_separation_multiplier: float = 1.5  # jackal_control's diff_drive_controller setting
    friction: float = 0.5  # Coulomb coefficient of the wheel-ground contacts (the wheels' mu1 = mu2)
    slip_smoothing: float = 0.01  # m/s: slip speed below which friction grows linearly (numerical regularisation)

    def __post_init__(self) -> None:
        if self.base not in ("kinematic", "skid-steer"):
            raise ValueError(f"JackalConfig.base must be 'kinematic' or 'skid-steer' (got {self.base!r})")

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
    """The differential-drive base (kinematic, or skid-steer with `JackalConfig.base`). `command(v, w)` sets
    cmd_vel; `step()` advances one physics step."""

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
        self.vy = 0.0  # lateral body velocity (m/s): the skid-steer base's sideways slip, 0 for the kinematic one
        # the wheels' forward speed as the encoders measure it (the diff_drive_controller's odometry); it differs
        # from the body's speed by the slip
        self.wheel_v = state.v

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
        if cfg.base == "skid-steer":
            # the disturbance acts on the wheel speeds the controller sets; friction decides the body's motion
            half = 0.5 * cfg.wheel_separation_multiplier * cfg.track
            vc, wc = self._v + moving * self._nv, self._w + moving * self._nw
            self.wheel_v = vc
            s.v, self.vy, s.w = skid_steer_step(s.v, self.vy, s.w, vc - half * wc, vc + half * wc, dt, cfg.mass,
                                                cfg.inertia_z, 0.5 * cfg.wheelbase, 0.5 * cfg.track,
                                                cfg.friction * 9.81, cfg.slip_smoothing)
            yaw_mid = s.yaw + 0.5 * s.w * dt
            c, sn = math.cos(yaw_mid), math.sin(yaw_mid)
            s.x += (s.v * c - self.vy * sn) * dt
            s.y += (s.v * sn + self.vy * c) * dt
            nyaw = s.yaw + s.w * dt
            s.yaw = math.atan2(math.sin(nyaw), math.cos(nyaw))
            self.t += dt
            return
        # the disturbance is slip of the body against its wheels: the wheels turn at the tracked speeds
        self.wheel_v = self._v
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


@nb.njit(cache=True, error_model="numpy")
def skid_steer_step(vx: float, vy: float, w: float, u_left: float, u_right: float, dt: float, mass: float,
                    inertia: float, half_base: float, half_track: float, mu_g: float, eps: float
                    ) -> tuple[float, float, float]:
    """One step of a rigid body on four wheels whose rims move at `u_left` / `u_right` (m/s) against the ground.

    Body velocities (vx forward, vy left, w yaw rate) in, body velocities out. Each contact's Coulomb force
    -mu N slip / sqrt(|slip|^2 + eps^2) is linearised at the current slip and applied implicitly (a 3x3 solve),
    so the step is stable at any dt; four substeps follow the nonlinearity."""
    n_sub = 4
    h = dt / n_sub
    normal = mu_g * mass / 4.0  # mu N per wheel: the weight shared equally
    for _ in range(n_sub):
        # M (v_new - v) = h (sum_i J_i^T f_i + coriolis), f_i = -c_i (J_i v_new - (u_i, 0)), J_i = [[1, 0, -py],
        # [0, 1, px]]; A = M + h sum c_i J_i^T J_i is [[a, 0, ax], [0, a, ay], [ax, ay, aw]] (equal translational
        # terms, no x-y coupling)
        a = mass
        aw = inertia
        ax = 0.0
        ay = 0.0
        b0 = mass * vx + h * mass * w * vy
        b1 = mass * vy - h * mass * w * vx
        b2 = inertia * w
        for k in range(4):
            px = half_base if k < 2 else -half_base
            py = half_track if k % 2 == 0 else -half_track  # even k: left wheels
            u = u_left if k % 2 == 0 else u_right
            sx = vx - w * py - u
            sy = vy + w * px
            hc = h * normal / math.sqrt(sx * sx + sy * sy + eps * eps)
            a += hc
            aw += hc * (py * py + px * px)
            ax -= hc * py
            ay += hc * px
            b0 += hc * u  # b += h c J^T (u, 0)
            b2 -= hc * py * u
        # eliminate vx and vy: (aw - (ax^2 + ay^2) / a) w = b2 - (ax b0 + ay b1) / a
        w = (a * b2 - ax * b0 - ay * b1) / (a * aw - ax * ax - ay * ay)
        vx = (b0 - ax * w) / a
        vy = (b1 - ay * w) / a
    return vx, vy, w
