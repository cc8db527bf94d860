"""The meta-observation a parameter policy sees, built the same way in the simulator and on a robot.

`meta_observation` turns raw inputs (a laser scan, odometry, the global plan, the goal and the parameters in
force) into a `MetaObservation`; the simulation loop and the ROS node both call it, so a policy gets identical
input on identical data. `encode_observation` is the meta-state vector s_t = (x_t, theta_{t-1}) of APPLR (seed
Sec. 3 and 7): the scan capped at `scan_cap` metres and divided by it (no return = 1), the local-goal angle / pi,
and theta_{t-1} normalised to [-1, 1].
"""

from __future__ import annotations

import math

import numpy as np

from appl.nav.params import ParamSpace
from appl.policies.base import MetaObservation


def _plan_from_closest(plan: np.ndarray, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    """The plan from its point closest to (x, y), and the arc length along it from that point."""
    i0 = int(np.argmin(np.hypot(plan[:, 0] - x, plan[:, 1] - y)))
    pts = plan[i0:]
    return pts, np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(pts[:, 0]), np.diff(pts[:, 1])))])


def local_goal_angle(plan: np.ndarray | None, pose: np.ndarray, goal: tuple[float, float], lookahead: float) -> float:
    """Angle, in the robot frame, of the point `lookahead` metres ahead along the global plan (the goal if no plan)."""
    x, y, yaw = pose
    target = goal
    if plan is not None and len(plan) > 1:
        pts, acc = _plan_from_closest(plan, x, y)
        k = min(int(np.searchsorted(acc, lookahead)), len(pts) - 1)
        target = (pts[k, 0], pts[k, 1])
    a = math.atan2(target[1] - y, target[0] - x) - yaw
    return math.atan2(math.sin(a), math.cos(a))


def plan_ahead(plan: np.ndarray | None, pose: np.ndarray, n: int = 10, spacing: float = 0.2) -> np.ndarray | None:
    """The global plan from its point closest to the robot, resampled every `spacing` m (the first point one
    spacing ahead), in the robot frame: (<= n, 2). None without a plan."""
    if plan is None or len(plan) < 2:
        return None
    x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
    pts, acc = _plan_from_closest(plan, x, y)
    s = spacing * np.arange(1, n + 1)
    s = s[s <= acc[-1]]
    if len(s) == 0:
        return None
    px, py = np.interp(s, acc, pts[:, 0]) - x, np.interp(s, acc, pts[:, 1]) - y
    c, sn = math.cos(yaw), math.sin(yaw)
    return np.stack([c * px + sn * py, -sn * px + c * py], axis=1)


def meta_observation(t: float, scan: np.ndarray, scan_angles: np.ndarray, pose: np.ndarray, velocity: np.ndarray,
                     goal: tuple[float, float] | np.ndarray, plan: np.ndarray | None, prev_theta: np.ndarray,
                     local_goal_lookahead: float = 1.0) -> MetaObservation:
    """The policy's input at a decision point, from raw sensor data.

    t: seconds since the start. scan: laser ranges (inf = no return). scan_angles: the beams' angles (rad).
    pose: odometry (x, y, yaw). velocity: odometry (v, w). goal: (x, y). plan: the global plan (m, 2) in the
    odometry frame, or None. prev_theta: the parameters in force. local_goal_lookahead: metres along the plan of
    the local goal whose angle the policy sees.
    """
    pose = np.asarray(pose, dtype=np.float64).reshape(3)
    goal_xy = (float(goal[0]), float(goal[1]))
    plan = None if plan is None else np.asarray(plan, dtype=np.float64).reshape(-1, 2)
    return MetaObservation(float(t), np.asarray(scan), np.asarray(scan_angles), pose,
                           np.asarray(velocity, dtype=np.float64).reshape(2), np.array(goal_xy),
                           local_goal_angle(plan, pose, goal_xy, local_goal_lookahead),
                           np.asarray(prev_theta, dtype=np.float64).copy(), plan_ahead(plan, pose))


def encode_observation(obs: MetaObservation, space: ParamSpace, scan_cap: float) -> np.ndarray:
    """The meta-state vector s_t = (x_t, theta_{t-1}) shared by the meta-environment and deployed neural policies."""
    scan = np.minimum(np.nan_to_num(obs.scan, nan=scan_cap, posinf=scan_cap), scan_cap) / scan_cap
    theta = np.clip(space.normalize(obs.prev_theta), -1.0, 1.0)
    return np.concatenate([np.clip(scan, 0.0, 1.0), [obs.local_goal_angle / np.pi], theta]).astype(np.float32)
