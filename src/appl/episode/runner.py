"""Run one world with a parameter policy: world -> laser -> navigation stack -> robot (seed Alg. 1 deployment).

The robot integrates at `jackal.dt` (10 ms); the laser, the costmaps and move_base run at the controller rate
(20 Hz); the policy is asked for parameters every `policy_period` seconds (seed: 2 s, released code: 1 s).
A trial ends on success (within `goal_radius` of the goal, or past `success_y` when set), collision (the real
footprint touches an obstacle) or the time limit. Seeds drive the laser noise and the start jitter, so repeated
trials differ the way Gazebo trials do.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from appl.nav.move_base import NavConfig, NavigationStack
from appl.policies.base import FixedPolicy, MetaObservation, ParameterPolicy
from appl.robot.geometry import Geometry
from appl.robot.jackal import Jackal, JackalConfig, RobotState
from appl.robot.laser import Laser, LaserConfig
from appl.world.world import World


@dataclass
class EpisodeConfig:
    time_limit: float = 100.0
    goal_radius: float = 1.0
    success_y: float | None = None  # APPLR-style success: y beyond this value
    policy_period: float = 1.0
    start_jitter_xy: float = 0.0  # std of the start position jitter (m)
    start_jitter_yaw: float = 0.0  # std of the start yaw jitter (rad)
    record_laser: bool = False
    local_goal_lookahead: float = 1.0  # local goal for the meta-observation: this far ahead on the global plan
    jackal: JackalConfig = field(default_factory=JackalConfig)
    laser: LaserConfig = field(default_factory=LaserConfig)
    nav: NavConfig = field(default_factory=NavConfig)


@dataclass
class EpisodeResult:
    world: str
    seed: int
    outcome: str  # success | collision | timeout
    time: float  # traversal time (s); the time limit when not successful
    path_length: float
    n_recoveries: int
    n_plans: int
    n_control_failures: int
    aborted: bool
    wall_time: float
    log: dict[str, np.ndarray]
    recovery_log: list[tuple[float, str]]
    stack: NavigationStack | None = None  # the navigation stack at the end (costmaps, last plan), for pictures

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    def summary(self) -> dict:
        return {"world": self.world, "seed": self.seed, "outcome": self.outcome, "time": round(self.time, 3),
                "path_length": round(self.path_length, 3), "recoveries": self.n_recoveries,
                "aborted": self.aborted, "wall_time": round(self.wall_time, 4)}


def local_goal_angle(plan: np.ndarray | None, pose: np.ndarray, goal: tuple[float, float], lookahead: float) -> float:
    """Angle, in the robot frame, of the point `lookahead` metres ahead along the global plan (the goal if no plan)."""
    x, y, yaw = pose
    target = goal
    if plan is not None and len(plan) > 1:
        d = np.hypot(plan[:, 0] - x, plan[:, 1] - y)
        i0 = int(np.argmin(d))
        seg = np.hypot(np.diff(plan[i0:, 0]), np.diff(plan[i0:, 1]))
        acc = np.concatenate([[0.0], np.cumsum(seg)])
        k = int(np.searchsorted(acc, lookahead))
        k = min(i0 + k, len(plan) - 1)
        target = (plan[k, 0], plan[k, 1])
    a = math.atan2(target[1] - y, target[0] - x) - yaw
    return math.atan2(math.sin(a), math.cos(a))


def run_episode(world: World, policy: ParameterPolicy | None = None, seed: int = 0,
                config: EpisodeConfig | None = None, geometry: Geometry | None = None) -> EpisodeResult:
    cfg = config or EpisodeConfig()
    policy = policy or FixedPolicy()
    rng = np.random.default_rng(seed)
    wall0 = time.perf_counter()
    geometry = geometry or Geometry(world)
    sx = world.start.x + rng.normal(0.0, cfg.start_jitter_xy) if cfg.start_jitter_xy > 0 else world.start.x
    sy = world.start.y + rng.normal(0.0, cfg.start_jitter_xy) if cfg.start_jitter_xy > 0 else world.start.y
    syaw = world.start.yaw + (rng.normal(0.0, cfg.start_jitter_yaw) if cfg.start_jitter_yaw > 0 else 0.0)
    robot = Jackal(cfg.jackal, RobotState(sx, sy, syaw), rng)
    laser = Laser(cfg.laser, geometry, rng)
    goal_dir = math.atan2(world.goal[1] - sy, world.goal[0] - sx)
    nav = NavigationStack(world.bounds, world.goal, goal_dir, policy.space.default, cfg.nav, policy.space)
    policy.reset()
    hl, hw = cfg.jackal.length / 2, cfg.jackal.width / 2
    ctrl_dt = 1.0 / cfg.nav.controller_frequency
    steps_per_ctrl = max(1, int(round(ctrl_dt / cfg.jackal.dt)))
    angles = cfg.laser.angles
    n_ticks_max = int(math.ceil(cfg.time_limit / ctrl_dt)) + 1
    logs: dict[str, list] = {k: [] for k in ("t", "x", "y", "yaw", "v", "w", "cmd_v", "cmd_w", "state")}
    theta_log: list[np.ndarray] = []
    theta_t: list[float] = []
    scans: list[np.ndarray] = []
    outcome = "timeout"
    next_policy = 0.0
    theta = nav.theta.copy()
    path_length = 0.0
    t_end = cfg.time_limit
    cmd = (0.0, 0.0)
    state_code = {"PLANNING": 0, "CONTROLLING": 1, "CLEARING": 2}
    for tick in range(n_ticks_max):
        t = tick * ctrl_dt
        s = robot.state
        pose = np.array([s.x, s.y, s.yaw])
        t_l0 = time.perf_counter()
        scan = laser.scan(s.x, s.y, s.yaw)
        nav.timing["laser"] += time.perf_counter() - t_l0
        nav.calls["laser"] += 1
        if t + 1e-9 >= next_policy:
            obs = MetaObservation(t, scan, angles, pose, np.array([s.v, s.w]), np.array(world.goal),
                                  local_goal_angle(nav.plan, pose, world.goal, cfg.local_goal_lookahead), theta)
            theta = nav.set_params(policy(obs))
            theta_log.append(theta.copy())
            theta_t.append(t)
            next_policy += cfg.policy_period
        ok = np.isfinite(scan)
        ox, oy = laser.origin(s.x, s.y, s.yaw)
        a = angles[ok] + s.yaw
        hits = np.empty((int(ok.sum()), 2))
        hits[:, 0] = ox + scan[ok] * np.cos(a)
        hits[:, 1] = oy + scan[ok] * np.sin(a)
        nav.update_costmaps(t, pose, (ox, oy), hits)
        out = nav.control(t, pose, (s.v, s.w))
        if out is not None:
            cmd = out
            robot.command(*cmd)
        logs["t"].append(t)
        logs["x"].append(s.x)
        logs["y"].append(s.y)
        logs["yaw"].append(s.yaw)
        logs["v"].append(s.v)
        logs["w"].append(s.w)
        logs["cmd_v"].append(cmd[0])
        logs["cmd_w"].append(cmd[1])
        logs["state"].append(3 if nav.active_recovery is not None else state_code[nav.state.name])
        if cfg.record_laser:
            scans.append(scan.astype(np.float32))
        done = False
        for k in range(steps_per_ctrl):
            px, py = s.x, s.y
            robot.step()
            path_length += math.hypot(s.x - px, s.y - py)
            tt = t + (k + 1) * cfg.jackal.dt
            if geometry.clearance(s.x, s.y, s.yaw, hl, hw, 0.05) < 0:
                outcome, t_end, done = "collision", tt, True
                break
            reached = math.hypot(s.x - world.goal[0], s.y - world.goal[1]) <= cfg.goal_radius
            if cfg.success_y is not None:
                reached = s.y >= cfg.success_y
            if reached:
                outcome, t_end, done = "success", tt, True
                break
            if tt >= cfg.time_limit - 1e-9:
                outcome, t_end, done = "timeout", cfg.time_limit, True
                break
        if done:
            break
        if nav.status == "aborted" and abs(s.v) < 1e-6 and abs(s.w) < 1e-6:
            # move_base gave up and the robot stands still: nothing can change until the time limit
            outcome, t_end = "timeout", cfg.time_limit
            break
    log = {k: np.asarray(v) for k, v in logs.items()}
    log["theta"] = np.asarray(theta_log)
    log["theta_t"] = np.asarray(theta_t)
    if cfg.record_laser:
        log["scan"] = np.asarray(scans)
    return EpisodeResult(world.name, seed, outcome, t_end, path_length, nav.n_recoveries, nav.n_plans,
                         nav.n_control_failures, nav.status == "aborted", time.perf_counter() - wall0, log,
                         nav.recovery_log, nav)
