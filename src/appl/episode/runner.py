"""Run one world with a parameter policy: world -> laser -> navigation stack -> robot (seed Alg. 1 deployment).

The robot integrates at `jackal.dt` (10 ms); the laser, the costmaps and move_base run at the controller rate
(20 Hz); the policy is asked for parameters every `policy_period` seconds (seed: 2 s, released code: 1 s).
A trial ends on success (within `goal_radius` of the goal, or past `success_y` when set), collision (the real
footprint touches an obstacle; with `contact="block"` contact does not end the trial, the obstacle stops the base
instead) or the time limit. With `start_timer_radius` the trial's clock restarts whenever the robot is within that
distance of its start (BARN's timing runner), and the time limit applies to that clock. Seeds drive the laser noise
and the start jitter, so repeated trials differ the way Gazebo trials do.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from appl.nav.move_base import NavConfig, NavigationStack
from appl.nav.params import APPL_SPACE, ParamSpace
from appl.policies.base import FixedPolicy, MetaObservation, ParameterPolicy
from appl.policies.observation import meta_observation
from appl.robot.contact import block_motion
from appl.robot.geometry import Geometry
from appl.robot.jackal import Jackal, JackalConfig, RobotState
from appl.robot.laser import Laser, LaserConfig, scan_points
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
    # "end": contact of the real footprint with an obstacle ends the trial (a collision); "block": contact does
    # not end it, the obstacle stops the motion into it (the robot stalls or slides; BARN's timing runner and the
    # APPLR code's environment have no collision check).
    contact: str = "end"
    # The movement-start timer: the trial clock restarts whenever the robot is within this distance (m) of its
    # start; the time limit and the reported time are on that clock. None: the clock starts at t = 0.
    start_timer_radius: float | None = None
    # With the movement-start timer, a robot that never leaves its start would restart the clock forever: the
    # trial also ends (a timeout) after this much simulated time. None: 3 x time_limit.
    max_sim_time: float | None = None
    # Model every parameter update as the dynamic_reconfigure callbacks ROS runs for it, even when no value
    # changes (TrajectoryPlannerROS::reconfigureCB; see NavigationStack.reconfigure_callbacks).
    reconfigure_on_update: bool = False
    # What the stack and the policy read as odometry (move_base's odometry/filtered and the odom -> base_link tf).
    # "truth": the body's true pose and velocity. "wheel-imu": the Jackal's EKF inputs (jackal_control
    # robot_localization.yaml): heading and yaw rate from the IMU, forward speed from the wheel encoders, no
    # sideways motion, the position dead-reckoned from those, so it drifts from the truth by the base's slip.
    # The laser's returns are placed in that odom frame; success, contact and rewards stay on the truth.
    odometry: str = "truth"
    # The goal radius and the movement-start timer read the odometry instead of the true pose (BARN's timing
    # runner); the same thing when odometry = "truth".
    judged_on_odometry: bool = False

    def __post_init__(self) -> None:
        if self.contact not in ("end", "block"):
            raise ValueError(f"EpisodeConfig.contact must be 'end' or 'block', got {self.contact!r}")
        if self.odometry not in ("truth", "wheel-imu"):
            raise ValueError(f"EpisodeConfig.odometry must be 'truth' or 'wheel-imu', got {self.odometry!r}")
        r = self.start_timer_radius
        if r is not None and not (math.isfinite(r) and r > 0):
            raise ValueError(f"EpisodeConfig.start_timer_radius must be a positive number or None, got {r!r}")


@dataclass
class EpisodeStats:
    """What a protocol needs beyond the outcome: the clock, in-place rotation, contact and the start trace."""

    timer_start: float = 0.0  # simulated time at which the trial clock last (re)started (s)
    sim_end: float = 0.0  # simulated time at the end of the trial (s)
    rotating: float = 0.0  # seconds with an in-place rotation commanded (|v| < 0.01 m/s, |w| > 0.01 rad/s)
    contact: float = 0.0  # seconds the base was blocked by an obstacle (contact="block")
    odom_error: float = 0.0  # largest distance between the odometry's position and the true one (m)
    # (t, x, y) at 10 Hz while the robot is within twice the timer radius of its start: enough to recompute
    # the movement-start timer for any radius up to that
    start_trace: list[tuple[float, float, float]] = field(default_factory=list)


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
    stats: EpisodeStats = field(default_factory=EpisodeStats)

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    def summary(self) -> dict:
        return {"world": self.world, "seed": self.seed, "outcome": self.outcome, "time": round(self.time, 3),
                "path_length": round(self.path_length, 3), "recoveries": self.n_recoveries,
                "aborted": self.aborted, "wall_time": round(self.wall_time, 4)}


def warm_up(world: World, config: EpisodeConfig | None = None, space: ParamSpace = APPL_SPACE) -> float:
    """Run one tick under a person's command and one under move_base on a throwaway simulation of `world`, so
    every compiled kernel is loaded (or compiled, on the first run after install) before anyone waits on it.
    Returns the seconds it took."""
    t0 = time.perf_counter()
    sim = Simulation(world, 0, config, space)
    sim.observe()
    sim.tick((0.0, 0.0))
    sim.set_params(space.default)
    sim.tick(None)
    return time.perf_counter() - t0


class Simulation:
    """One trial in progress: world -> laser -> navigation stack -> robot, advanced one controller tick at a time.

    `sense()` takes the laser scan of the current tick, `observe()` builds the policy's meta-observation from it,
    `set_params()` reconfigures the stack, `tick()` runs costmaps + move_base + 50 ms of physics. Both the
    episode runner and the Gymnasium meta-environment drive this one loop."""

    STATE_CODE = {"PLANNING": 0, "CONTROLLING": 1, "CLEARING": 2}

    def __init__(self, world: World, seed: int = 0, config: EpisodeConfig | None = None,
                 space: ParamSpace = APPL_SPACE, geometry: Geometry | None = None):
        self.cfg = cfg = config or EpisodeConfig()
        self.world = world
        self.seed = seed
        self.space = space
        self.rng = rng = np.random.default_rng(seed)
        self.wall0 = time.perf_counter()
        self.geometry = geometry or Geometry(world)
        sx = world.start.x + rng.normal(0.0, cfg.start_jitter_xy) if cfg.start_jitter_xy > 0 else world.start.x
        sy = world.start.y + rng.normal(0.0, cfg.start_jitter_xy) if cfg.start_jitter_xy > 0 else world.start.y
        syaw = world.start.yaw + (rng.normal(0.0, cfg.start_jitter_yaw) if cfg.start_jitter_yaw > 0 else 0.0)
        self.robot = Jackal(cfg.jackal, RobotState(sx, sy, syaw), rng)
        self.laser = Laser(cfg.laser, self.geometry, rng)
        goal_dir = math.atan2(world.goal[1] - sy, world.goal[0] - sx)
        self.nav = NavigationStack(world.bounds, world.goal, goal_dir, space.default, cfg.nav, space)
        self.ctrl_dt = 1.0 / cfg.nav.controller_frequency
        self.steps_per_ctrl = max(1, int(round(self.ctrl_dt / cfg.jackal.dt)))
        self.angles = cfg.laser.angles
        self.tick_index = 0
        self.outcome: str | None = None  # success | collision | timeout once done
        self.t_end = cfg.time_limit
        self.path_length = 0.0
        self.cmd = (0.0, 0.0)
        self.scan: np.ndarray | None = None
        self.logs: dict[str, list] = {k: [] for k in ("t", "x", "y", "yaw", "v", "w", "cmd_v", "cmd_w", "state")}
        self.theta_log: list[np.ndarray] = []
        self.theta_t: list[float] = []
        self.scans: list[np.ndarray] = []
        self.stats = EpisodeStats()
        self.start_xy = (sx, sy)
        self.odom_xy = [sx, sy]  # the dead-reckoned position of odometry="wheel-imu"
        self.max_sim_time = (cfg.max_sim_time if cfg.max_sim_time is not None else 3.0 * cfg.time_limit) \
            if cfg.start_timer_radius is not None else cfg.time_limit

    @property
    def t(self) -> float:
        return self.tick_index * self.ctrl_dt

    @property
    def done(self) -> bool:
        return self.outcome is not None

    @property
    def theta(self) -> np.ndarray:
        return self.nav.theta

    def pose(self) -> np.ndarray:
        s = self.robot.state
        return np.array([s.x, s.y, s.yaw])

    def odometry(self) -> tuple[np.ndarray, tuple[float, float]]:
        """The robot's odometry as move_base reads it (`EpisodeConfig.odometry`): pose (x, y, yaw), velocity (v, w)."""
        s = self.robot.state
        if self.cfg.odometry == "truth":
            return self.pose(), (s.v, s.w)
        return np.array([self.odom_xy[0], self.odom_xy[1], s.yaw]), (self.robot.wheel_v, s.w)

    def sense(self) -> np.ndarray:
        """The laser scan of the current tick (taken once per tick)."""
        if self.scan is None:
            s = self.robot.state
            t0 = time.perf_counter()
            self.scan = self.laser.scan(s.x, s.y, s.yaw)
            self.nav.timing["laser"] += time.perf_counter() - t0
            self.nav.calls["laser"] += 1
        return self.scan

    def observe(self) -> MetaObservation:
        pose, vel = self.odometry()
        return meta_observation(self.t, self.sense(), self.angles, pose, vel, self.world.goal,
                                self.nav.plan, self.nav.theta, self.cfg.local_goal_lookahead)

    def set_params(self, theta: np.ndarray) -> np.ndarray:
        """dynamic_reconfigure of the stack; whatever comes in is clipped into Theta."""
        out = self.nav.set_params(theta)
        if self.cfg.reconfigure_on_update:
            self.nav.reconfigure_callbacks()
        self.theta_log.append(out.copy())
        self.theta_t.append(self.t)
        return out

    def tick(self, command: tuple[float, float] | None = None) -> bool:
        """One controller tick: costmaps from the scan, move_base, then physics until the next tick. Returns done.

        With `command`, a driver other than move_base (a person, a teleoperation device) gives cmd_vel; the stack
        still updates its costmaps and global plan in the shadow."""
        if self.done:
            return True
        cfg, nav, robot, world = self.cfg, self.nav, self.robot, self.world
        scan = self.sense()
        s = robot.state
        t = self.t
        pose, vel = self.odometry()
        sensor_xy, hits = scan_points(cfg.laser, scan, *pose)  # the returns in the odom frame
        nav.update_costmaps(t, pose, sensor_xy, hits)
        if command is None:
            out = nav.control(t, pose, vel)
        else:
            nav.update_plan(t, pose)
            out = (float(command[0]), float(command[1]))
        if out is not None:
            self.cmd = out
            robot.command(*out)
        lg = self.logs
        lg["t"].append(t)
        lg["x"].append(s.x)
        lg["y"].append(s.y)
        lg["yaw"].append(s.yaw)
        lg["v"].append(s.v)
        lg["w"].append(s.w)
        lg["cmd_v"].append(self.cmd[0])
        lg["cmd_w"].append(self.cmd[1])
        lg["state"].append(3 if nav.active_recovery is not None else self.STATE_CODE[nav.state.name])
        if cfg.record_laser:
            self.scans.append(scan.astype(np.float32))
        st = self.stats
        if abs(self.cmd[0]) < 0.01 and abs(self.cmd[1]) > 0.01:
            st.rotating += self.ctrl_dt
        radius = cfg.start_timer_radius
        if radius is not None:  # the position the timer reads
            jx, jy = (float(pose[0]), float(pose[1])) if cfg.judged_on_odometry else (s.x, s.y)
            d0 = math.hypot(jx - self.start_xy[0], jy - self.start_xy[1])
            if d0 <= 2.0 * radius and self.tick_index % 2 == 0:
                st.start_trace.append((round(t, 3), round(jx, 4), round(jy, 4)))
        hl, hw = cfg.jackal.length / 2, cfg.jackal.width / 2
        block = cfg.contact == "block"
        dead_reckon = cfg.odometry == "wheel-imu"
        judge_odom = dead_reckon and cfg.judged_on_odometry  # the goal and the timer read the dead-reckoned position
        for k in range(self.steps_per_ctrl):
            px, py, pyaw = s.x, s.y, s.yaw
            robot.step()
            tt = t + (k + 1) * cfg.jackal.dt
            if block:
                (s.x, s.y, s.yaw), blocked = block_motion(self.geometry, (px, py, pyaw), (s.x, s.y, s.yaw), hl, hw)
                if blocked:
                    st.contact += cfg.jackal.dt
            if dead_reckon:  # the wheels' forward speed along the IMU's mid-step heading
                yaw_mid = pyaw + 0.5 * math.remainder(s.yaw - pyaw, math.tau)
                step = robot.wheel_v * cfg.jackal.dt
                self.odom_xy[0] += step * math.cos(yaw_mid)
                self.odom_xy[1] += step * math.sin(yaw_mid)
            self.path_length += math.hypot(s.x - px, s.y - py)
            if not block and self.geometry.clearance(s.x, s.y, s.yaw, hl, hw, 0.05) < 0:
                self.outcome, self.t_end = "collision", tt
                break
            jx, jy = (self.odom_xy[0], self.odom_xy[1]) if judge_odom else (s.x, s.y)
            if radius is not None and math.hypot(jx - self.start_xy[0], jy - self.start_xy[1]) <= radius:
                st.timer_start = tt
            clock = tt - st.timer_start
            if cfg.success_y is not None:
                reached = s.y >= cfg.success_y
            else:
                reached = math.hypot(jx - world.goal[0], jy - world.goal[1]) <= cfg.goal_radius
            if reached:
                self.outcome, self.t_end = "success", clock
                break
            if clock >= cfg.time_limit - 1e-9 or tt >= self.max_sim_time - 1e-9:
                self.outcome, self.t_end = "timeout", cfg.time_limit
                break
        if dead_reckon:
            st.odom_error = max(st.odom_error, math.hypot(self.odom_xy[0] - s.x, self.odom_xy[1] - s.y))
        st.sim_end = self.t + self.ctrl_dt if self.outcome is None else t + (k + 1) * cfg.jackal.dt
        self.tick_index += 1
        self.scan = None
        if not self.done and nav.status == "aborted" and abs(s.v) < 1e-6 and abs(s.w) < 1e-6:
            # move_base gave up and the robot stands still: nothing can change until the time limit
            self.outcome, self.t_end = "timeout", cfg.time_limit
        return self.done

    def result(self) -> EpisodeResult:
        log = {k: np.asarray(v) for k, v in self.logs.items()}
        log["theta"] = np.asarray(self.theta_log)
        log["theta_t"] = np.asarray(self.theta_t)
        if self.cfg.record_laser:
            log["scan"] = np.asarray(self.scans)
        nav = self.nav
        return EpisodeResult(self.world.name, self.seed, self.outcome or "timeout", self.t_end, self.path_length,
                             nav.n_recoveries, nav.n_plans, nav.n_control_failures, nav.status == "aborted",
                             time.perf_counter() - self.wall0, log, nav.recovery_log, nav, self.stats)


def run_episode(world: World, policy: ParameterPolicy | None = None, seed: int = 0,
                config: EpisodeConfig | None = None, geometry: Geometry | None = None) -> EpisodeResult:
    """One trial of `policy` on `world` (Alg. 1's deployment loop): the policy is asked for theta every
    `config.policy_period` seconds with the current meta-observation."""
    cfg = config or EpisodeConfig()
    policy = policy or FixedPolicy()
    sim = Simulation(world, seed, cfg, policy.space, geometry)
    policy.reset()
    next_policy = 0.0
    while not sim.done:
        if sim.t + 1e-9 >= next_policy:
            sim.set_params(policy(sim.observe()))
            next_policy += cfg.policy_period
        sim.tick()
    return sim.result()
