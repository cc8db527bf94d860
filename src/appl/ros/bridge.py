"""What the ROS node does, without ROS: messages -> arrays, the decision loop, parameters -> dynamic_reconfigure.

The node (`appl.ros.node`) and the offline replay (`appl.ros.replay`) both feed a `ParamStream`: the latest scan,
odometry, global plan and goal go in; every `period` seconds (on the first scan after the period elapsed) it
builds the meta-observation with `appl.policies.observation.meta_observation` (the function the simulator uses),
asks the policy, clips the answer into Theta (`ParamSpace.validate(..., "clip")`), limits its rate and step, and
returns the parameter set to send. When the scan or the odometry is older than `stale_timeout`, no goal is known,
or the policy raises, it returns the Jackal defaults instead and says why. Message conversions read attributes
only, so they take rospy messages and rosbags messages alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from appl.errors import ApplError
from appl.nav.params import ROS_NAMESPACES, ParamSpace, jackal_default
from appl.policies.base import ParameterPolicy
from appl.policies.observation import meta_observation
from appl.robot.laser import LaserConfig


class RosError(ApplError):
    """The ROS side cannot be used as asked (no rospy, no server, a policy that does not fit). One line."""


# ------------------------------------------------------------------------------------------------ messages
def scan_ranges(msg, laser: LaserConfig) -> np.ndarray:
    """A sensor_msgs/LaserScan as the laser model's ranges (float64, inf = no return). Readings outside
    [range_min, range_max] or NaN are no return (the LaserScan convention); a scan with another beam count or
    field of view is mapped onto the model's beams by nearest angle."""
    r = np.asarray(msg.ranges, dtype=np.float64)
    bad = ~np.isfinite(r) | (r < msg.range_min) | (r > msg.range_max)
    if bad.any():
        r = r.copy()
        r[bad] = np.inf
    same = (len(r) == laser.beams and abs(msg.angle_min - laser.angle_min) < 1e-4
            and abs(msg.angle_increment - laser.angle_increment) < 1e-6)
    if same:
        return r
    from appl.datasets.rosbag_import import resample_scan

    return resample_scan(r, msg.angle_min, msg.angle_increment, laser)


def yaw_of(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def odometry(msg) -> tuple[np.ndarray, np.ndarray]:
    """A nav_msgs/Odometry as (x, y, yaw) and (v, w)."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    tw = msg.twist.twist
    return np.array([p.x, p.y, yaw_of(q)]), np.array([tw.linear.x, tw.angular.z])


def path_points(msg) -> np.ndarray | None:
    """A nav_msgs/Path as (m, 2) points; None when empty."""
    if not msg.poses:
        return None
    return np.array([(ps.pose.position.x, ps.pose.position.y) for ps in msg.poses], dtype=np.float64)


def goal_point(msg) -> np.ndarray:
    """A geometry_msgs/PoseStamped goal as (x, y)."""
    return np.array([msg.pose.position.x, msg.pose.position.y], dtype=np.float64)


def stamp_seconds(header) -> float:
    s = header.stamp
    sec = getattr(s, "secs", None)
    if sec is None:  # rosbags: sec / nanosec
        return float(s.sec) + 1e-9 * float(s.nanosec)
    return float(sec) + 1e-9 * float(s.nsecs)


# ------------------------------------------------------------------------------------------------ parameters
def ros_changes(space: ParamSpace, theta: np.ndarray) -> dict[str, dict[str, float | int]]:
    """theta as dynamic_reconfigure updates: server namespace (relative to move_base) -> {ROS name: value}.
    Integer parameters are ints (dynamic_reconfigure would truncate a float); max_vel_theta also sets
    min_vel_theta = -max_vel_theta, as APPL does."""
    return space.ros_groups(space.validate(theta, "clip"))


def jackal_defaults(space: ParamSpace) -> np.ndarray:
    """The Jackal's shipped value of every parameter of `space` (clipped into it, for a space that excludes one)."""
    return space.validate([jackal_default(p.name, p.component) for p in space.params], "clip")


def check_fits_servers(space: ParamSpace, descriptions: dict[str, list[dict]]) -> None:
    """Refuse a Theta that move_base's servers cannot take: every parameter must be served, with its bounds
    inside the server's. descriptions: server namespace -> dynamic_reconfigure parameter descriptions."""
    for p in space.params:
        name = p.ros_name or p.name
        for ns in ROS_NAMESPACES[p.component]:
            served = {d["name"]: d for d in descriptions.get(ns, [])}
            if name not in served:
                raise RosError(f"policy parameter {p.name!r} ({name}) is not served by {ns}; the policy was made for "
                               f"another planner; use a policy whose Theta move_base serves")
            d = served[name]
            lo, hi = d.get("min", ""), d.get("max", "")
            if (lo != "" and p.low < lo) or (hi != "" and p.high > hi):
                raise RosError(f"policy parameter {p.name!r} has bounds [{p.low:g}, {p.high:g}] outside what {ns} "
                               f"accepts [{lo:g}, {hi:g}]; the policy's Theta does not fit this robot, learn it in a "
                               f"space inside the server's ranges")


# ------------------------------------------------------------------------------------------------ the loop
@dataclass
class StreamConfig:
    """The node's decision rule.

    period: seconds between parameter decisions (the policy period of training).
    stale_timeout: a scan or odometry older than this (s) makes the node fall back to the Jackal defaults.
    min_interval: no two parameter pushes closer than this (s), fallbacks excepted (rate limit).
    max_step: largest change of a parameter per decision, as a fraction of its range (1 = unlimited).
    local_goal_lookahead: metres along the plan of the local goal the policy sees (the policy file's value wins).
    """

    period: float = 1.0
    stale_timeout: float = 0.5
    min_interval: float = 0.2
    max_step: float = 1.0
    local_goal_lookahead: float = 1.0


@dataclass
class Decision:
    theta: np.ndarray
    source: str  # "policy" | "fallback"
    reason: str  # why a fallback; "" for the policy
    t: float
    scan_stamp: float | None
    transition: str | None = None  # a line for /rosout when the mode changes


class ParamStream:
    """The node's decision loop over timestamped inputs (seconds on one clock)."""

    def __init__(self, policy: ParameterPolicy, config: StreamConfig | None = None,
                 laser: LaserConfig | None = None):
        self.policy = policy
        self.space = policy.space
        self.cfg = config or StreamConfig()
        self.lookahead = float(getattr(policy, "local_goal_lookahead", self.cfg.local_goal_lookahead))
        self.laser = laser or LaserConfig()
        self.fallback_theta = jackal_defaults(self.space)
        self.theta = self.fallback_theta.copy()  # what we last sent (the parameters in force)
        self.mode = "start"
        self.reason = "no input yet"
        self.scan: np.ndarray | None = None
        self.scan_t = -math.inf
        self.scan_stamp: float | None = None
        self.pose: np.ndarray | None = None
        self.vel = np.zeros(2)
        self.odom_t = -math.inf
        self.plan: np.ndarray | None = None
        self.goal: np.ndarray | None = None
        self.t0: float | None = None
        self.next_decision = -math.inf
        self.last_push = -math.inf
        self.n_decisions = 0
        self.n_fallbacks = 0

    # inputs -----------------------------------------------------------------------------------------
    def on_scan(self, t: float, ranges: np.ndarray, stamp: float | None = None) -> None:
        self.scan, self.scan_t, self.scan_stamp = ranges, t, stamp

    def on_odom(self, t: float, pose: np.ndarray, vel: np.ndarray) -> None:
        self.pose, self.vel, self.odom_t = pose, vel, t

    def on_plan(self, plan: np.ndarray | None) -> None:
        self.plan = plan

    def on_goal(self, goal: np.ndarray) -> None:
        if self.goal is None or not np.allclose(goal, self.goal):
            self.policy.reset()  # a new navigation task (the mode filter of a library starts afresh)
            self.next_decision = -math.inf
        self.goal = goal

    # decisions --------------------------------------------------------------------------------------
    def stale(self, now: float) -> str | None:
        """Why the policy cannot run now, or None."""
        to = self.cfg.stale_timeout
        if self.scan is None:
            return "no scan received yet"
        if now - self.scan_t > to:
            return f"scan stale ({now - self.scan_t:.2f} s > {to:g} s)"
        if self.pose is None:
            return "no odometry received yet"
        if now - self.odom_t > to:
            return f"odometry stale ({now - self.odom_t:.2f} s > {to:g} s)"
        if self.goal is None:
            return "no goal received yet"
        return None

    def _fallback(self, now: float, reason: str) -> Decision | None:
        if self.mode == "fallback" and self.reason.split(" (")[0] == reason.split(" (")[0]:
            return None
        first = self.mode != "fallback"
        self.mode, self.reason = "fallback", reason
        self.n_fallbacks += first
        self.theta = self.fallback_theta.copy()
        self.last_push = now
        return Decision(self.theta.copy(), "fallback", reason, now, self.scan_stamp,
                        f"fallback to the Jackal defaults: {reason}")

    def step(self, now: float, trigger: str = "scan") -> Decision | None:
        """What to send now, if anything. trigger "scan" (a scan just arrived) may run the policy; "watchdog"
        (a timer) only detects stale inputs."""
        why = self.stale(now)
        if why is not None:
            return self._fallback(now, why)
        if trigger != "scan" or now + 1e-9 < self.next_decision or now - self.last_push < self.cfg.min_interval:
            return None
        if self.t0 is None:
            self.t0 = now
        obs = meta_observation(now - self.t0, self.scan, self.laser.angles, self.pose, self.vel, self.goal,
                               self.plan, self.theta, self.lookahead)
        late = now - self.next_decision  # a fixed schedule (no drift), restarted after a missed slot
        self.next_decision = (self.next_decision if late < 0.5 * self.cfg.period else now) + self.cfg.period
        try:
            theta = self.space.validate(self.policy(obs), "clip")
        except Exception as exc:  # whatever the policy does wrong, the robot gets safe parameters
            return self._fallback(now, f"policy raised {type(exc).__name__}: {exc}")
        if self.cfg.max_step < 1.0:
            step = self.cfg.max_step * (self.space.high - self.space.low)
            theta = self.space.validate(np.clip(theta, self.theta - step, self.theta + step), "clip")
        transition = None
        if self.mode != "policy":
            why = "inputs fresh" if self.mode == "start" else "recovered from: " + self.reason
            transition = f"policy in control ({why})"
        self.mode, self.reason = "policy", ""
        self.theta = theta
        self.last_push = now
        self.n_decisions += 1
        return Decision(theta.copy(), "policy", "", now, self.scan_stamp, transition)
