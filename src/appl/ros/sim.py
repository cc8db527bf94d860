"""`appl ros sim WORLD`: the simulator behind the Jackal's ROS interface, on a real ROS master.

Each 50 ms controller tick (in real time, or `speed` times faster) it publishes what the Jackal and move_base
publish: the laser scan (/front/scan, sensor_msgs/LaserScan, +inf = no return), odometry (/odometry/filtered),
move_base's global plan (/move_base/NavfnROS/plan, on every new plan), the current goal
(/move_base/current_goal, latched) and the command (/cmd_vel). A goal sent to /move_base_simple/goal replaces
the world's. move_base's parameters are served by real dynamic_reconfigure servers on
/move_base/TrajectoryPlannerROS (BaseLocalPlanner.cfg's parameter set) and
/move_base/{local,global}_costmap/inflater_layer (InflationPlugin.cfg's), started with the simulated stack's
values; what a client sets there reconfigures the simulated stack, clipped to the servers' ranges. Parameters the
simulator does not model (sim_time, acc_lim_x, ...) are served and stored but change nothing, and a change to
one is said once on /rosout. Odometry is ground truth in the world frame ("odom"); no tf is published.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, fields, replace

import numpy as np

from appl.episode.runner import EpisodeConfig, Simulation
from appl.nav.params import ROS_NAMESPACES, ROUTES, Param, ParamSpace
from appl.nav.trajectory_planner import TrajectoryPlannerConfig
from appl.ros import require_rospy
from appl.ros.node import Topics
from appl.ros.reconfigure import BASE_LOCAL_PLANNER, INFLATION_PLUGIN, config_type
from appl.world.world import World

#: what the simulated stack models of the servers' parameters, with the servers' ranges (clipped into them)
SERVED_SPACE = ParamSpace(
    (
        Param("max_vel_x", 0.0, 20.0),
        Param("max_vel_theta", 0.0, 20.0),
        Param("vx_samples", 1, 300, integer=True),
        Param("vtheta_samples", 1, 300, integer=True),
        Param("occdist_scale", 0.0, 5.0),
        Param("pdist_scale", 0.0, 5.0, ros_name="path_distance_bias"),
        Param("gdist_scale", 0.0, 5.0, ros_name="goal_distance_bias"),
        Param("inflation_radius", 0.0, 50.0, component="local_inflation"),
        Param("cost_scaling_factor", 0.0, 100.0, component="local_inflation"),
    ),
    name="ros-served",
)
PLANNER_NS = ROS_NAMESPACES["planner"][0]
LOCAL_NS = ROS_NAMESPACES["local_inflation"][0]
GLOBAL_NS = ROS_NAMESPACES["global_inflation"][0]


@dataclass
class SimTopics(Topics):
    """The node's topics (the Jackal's), and the two the simulator also serves: the goal it takes and cmd_vel."""

    goal_in: str = "/move_base_simple/goal"
    cmd_vel: str = "/cmd_vel"


def _quat(yaw: float):
    from geometry_msgs.msg import Quaternion

    return Quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


class RosSim:
    """One simulated Jackal + move_base on the ROS graph."""

    def __init__(self, world: World, seed: int = 0, config: EpisodeConfig | None = None,
                 topics: SimTopics | None = None, speed: float = 1.0, kill_scan_at: float | None = None,
                 loop: bool = False, update_log: int = 100_000, wait_for_params: bool = False):
        self.rospy = rospy = require_rospy()
        from geometry_msgs.msg import PoseStamped, Twist
        from nav_msgs.msg import Odometry, Path
        from sensor_msgs.msg import LaserScan

        self.world, self.seed, self.cfg = world, seed, config or EpisodeConfig()
        self.topics = t = topics or SimTopics()
        self.speed, self.kill_scan_at, self.loop = float(speed), kill_scan_at, loop
        self.wait_for_params = wait_for_params
        # the servers' threads wait for the GIL while a tick runs compiled code: switch threads more often than
        # CPython's default 5 ms so that an update is received promptly (move_base's C++ threads do not wait)
        sys.setswitchinterval(0.0005)
        self.lock = threading.Lock()
        self.pending_lock = threading.Lock()
        self.pending: dict[str, dict] = {}
        self.first_update = threading.Event()
        self.sim = Simulation(world, seed, self.cfg, SERVED_SPACE)
        self.episodes: list[dict] = []
        self.updates: deque = deque(maxlen=update_log)  # (wall, sim t, server, {name: value}) per change
        self.n_updates: dict[str, int] = {PLANNER_NS: 0, LOCAL_NS: 0, GLOBAL_NS: 0}
        self.unmodelled_said: set[str] = set()
        self.scan_killed_wall: float | None = None
        self.msgs = {"LaserScan": LaserScan, "Odometry": Odometry, "Path": Path, "PoseStamped": PoseStamped,
                     "Twist": Twist}
        self.pub_scan = rospy.Publisher(t.scan, LaserScan, queue_size=1)
        self.pub_odom = rospy.Publisher(t.odom, Odometry, queue_size=1)
        self.pub_plan = rospy.Publisher(t.plan, Path, queue_size=1, latch=True)
        self.pub_goal = rospy.Publisher(t.goal, PoseStamped, queue_size=1, latch=True)
        self.pub_cmd = rospy.Publisher(t.cmd_vel, Twist, queue_size=1)
        self.sub_goal = rospy.Subscriber(t.goal_in, PoseStamped, self._on_goal, queue_size=1)
        self._start_servers()
        self.last_plan_id: int | None = None

    # ---------------------------------------------------------------------------------- dynamic_reconfigure
    def _start_servers(self) -> None:
        from dynamic_reconfigure.server import Server

        rospy, mb = self.rospy, self.topics.move_base.rstrip("/")
        tp = TrajectoryPlannerConfig()
        init = {f.name: getattr(tp, f.name) for f in fields(tp)}
        init.update({(p.ros_name or p.name): v for p, v in zip(SERVED_SPACE.params, SERVED_SPACE.default)
                     if p.component == "planner"})
        init.update(min_vel_theta=-init["max_vel_theta"], dwa=True, holonomic_robot=False)
        cast = {"int": int, "double": float, "bool": bool, "str": str}
        planner_types = {p.name: cast[p.type] for p in BASE_LOCAL_PLANNER}
        for k, v in init.items():
            if k in planner_types:
                rospy.set_param(f"{mb}/{PLANNER_NS}/{k}", planner_types[k](v))
        cm = self.sim.nav.local.cfg
        for ns in (LOCAL_NS, GLOBAL_NS):
            rospy.set_param(f"{mb}/{ns}/inflation_radius", float(cm.inflation_radius))
            rospy.set_param(f"{mb}/{ns}/cost_scaling_factor", float(cm.cost_scaling_factor))
        self.configs: dict[str, dict] = {}
        self.servers = {
            PLANNER_NS: Server(config_type(BASE_LOCAL_PLANNER), self._cb(PLANNER_NS), f"{mb}/{PLANNER_NS}"),
            LOCAL_NS: Server(config_type(INFLATION_PLUGIN), self._cb(LOCAL_NS), f"{mb}/{LOCAL_NS}"),
            GLOBAL_NS: Server(config_type(INFLATION_PLUGIN), self._cb(GLOBAL_NS), f"{mb}/{GLOBAL_NS}"),
        }

    def _cb(self, ns: str):
        modelled = {"planner": {(p.ros_name or p.name) for p in SERVED_SPACE.params if p.component == "planner"},
                    "inflation": set(ROUTES["inflation"])}["planner" if ns == PLANNER_NS
                                                                             else "inflation"]
        modelled = modelled | ({"min_vel_theta"} if ns == PLANNER_NS else set())  # the stack uses -max_vel_theta

        def callback(config, level):
            values = {k: v for k, v in config.items() if k != "groups"}
            prev = self.configs.get(ns)
            self.configs[ns] = values
            if prev is None:  # the server's first call, with its initial values
                return config
            changed = {k: v for k, v in values.items() if prev.get(k) != v}
            with self.pending_lock:  # applied by the loop at the start of the next tick, as move_base does
                self.pending[ns] = values
                self.n_updates[ns] += 1
                self.updates.append((time.time(), self.sim.t, ns, changed))
                self.first_update.set()
            for k in sorted(set(changed) - modelled - self.unmodelled_said):
                self.unmodelled_said.add(k)
                self.rospy.logwarn(f"appl sim: {ns}/{k} is served but not modelled by the simulator; "
                                   "the change is stored and has no effect")
            return config

        return callback

    def _apply(self, ns: str, values: dict) -> None:
        sim = self.sim
        if ns == GLOBAL_NS:
            lo, hi = (0.0, 50.0), (0.0, 100.0)
            sim.nav.global_.set_inflation(inflation_radius=float(np.clip(values["inflation_radius"], *lo)),
                                          cost_scaling_factor=float(np.clip(values["cost_scaling_factor"], *hi)))
            return
        theta = sim.theta.copy()
        for i, p in enumerate(SERVED_SPACE.params):
            if (p.component == "planner") == (ns == PLANNER_NS):
                theta[i] = values[p.ros_name or p.name]
        sim.set_params(theta)

    # ---------------------------------------------------------------------------------- goals
    def _on_goal(self, msg) -> None:
        g = (float(msg.pose.position.x), float(msg.pose.position.y))
        with self.lock:
            self.sim.world = replace(self.sim.world, goal=g)
            self.sim.nav.goal = g
            self.sim.nav.reset()
            self.last_plan_id = None
        self._publish_goal()
        self.rospy.loginfo(f"appl sim: new goal ({g[0]:.2f}, {g[1]:.2f})")

    def _publish_goal(self) -> None:
        m = self.msgs["PoseStamped"]()
        m.header.stamp, m.header.frame_id = self.rospy.Time.now(), "odom"
        m.pose.position.x, m.pose.position.y = self.sim.world.goal
        m.pose.orientation.w = 1.0
        self.pub_goal.publish(m)

    # ---------------------------------------------------------------------------------- publishing
    def _publish(self) -> None:
        rospy, sim, lc = self.rospy, self.sim, self.cfg.laser
        (ox, oy, oyaw), (ov, ow) = sim.odometry()
        now = rospy.Time.now()
        odom = self.msgs["Odometry"]()
        odom.header.stamp, odom.header.frame_id, odom.child_frame_id = now, "odom", "base_link"
        odom.pose.pose.position.x, odom.pose.pose.position.y = ox, oy
        odom.pose.pose.orientation = _quat(oyaw)
        odom.twist.twist.linear.x, odom.twist.twist.angular.z = ov, ow
        self.pub_odom.publish(odom)
        plan = sim.nav.plan
        if plan is not None and id(plan) != self.last_plan_id:
            self.last_plan_id = id(plan)
            pm = self.msgs["Path"]()
            pm.header.stamp, pm.header.frame_id = now, "odom"
            for x, y in plan:
                ps = self.msgs["PoseStamped"]()
                ps.header = pm.header
                ps.pose.position.x, ps.pose.position.y, ps.pose.orientation.w = float(x), float(y), 1.0
                pm.poses.append(ps)
            self.pub_plan.publish(pm)
        # the scan last, stamped as it goes out (a laser driver publishes right after acquisition), so that a
        # decision triggered by it finds this tick's odometry and plan already sent
        now = rospy.Time.now()
        if self.pub_scan is not None:
            if self.kill_scan_at is not None and sim.t >= self.kill_scan_at:
                self.pub_scan.unregister()
                self.pub_scan = None
                self.scan_killed_wall = time.time()
                rospy.logwarn(f"appl sim: scan publisher {self.topics.scan} killed at t = {sim.t:.2f} s "
                              "(--kill-scan-at)")
            else:
                scan = self.msgs["LaserScan"]()
                scan.header.stamp, scan.header.frame_id = now, "front_laser"
                scan.angle_min, scan.angle_max, scan.angle_increment = lc.angle_min, lc.angle_max, lc.angle_increment
                scan.time_increment, scan.scan_time = 0.0, 1.0 / self.cfg.nav.controller_frequency
                scan.range_min, scan.range_max = lc.range_min, lc.range_max
                scan.ranges = sim.sense().astype(np.float32).tolist()
                self.pub_scan.publish(scan)
        tw = self.msgs["Twist"]()
        tw.linear.x, tw.angular.z = sim.cmd
        self.pub_cmd.publish(tw)

    # ---------------------------------------------------------------------------------- the loop
    def run(self) -> list[dict]:
        """Tick in (scaled) real time until the episode ends (or, with loop, until ROS shuts down)."""
        rospy = self.rospy
        self._publish_goal()
        dt = self.sim.ctrl_dt / self.speed
        if self.wait_for_params:  # stand still, publishing, until a client sets parameters
            while not rospy.is_shutdown() and not self.first_update.is_set():
                with self.lock:
                    self.sim.sense()
                    self._publish()
                    self.sim.scan = None
                time.sleep(dt)
        while not rospy.is_shutdown():
            t_wall0, tick0, lag = time.perf_counter(), self.sim.tick_index, 0.0
            while not rospy.is_shutdown():
                with self.pending_lock:
                    pending, self.pending = self.pending, {}
                with self.lock:
                    for ns, values in pending.items():
                        self._apply(ns, values)
                    self.sim.sense()
                    self._publish()
                    done = self.sim.tick()
                if done:
                    break
                target = t_wall0 + (self.sim.tick_index - tick0) * dt
                wait = target - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                else:
                    lag = max(lag, -wait)
            if rospy.is_shutdown() and not self.sim.done:
                break
            r = self.sim.result().summary()
            r.update(max_lag_s=round(lag, 4))
            self.episodes.append(r)
            rospy.loginfo(f"appl sim: {r['world']} {r['outcome']} in {r['time']:.2f} s")
            if not self.loop:
                break
            with self.lock:
                self.seed += 1
                self.sim = Simulation(self.world, self.seed, self.cfg, SERVED_SPACE)
                for ns in (PLANNER_NS, LOCAL_NS):  # keep the parameters in force across episodes
                    if ns in self.configs:
                        self._apply(ns, self.configs[ns])
                self.last_plan_id = None
            self._publish_goal()
        return self.episodes

    def report(self) -> dict:
        return {"episodes": self.episodes, "n_updates": self.n_updates,
                "updates": [{"wall": w, "t": t, "server": ns, "changed": ch} for w, t, ns, ch in self.updates],
                "scan_killed_wall": self.scan_killed_wall, "speed": self.speed}
