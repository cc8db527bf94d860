"""`appl ros run --policy FILE`: a rospy node that sets move_base's parameters live (seed Alg. 1 on a robot).

It subscribes to the Jackal's laser scan, odometry, move_base's global plan and current goal (names remappable),
and on the first scan after each policy period feeds a `ParamStream` (appl.ros.bridge): the same meta-observation
as the simulator, the policy, the clip into Theta, the rate limit. The result goes to move_base through
dynamic_reconfigure clients: TrajectoryPlannerROS for the planner parameters and both costmaps' inflater_layer
for inflation_radius. A watchdog timer falls back to the Jackal defaults when the scan or the odometry goes
stale (or the policy raises) and says so on /rosout; every push is a line of the parameter log (CSV).

At start, before anything moves, the policy file is loaded (a file made for another Theta than `--space` is a
one-line error) and its Theta is checked against the servers' own parameter descriptions (a parameter they do
not serve, or bounds beyond theirs, is a one-line error).
"""

from __future__ import annotations

import csv
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from appl.nav.params import ParamSpace
from appl.robot.laser import LaserConfig
from appl.ros import require_rospy
from appl.ros.bridge import (
    Decision,
    ParamStream,
    RosError,
    StreamConfig,
    check_fits_servers,
    goal_point,
    odometry,
    path_points,
    ros_changes,
    scan_ranges,
    stamp_seconds,
)


@dataclass
class Topics:
    """The Jackal's topic names (every one remappable from the command line)."""

    scan: str = "/front/scan"
    odom: str = "/odometry/filtered"
    plan: str = "/move_base/NavfnROS/plan"
    goal: str = "/move_base/current_goal"
    move_base: str = "/move_base"  # the namespace of TrajectoryPlannerROS and the costmaps


def load_node_policy(path: str, space: ParamSpace | None):
    """The policy of a node: a parameter file (YAML/JSON: a fixed policy, in `space` or the APPL space) or any
    policy file kind (appl.policies.files.FILE_KINDS); `space` (if given) must be the file's Theta."""
    from appl.nav.params import APPL_SPACE, load_param_file
    from appl.policies.base import FixedPolicy
    from appl.policies.files import load_policy

    if str(path).lower().endswith((".yaml", ".yml", ".json")):
        sp = space or APPL_SPACE
        return FixedPolicy(load_param_file(str(path), sp), sp, name=Path(path).stem)
    return load_policy(path, space)


class PolicyNode:
    """The live node: subscribers, a watchdog, dynamic_reconfigure clients and the parameter log."""

    def __init__(self, policy, topics: Topics, config: StreamConfig, log_path: str | Path | None,
                 server_timeout: float = 10.0, laser: LaserConfig | None = None):
        self.rospy = rospy = require_rospy()
        from dynamic_reconfigure.client import Client
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry
        from nav_msgs.msg import Path as PathMsg
        from sensor_msgs.msg import LaserScan

        self.topics = topics
        self.stream = ParamStream(policy, config, laser)
        self.space = policy.space
        self.lock = threading.Lock()
        self.clients: dict[str, object] = {}
        namespaces = sorted(ros_changes(self.space, self.stream.fallback_theta))
        for ns in namespaces:
            full = f"{topics.move_base.rstrip('/')}/{ns}"
            try:
                self.clients[ns] = Client(full, timeout=server_timeout)
            except rospy.ROSException:
                raise RosError(f"no dynamic_reconfigure server at {full} within {server_timeout:g} s; start move_base "
                               f"(or 'appl ros sim WORLD') first, or give its namespace with --move-base") from None
        check_fits_servers(self.space, {ns: c.get_parameter_descriptions() for ns, c in self.clients.items()})
        for ns in self.clients:
            self._keep_open(ns)
        self.pool = ThreadPoolExecutor(max_workers=len(self.clients), thread_name_prefix="appl-reconfigure")
        self.policy_ms = float("nan")
        self.latencies_ms: deque[float] = deque(maxlen=100_000)
        self.log_fh = None
        if log_path:
            Path(log_path).parent.mkdir(parents=True, exist_ok=True)
            self.log_fh = open(log_path, "w", newline="")
            self.log = csv.writer(self.log_fh)
            self.log.writerow(["wall_time", "ros_time", "scan_stamp", "source", "reason", "policy_ms", "latency_ms",
                               *self.space.names])
            self.log_fh.flush()
        self.subs = [
            rospy.Subscriber(topics.scan, LaserScan, self._on_scan, queue_size=1, buff_size=1 << 20),
            rospy.Subscriber(topics.odom, Odometry, self._on_odom, queue_size=1),
            rospy.Subscriber(topics.plan, PathMsg, self._on_plan, queue_size=1),
            rospy.Subscriber(topics.goal, PoseStamped, self._on_goal, queue_size=1),
        ]
        watch = max(0.02, min(0.1, config.stale_timeout / 5))
        self.timer = rospy.Timer(rospy.Duration(watch), self._on_watchdog)
        rospy.loginfo(f"appl: policy {getattr(policy, 'name', type(policy).__name__)} over {self.space.name} "
                      f"{list(self.space.names)}, period {config.period:g} s, stale timeout "
                      f"{config.stale_timeout:g} s; servers {', '.join(self.clients)}")

    def _keep_open(self, ns: str) -> None:
        """dynamic_reconfigure's Client asks the master and opens a connection for every update; give it a
        persistent set_parameters proxy instead (a few ms less per update; reopened after a failure)."""
        from dynamic_reconfigure.srv import Reconfigure

        client = self.clients[ns]
        client._set_service = self.rospy.ServiceProxy(f"{client.name}/set_parameters", Reconfigure, persistent=True)

    def now(self) -> float:
        return self.rospy.get_rostime().to_sec()

    # callbacks ---------------------------------------------------------------------------------------
    def _on_scan(self, msg) -> None:
        ranges = scan_ranges(msg, self.stream.laser)
        with self.lock:
            now = self.now()
            self.stream.on_scan(now, ranges, stamp_seconds(msg.header))
            t0 = time.perf_counter()
            d = self.stream.step(now, "scan")
            self.policy_ms = 1e3 * (time.perf_counter() - t0)
            self._push(d)

    def _on_odom(self, msg) -> None:
        pose, vel = odometry(msg)
        with self.lock:
            self.stream.on_odom(self.now(), pose, vel)

    def _on_plan(self, msg) -> None:
        plan = path_points(msg)
        with self.lock:
            self.stream.on_plan(plan)

    def _on_goal(self, msg) -> None:
        with self.lock:
            self.stream.on_goal(goal_point(msg))

    def _on_watchdog(self, _event) -> None:
        with self.lock:
            self._push(self.stream.step(self.now(), "watchdog"))

    # output ------------------------------------------------------------------------------------------
    def _push(self, d: Decision | None) -> None:
        if d is None:
            return
        rospy = self.rospy
        if d.transition:
            (rospy.logwarn if d.source == "fallback" else rospy.loginfo)(f"appl: {d.transition}")
        failed = []
        jobs = {ns: self.pool.submit(self.clients[ns].update_configuration, changes)
                for ns, changes in ros_changes(self.space, d.theta).items()}  # the servers in parallel
        for ns, job in jobs.items():
            try:
                job.result()
            except Exception as exc:  # a server gone or refusing: keep running, say it, reconnect
                failed.append(f"{ns}: {exc}")
                self._keep_open(ns)
        done = self.now()
        lat = 1e3 * (done - d.scan_stamp) if (d.scan_stamp is not None and d.source == "policy") else float("nan")
        if d.source == "policy":
            self.latencies_ms.append(lat)
        if failed:
            rospy.logerr(f"appl: parameter update failed on {'; '.join(failed)}")
        if self.log_fh is not None:
            stamp = "" if d.scan_stamp is None else f"{d.scan_stamp:.6f}"
            self.log.writerow([f"{time.time():.6f}", f"{d.t:.6f}", stamp,
                               d.source, d.reason, f"{self.policy_ms if d.source == 'policy' else float('nan'):.3f}",
                               f"{lat:.3f}", *(f"{v:g}" for v in d.theta)])
            self.log_fh.flush()

    def close(self) -> None:
        self.timer.shutdown()
        self.pool.shutdown(wait=False)
        for s in self.subs:
            s.unregister()
        if self.log_fh is not None:
            self.log_fh.close()


def run_node(policy_path: str, space: ParamSpace | None, topics: Topics, config: StreamConfig,
             log_path: str | None, name: str = "appl_params", server_timeout: float = 10.0) -> int:
    """Load the policy (errors before anything starts), start the node, spin until shutdown."""
    policy = load_node_policy(policy_path, space)
    rospy = require_rospy()
    rospy.init_node(name, anonymous=False)
    node = PolicyNode(policy, topics, config, log_path, server_timeout)
    try:
        rospy.spin()
    finally:
        node.close()
        if node.latencies_ms:
            import numpy as np

            lat = np.array(node.latencies_ms)
            print(f"appl ros run: {len(lat)} policy updates, {node.stream.n_fallbacks} fallbacks; scan -> update "
                  f"latency median {np.median(lat):.2f} ms, max {lat.max():.2f} ms")
    return 0
