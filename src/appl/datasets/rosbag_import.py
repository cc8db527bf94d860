"""Import a real robot's ROS bag (ROS 1 .bag or a ROS 2 bag folder) as an interaction segment, with the rosbags
library: no ROS install needed.

Topics (found by type when not named): a sensor_msgs/LaserScan (the scan), a geometry_msgs/Twist or TwistStamped
(the driver's cmd_vel, e.g. /bluetooth_teleop/cmd_vel), a nav_msgs/Odometry (pose and velocity, e.g.
/odometry/filtered). The streams are resampled at the controller rate over the time they overlap: at each
tick the latest scan and odometry, and the latest command if it is at most 0.25 s old (else 0, the authors'
rule). Scans with another beam count or field of view are mapped to the 720-beam 270-degree laser by nearest
angle (beams outside the field become "no return"). The goal is given, or the last odometry position.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from appl.datasets.interaction import DatasetError, Segment, SegmentRecorder
from appl.robot.laser import LaserConfig

SCAN_TYPES = ("sensor_msgs/msg/LaserScan",)
CMD_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
ODOM_TYPES = ("nav_msgs/msg/Odometry",)


def _pick(connections, types, name, wanted, path) -> object:
    cands = [c for c in connections if c.msgtype in types and (wanted is None or c.topic == wanted)]
    if not cands:
        have = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in connections})) or "none"
        what = f"topic {wanted!r}" if wanted else f"{' or '.join(types)} topic"
        raise DatasetError(f"{path}: the bag has no {what} for the {name}; its topics: {have}. "
                           f"Name the right one with the {name} topic option")
    if len(cands) > 1 and wanted is None:
        raise DatasetError(f"{path}: several {name} topics ({', '.join(c.topic for c in cands)}); name one")
    return cands[0]


def resample_scan(ranges: np.ndarray, angle_min: float, angle_inc: float, laser: LaserConfig) -> np.ndarray:
    """Map a scan onto the laser model's beams by nearest angle."""
    ranges = np.asarray(ranges, dtype=np.float64)
    out = np.full(laser.beams, np.inf)
    k = np.rint((laser.angles - angle_min) / angle_inc).astype(np.int64)
    ok = (k >= 0) & (k < len(ranges))
    out[ok] = ranges[k[ok]]
    out[~np.isfinite(out) | (out <= 0)] = np.inf
    return out


def segment_from_rosbag(path: str | Path, kind: str = "demonstration", scan_topic: str | None = None,
                        cmd_topic: str | None = None, odom_topic: str | None = None,
                        goal: tuple[float, float] | None = None, rate: float = 20.0, stale: float = 0.25,
                        laser: LaserConfig | None = None, meta: dict | None = None) -> Segment:
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise DatasetError("reading ROS bags needs the rosbags library: pip install rosbags") from None
    laser = laser or LaserConfig()
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such bag")
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as exc:  # rosbags raises its own errors for truncated or foreign files
        raise DatasetError(f"{path}: not a readable ROS bag ({exc})") from None
    try:
        conns = reader.connections
        c_scan = _pick(conns, SCAN_TYPES, "scan", scan_topic, path)
        c_cmd = _pick(conns, CMD_TYPES, "cmd_vel", cmd_topic, path)
        c_odom = _pick(conns, ODOM_TYPES, "odometry", odom_topic, path)
        scans, cmds, odoms = [], [], []
        for con, stamp, raw in reader.messages(connections=[c_scan, c_cmd, c_odom]):
            msg = reader.deserialize(raw, con.msgtype)
            t = stamp * 1e-9
            if con is c_scan:
                scans.append((t, resample_scan(msg.ranges, msg.angle_min, msg.angle_increment, laser)))
            elif con is c_cmd:
                tw = msg.twist if hasattr(msg, "twist") else msg
                cmds.append((t, tw.linear.x, tw.angular.z))
            else:
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
                odoms.append((t, p.x, p.y, yaw, msg.twist.twist.linear.x, msg.twist.twist.angular.z))
    finally:
        reader.close()
    if not scans or not odoms:
        raise DatasetError(f"{path}: the scan or odometry topic holds no messages")
    st = np.array([s[0] for s in scans])
    od = np.array(odoms)
    cm = np.array(cmds) if cmds else np.zeros((0, 3))
    t0, t1 = max(st[0], od[0, 0]), min(st[-1], od[-1, 0])
    if t1 <= t0:
        raise DatasetError(f"{path}: the scan and odometry streams do not overlap in time")
    g = goal if goal is not None else (float(od[-1, 1]), float(od[-1, 2]))
    rec = SegmentRecorder(kind, {"source": str(path), "topics": [c_scan.topic, c_cmd.topic, c_odom.topic],
                                 **(meta or {})})
    for t in np.arange(t0, t1, 1.0 / rate):
        i = int(np.searchsorted(st, t, side="right")) - 1
        j = int(np.searchsorted(od[:, 0], t, side="right")) - 1
        k = int(np.searchsorted(cm[:, 0], t, side="right")) - 1 if len(cm) else -1
        cmd = (cm[k, 1], cm[k, 2]) if k >= 0 and t - cm[k, 0] <= stale else (0.0, 0.0)
        rec.add(t - t0, scans[i][1], od[j, 1:4], od[j, 4:6], cmd, g)
    return rec.segment()
