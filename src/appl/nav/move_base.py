"""move_base: the navigation stack G(x; theta) that APPL tunes (ros nav reference, sections 4 and 6).

`NavigationStack` is the black box the learners see: feed it the laser scan and odometry at the controller
rate, get cmd_vel (v, w); change its parameters at any moment with `set_params` (dynamic_reconfigure: a new
inflation_radius re-inflates both costmaps).

Inside: a local rolling-window costmap (10 x 10 m, 20 Hz) and a global costmap (10 Hz, as in BARN's odom
navigation), both built from the laser alone; navfn replanning at `planner_frequency`; the TrajectoryPlanner;
move_base's PLANNING / CONTROLLING / CLEARING state machine with controller and planner patience and the default
recovery list (conservative reset, rotate, aggressive reset, rotate).

Named deviations:
  * the global costmap covers the world's bounding box plus `global_margin` (default 1 m) rather than a fixed
    40 x 40 m square: outside it nothing can ever be sensed, so plans are the same unless they would detour
    further than the margin around the whole world;
  * the planner "thread" runs synchronously at the start of a controller tick when it is due, so a plan is
    available with zero latency (ROS: up to one planning time later).
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from appl.nav.costmap import Costmap2D, CostmapConfig, pad_footprint
from appl.nav.navfn import NavfnPlanner
from appl.nav.params import APPL_SPACE, ParamSpace
from appl.nav.trajectory_planner import (
    PlannerParams,
    TrajectoryPlanner,
    TrajectoryPlannerConfig,
    _shortest_angle,
    footprint_cost,
)


class State(Enum):
    PLANNING = 0
    CONTROLLING = 1
    CLEARING = 2


@dataclass
class NavConfig:
    controller_frequency: float = 20.0
    planner_frequency: float = 20.0
    controller_patience: float = 15.0
    planner_patience: float = 5.0
    oscillation_timeout: float = 0.0
    oscillation_distance: float = 0.5
    recovery_behavior_enabled: bool = True
    clearing_rotation_allowed: bool = True
    conservative_reset_dist: float = 3.0
    circumscribed_radius_param: float = 0.46  # local_costmap/circumscribed_radius default, for aggressive reset
    # The Jackal names its obstacle layer `obstacles_layer` while ClearCostmapRecovery clears `obstacles`,
    # so the two clearing recoveries clear nothing (reference 4.3). True = clear as intended.
    clear_costmap_effective: bool = False
    footprint: tuple[tuple[float, float], ...] = ((-0.21, -0.165), (-0.21, 0.165), (0.21, 0.165), (0.21, -0.165))
    footprint_padding: float = 0.1
    local_size: float = 10.0
    local_update_frequency: float = 20.0
    global_update_frequency: float = 10.0
    global_margin: float = 1.0
    costmap: CostmapConfig = field(default_factory=CostmapConfig)
    planner: TrajectoryPlannerConfig = field(default_factory=TrajectoryPlannerConfig)
    # rotate_recovery reads these once, from the TrajectoryPlannerROS namespace at start-up
    rotate_sim_granularity: float = 0.017
    rotate_frequency: float = 20.0
    rotate_max_vel: float = 1.57
    goal_yaw: float | None = None  # requested goal orientation; None = direction from start to goal


class RotateRecovery:
    """rotate_recovery: a blocking counter-clockwise full turn, aborted if the footprint would collide."""

    def __init__(self, stack: NavigationStack):
        self.stack = stack
        self.start: float | None = None
        self.got_180 = False

    def step(self, pose: np.ndarray) -> tuple[bool, float]:
        """Returns (done, w)."""
        st = self.stack
        cfg = st.cfg
        tol = cfg.planner.yaw_goal_tolerance
        cur = float(pose[2])
        if self.start is None:
            self.start = cur
        if self.got_180 and abs(_shortest_angle(cur, self.start)) <= tol:
            return True, 0.0
        if not self.got_180:
            d180 = abs(_shortest_angle(cur, self.start + math.pi))
            left = math.pi + d180
            if d180 < tol:
                self.got_180 = True
        else:
            left = abs(_shortest_angle(cur, self.start))
        lc = st.local
        sim = 0.0
        near = np.zeros((2, 1, 1), dtype=np.int32)
        while sim < left:
            if footprint_cost(lc.costs, lc.ox, lc.oy, lc.res, st.padded, float(pose[0]), float(pose[1]), cur + sim,
                              near, 0) < 0:
                return True, 0.0
            sim += cfg.rotate_sim_granularity
        w = math.sqrt(2 * cfg.planner.acc_lim_theta * left)
        w = min(max(w, cfg.planner.min_in_place_vel_theta), cfg.rotate_max_vel)
        return False, w


class ClearCostmapRecovery:
    def __init__(self, stack: NavigationStack, reset_distance: float):
        self.stack = stack
        self.reset_distance = reset_distance

    def step(self, pose: np.ndarray) -> tuple[bool, float]:
        if self.stack.cfg.clear_costmap_effective:
            for cm in (self.stack.local, self.stack.global_):
                cm.clear_outside(float(pose[0]), float(pose[1]), self.reset_distance)
        return True, 0.0


class NavigationStack:
    """move_base with navfn and TrajectoryPlannerROS, parameterised by theta in a ParamSpace."""

    def __init__(self, bounds: tuple[float, float, float, float], goal: tuple[float, float], start_yaw_hint: float,
                 theta: np.ndarray | None = None, cfg: NavConfig | None = None, space: ParamSpace = APPL_SPACE):
        self.cfg = cfg = cfg or NavConfig()
        self.space = space
        self.goal = (float(goal[0]), float(goal[1]))
        self.goal_yaw = cfg.goal_yaw if cfg.goal_yaw is not None else start_yaw_hint
        fp = np.array(cfg.footprint, dtype=np.float64)
        self.padded = pad_footprint(fp, cfg.footprint_padding)
        res = cfg.costmap.resolution
        n_local = int(round(cfg.local_size / res))
        self.local = Costmap2D(n_local, n_local, (0.0, 0.0), CostmapConfig(**vars(cfg.costmap)), self.padded,
                               rolling=True)
        xmin, ymin, xmax, ymax = bounds
        m = cfg.global_margin
        # keep the global grid on the same lattice as the local window (origin a multiple of res)
        gx0 = math.floor((xmin - m) / res) * res
        gy0 = math.floor((ymin - m) / res) * res
        gnx = int(math.ceil((xmax + m - gx0) / res))
        gny = int(math.ceil((ymax + m - gy0) / res))
        self.global_ = Costmap2D(gnx, gny, (gx0, gy0), CostmapConfig(**vars(cfg.costmap)), self.padded, rolling=False)
        self.navfn = NavfnPlanner()
        self.params = PlannerParams()
        self.tp = TrajectoryPlanner(cfg.planner, self.padded, self.params)
        self.theta = space.default.copy()
        if theta is not None:
            self.set_params(theta)
        else:
            self.set_params(space.default)
        self.recoveries = [
            ("conservative_reset", lambda: ClearCostmapRecovery(self, cfg.conservative_reset_dist)),
            ("rotate_recovery", lambda: RotateRecovery(self)),
            ("aggressive_reset", lambda: ClearCostmapRecovery(self, 4 * cfg.circumscribed_radius_param)),
            ("rotate_recovery", lambda: RotateRecovery(self)),
        ]
        if not cfg.clearing_rotation_allowed:
            self.recoveries = [r for r in self.recoveries if r[0] != "rotate_recovery"]
        self.reset()

    # --------------------------------------------------------------------------------------- parameters
    def set_params(self, theta: np.ndarray | dict) -> np.ndarray:
        """dynamic_reconfigure: validate against the space (clip silently), then route each value to the
        component its Param declares (the planner, or the inflation layer of one or both costmaps)."""
        vec = self.space.validate(theta, on_out_of_bounds="clip")
        inflation: dict[str, dict[str, float]] = {}
        for p, value in zip(self.space.params, vec):
            if p.component == "planner":
                setattr(self.params, p.name, max(1, int(value)) if p.integer else float(value))
            else:
                maps = ("local", "global") if p.component == "inflation" else (p.component.split("_")[0],)
                for m in maps:
                    inflation.setdefault(m, {})[p.name] = float(value)
        for m, values in inflation.items():
            (self.local if m == "local" else self.global_).set_inflation(**values)
        self.theta = vec
        return vec

    def reconfigure_callbacks(self) -> None:
        """What ROS runs for one round of dynamic_reconfigure calls that set the current values again (the APPLR
        code sets every parameter on every step): TrajectoryPlannerROS::reconfigureCB (`TrajectoryPlanner.reconfigure`:
        clears reached_goal) and InflationLayer::reconfigureCB on both costmaps, which re-inflates only when the
        radius or the scaling factor changed (`set_params` already re-inflates on a change), so nothing here."""
        self.tp.reconfigure()

    # --------------------------------------------------------------------------------------- episode
    def reset(self) -> None:
        """A new goal: clear costmaps (APPL calls clear_costmaps on every reset) and the state machine."""
        self.local.reset()
        self.global_.reset()
        self.state = State.PLANNING
        self.run_planner = True
        self.recovery_index = 0
        self.recovery_trigger = "PLANNING_R"
        self.active_recovery = None
        self.active_recovery_name = ""
        self.status = "active"  # active | succeeded | aborted
        self.plan: np.ndarray | None = None
        self._plan_key: tuple | None = None
        self._plan_cache: np.ndarray | None = None
        self.new_plan = False
        self.last_valid_plan = 0.0
        self.last_valid_control = 0.0
        self.last_osc_reset = 0.0
        self.osc_pose: tuple[float, float] | None = None
        self.next_plan_time = 0.0
        self.next_global_update = 0.0
        self.next_local_update = 0.0
        self.t = 0.0
        self.n_recoveries = 0
        self.n_plans = 0
        self.n_plan_failures = 0
        self.n_control_failures = 0
        self.recovery_log: list[tuple[float, str]] = []
        self.timing: defaultdict[str, float] = defaultdict(float)  # seconds spent per component
        self.calls: defaultdict[str, int] = defaultdict(int)
        self.tp.flags[:] = 0
        self.tp.plan = None

    # --------------------------------------------------------------------------------------- one tick
    def update_costmaps(self, t: float, pose: np.ndarray, sensor_xy: tuple[float, float], hits: np.ndarray) -> None:
        hx = np.ascontiguousarray(hits[:, 0])
        hy = np.ascontiguousarray(hits[:, 1])
        t0 = time.perf_counter()
        if t + 1e-9 >= self.next_local_update:
            self.local.update(pose, sensor_xy, hx, hy)
            self.next_local_update = t + 1.0 / self.cfg.local_update_frequency
            self.calls["local_costmap"] += 1
        t1 = time.perf_counter()
        if t + 1e-9 >= self.next_global_update:
            self.global_.update(pose, sensor_xy, hx, hy)
            self.next_global_update = t + 1.0 / self.cfg.global_update_frequency
            self.calls["global_costmap"] += 1
        t2 = time.perf_counter()
        self.timing["local_costmap"] += t1 - t0
        self.timing["global_costmap"] += t2 - t1

    def _make_plan(self, t: float, pose: np.ndarray) -> None:
        g = self.global_
        key = (g.version, g.world_to_map(float(pose[0]), float(pose[1])))
        if key == self._plan_key:
            plan = self._plan_cache  # same costs, same robot cell: navfn would return the same plan (exact)
        else:
            t0 = time.perf_counter()
            plan = self.navfn.plan(g, (float(pose[0]), float(pose[1])), self.goal)
            self._plan_key, self._plan_cache = key, plan
            self.timing["navfn"] += time.perf_counter() - t0
            self.calls["navfn"] += 1
        if plan is not None:
            self.n_plans += 1
            self.plan = plan
            self.new_plan = True
            self.last_valid_plan = t
            if self.run_planner:
                self.state = State.CONTROLLING
        else:
            self.n_plan_failures += 1
            patience_over = t > self.last_valid_plan + self.cfg.planner_patience
            if self.state == State.PLANNING and self.run_planner and patience_over:
                self.state = State.CLEARING
                self.run_planner = False
                self.recovery_trigger = "PLANNING_R"
        self.next_plan_time = t + 1.0 / self.cfg.planner_frequency

    def update_plan(self, t: float, pose: np.ndarray) -> np.ndarray | None:
        """Shadow mode (a person drives): keep the global plan current at planner_frequency, as move_base would,
        so a recording holds the plan the planner would have followed."""
        if t + 1e-9 >= self.next_plan_time:
            self._make_plan(t, pose)
        return self.plan

    def control(self, t: float, pose: np.ndarray, vel: tuple[float, float]) -> tuple[float, float] | None:
        """One controller tick. Returns cmd_vel, or None when move_base publishes nothing this cycle."""
        self.t = t
        if self.status != "active":
            return (0.0, 0.0)
        cfg = self.cfg
        if self.active_recovery is not None:  # blocking recovery behaviour in progress
            done, w = self.active_recovery.step(pose)
            if not done:
                return (0.0, w)
            self.active_recovery = None
            self.last_osc_reset = t
            self.last_valid_plan = t
            self.state = State.PLANNING
            self.recovery_index += 1
            # fall through: a new cycle starts in PLANNING
        if self.run_planner and self.state != State.CLEARING and t + 1e-9 >= self.next_plan_time:
            self._make_plan(t, pose)
        # executeCycle
        x, y = float(pose[0]), float(pose[1])
        if self.osc_pose is None or math.hypot(x - self.osc_pose[0], y - self.osc_pose[1]) >= cfg.oscillation_distance:
            self.last_osc_reset = t
            self.osc_pose = (x, y)
            if self.recovery_trigger == "OSCILLATION_R":
                self.recovery_index = 0
        if self.new_plan and self.plan is not None:
            self.new_plan = False
            self.tp.set_plan(self.plan.copy(), self.goal_yaw)
            if self.recovery_trigger == "PLANNING_R":
                self.recovery_index = 0
        if self.state == State.PLANNING:
            self.run_planner = True
            return None
        if self.state == State.CONTROLLING:
            if self.tp.reached_goal:
                self.status = "succeeded"
                self.run_planner = False
                return (0.0, 0.0)
            cmd: tuple[float, float] | None = None
            if cfg.oscillation_timeout > 0 and t > self.last_osc_reset + cfg.oscillation_timeout:
                cmd = (0.0, 0.0)
                self.state = State.CLEARING
                self.recovery_trigger = "OSCILLATION_R"
            t0 = time.perf_counter()
            ok, v, w = self.tp.compute_velocity(self.local, pose, vel)
            self.timing["local_planner"] += time.perf_counter() - t0
            self.calls["local_planner"] += 1
            if ok:
                self.last_valid_control = t
                if self.recovery_trigger == "CONTROLLING_R":
                    self.recovery_index = 0
                return (v, w)
            self.n_control_failures += 1
            if t > self.last_valid_control + cfg.controller_patience:
                self.state = State.CLEARING
                self.recovery_trigger = "CONTROLLING_R"
            else:
                self.last_valid_plan = t
                self.state = State.PLANNING
                self.run_planner = True
            return (0.0, 0.0) if cmd is None else cmd
        # CLEARING
        if cfg.recovery_behavior_enabled and self.recovery_index < len(self.recoveries):
            name, make = self.recoveries[self.recovery_index]
            self.active_recovery = make()
            self.active_recovery_name = name
            self.n_recoveries += 1
            self.recovery_log.append((t, name))
            done, w = self.active_recovery.step(pose)
            if not done:
                return (0.0, w)
            self.active_recovery = None
            self.last_osc_reset = t
            self.last_valid_plan = t
            self.state = State.PLANNING
            self.recovery_index += 1
            return (0.0, 0.0)
        self.status = "aborted"
        return (0.0, 0.0)
