"""`appl ros replay BAG --policy FILE`: the parameter stream a policy would have set along a recorded bag.

Offline, with the rosbags library (no ROS install). The bag's messages drive the node's own decision loop
(`appl.ros.bridge.ParamStream`) on the bag's clock: scans, odometry, the global plan and the goal in, a decision
on the first scan after each period, the watchdog every 0.1 s (a gap in the recording longer than the stale
timeout gives the fallback, as it would on the robot). Since nothing acts on the parameters, theta_{t-1} is what
the policy itself set. Written: params.csv (one line per push), params.png (each parameter over time, fallbacks
shaded) and replay.json (how it was made).
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from appl.meta import run_record, write_bytes_atomic, write_json_atomic, write_text_atomic
from appl.ros.bridge import (
    ParamStream,
    RosError,
    StreamConfig,
    goal_point,
    odometry,
    path_points,
    scan_ranges,
    stamp_seconds,
)

SCAN = "sensor_msgs/msg/LaserScan"
ODOM = "nav_msgs/msg/Odometry"
PATH = "nav_msgs/msg/Path"
POSE = "geometry_msgs/msg/PoseStamped"


def _pick(conns, msgtype: str, topic: str | None, what: str, bag, required: bool = True):
    cands = [c for c in conns if c.msgtype == msgtype and (topic is None or c.topic == topic)]
    if topic is None and len(cands) > 1:
        prefer = {"scan": "/front/scan", "odometry": "/odometry/filtered", "plan": "/move_base/NavfnROS/plan",
                  "goal": "/move_base/current_goal"}[what]
        named = [c for c in cands if c.topic == prefer]
        if not named:
            raise RosError(f"{bag}: several {what} topics ({', '.join(sorted({c.topic for c in cands}))}); name one "
                           f"with --{ {'odometry': 'odom'}.get(what, what)}")
        cands = named
    if not cands:
        if not required:
            return None
        have = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in conns})) or "none"
        raise RosError(f"{bag}: no {what} topic ({topic or msgtype}); the bag has: {have}")
    return cands[0]


def replay_bag(bag: str | Path, policy_path: str, space, config: StreamConfig, out: str | Path,
               scan_topic: str | None = None, odom_topic: str | None = None, plan_topic: str | None = None,
               goal_topic: str | None = None, goal: tuple[float, float] | None = None) -> dict:
    """Replay `bag` through the node's decision loop with the policy of `policy_path`; write the stream to `out`."""
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise RosError("replaying a bag needs the rosbags library: pip install 'appl[ros]'") from None
    from appl.ros.node import load_node_policy

    bag = Path(bag)
    if not bag.exists():
        raise RosError(f"{bag}: no such bag")
    policy = load_node_policy(policy_path, space)  # a bad policy file fails before the bag is read
    try:
        reader = AnyReader([bag])
        reader.open()
    except Exception as exc:
        raise RosError(f"{bag}: not a readable ROS bag ({exc})") from None
    stream = ParamStream(policy, config)
    rows: list[list] = []
    try:
        conns = reader.connections
        c_scan = _pick(conns, SCAN, scan_topic, "scan", bag)
        c_odom = _pick(conns, ODOM, odom_topic, "odometry", bag)
        c_plan = _pick(conns, PATH, plan_topic, "plan", bag, required=plan_topic is not None)
        c_goal = _pick(conns, POSE, goal_topic, "goal", bag, required=goal_topic is not None)
        if c_goal is None and goal is None:  # the robot's final position stands for the goal
            last = None
            for con, _, raw in reader.messages(connections=[c_odom]):
                last = reader.deserialize(raw, con.msgtype)
            if last is None:
                raise RosError(f"{bag}: the odometry topic {c_odom.topic} holds no messages")
            goal = tuple(odometry(last)[0][:2])
        if goal is not None:
            stream.on_goal(np.array(goal, dtype=np.float64))
        used = [c for c in (c_scan, c_odom, c_plan, c_goal) if c is not None]
        t_first = next_watch = None
        for con, stamp, raw in reader.messages(connections=used):
            t = stamp * 1e-9
            if t_first is None:
                t_first, next_watch = t, t
            while next_watch <= t:  # the node's watchdog timer on the bag's clock
                _row(rows, stream.step(next_watch, "watchdog"), t_first, policy.space)
                next_watch += 0.1
            msg = reader.deserialize(raw, con.msgtype)
            if con is c_scan:
                stream.on_scan(t, scan_ranges(msg, stream.laser), stamp_seconds(msg.header))
                _row(rows, stream.step(t, "scan"), t_first, policy.space)
            elif con is c_odom:
                stream.on_odom(t, *odometry(msg))
            elif con is c_plan:
                stream.on_plan(path_points(msg))
            else:
                stream.on_goal(goal_point(msg))
    finally:
        reader.close()
    if t_first is None or not rows:
        raise RosError(f"{bag}: no scan/odometry messages to replay")
    out = Path(out)
    names = list(policy.space.names)
    lines = [",".join(["t", "source", "reason", *names])]
    lines += [",".join([f"{r[0]:.3f}", r[1], '"' + r[2].replace('"', "'") + '"', *(f"{v:g}" for v in r[3])])
              for r in rows]
    csv_path = write_text_atomic(out / "params.csv", "\n".join(lines) + "\n")
    png = _figure(out / "params.png", rows, names, str(bag))
    duration = max(r[0] for r in rows)
    write_json_atomic(out / "replay.json", {"bag": str(bag), "policy": str(policy_path),
                                            "topics": [c.topic for c in used], "goal": goal, "decisions": len(rows),
                                            **run_record(config, {})})
    return {"n": len(rows), "n_fallback": sum(r[1] == "fallback" for r in rows), "duration": duration,
            "csv": csv_path, "png": png, "rows": rows}


def _row(rows: list, d, t0: float, space) -> None:
    if d is not None:
        rows.append([d.t - t0, d.source, d.reason, d.theta.copy()])


def _figure(path: Path, rows: list, names: list[str], title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r[0] for r in rows])
    th = np.array([r[3] for r in rows])
    fb = np.array([r[1] == "fallback" for r in rows])
    n = len(names)
    cols = 2 if n > 1 else 1
    fig, axes = plt.subplots(math.ceil(n / cols), cols, figsize=(10, 1.8 * math.ceil(n / cols)), sharex=True,
                             squeeze=False)
    t_end = t[-1] + 1.0
    for i, name in enumerate(names):
        ax = axes[i // cols][i % cols]
        ax.step(np.append(t, t_end), np.append(th[:, i], th[-1, i]), where="post", lw=1.2)
        for k in np.flatnonzero(fb):  # shade the time the defaults were in force
            ax.axvspan(t[k], t[k + 1] if k + 1 < len(t) else t_end, color="tab:red", alpha=0.15, lw=0)
        ax.set_ylabel(name, fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("bag time (s)")
    fig.suptitle(f"parameters along {Path(title).name} (red: fallback to the Jackal defaults)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return write_bytes_atomic(path, buf.getvalue())
