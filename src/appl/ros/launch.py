"""Start a ROS master and appl's ROS commands on loopback, and read what they record (tests, benchmarks).

Everything binds to 127.0.0.1: the master on a free port (`rosmaster --core -p PORT`), every node with ROS_IP
set to it, and ROS_HOME in a scratch folder so logs stay out of the user's home.
"""

from __future__ import annotations

import csv
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from appl.ros.bridge import RosError


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ros_env(port: int, home: str | Path) -> dict[str, str]:
    """The environment of a node on the loopback master at `port`, with this checkout importable."""
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[2])
    env.update(ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1", ROS_HOME=str(home),
               PYTHONPATH=os.pathsep.join([src, *filter(None, [env.get("PYTHONPATH")])]), PYTHONUNBUFFERED="1")
    env.pop("ROS_HOSTNAME", None)
    return env


def start_master(port: int, home: str | Path, timeout: float = 20.0) -> subprocess.Popen:
    exe = shutil.which("rosmaster")
    if exe is None:
        raise RosError("rosmaster not found; apt-get install python3-rosmaster")
    Path(home).mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen([exe, "--core", "-p", str(port)], env=ros_env(port, home), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    t_end = time.time() + timeout
    while time.time() < t_end:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return proc
        except OSError:
            time.sleep(0.1)
    stop(proc)
    raise RosError(f"rosmaster did not listen on 127.0.0.1:{port} within {timeout:g} s")


def appl_cmd(*args: str) -> list[str]:
    """`appl ARGS...` with this interpreter (the one that has rospy)."""
    return [sys.executable, "-m", "appl", *args]


def spawn(args: list[str], env: dict[str, str], log: str | Path) -> subprocess.Popen:
    fh = open(log, "w")
    return subprocess.Popen(args, env=env, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int | None:
    """SIGINT (rospy shuts down cleanly), then SIGKILL if it does not exit."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout)
    return proc.returncode


def read_stream(path: str | Path) -> list[dict]:
    """The node's parameter log (CSV) as rows of floats (source/reason kept as text)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = []
    for r in rows:
        out.append({k: (v if k in ("source", "reason") else (float(v) if v not in ("", None) else float("nan")))
                    for k, v in r.items()})
    return out


def update_latencies(report: dict, stream: list[dict], server: str = "TrajectoryPlannerROS") -> np.ndarray:
    """Milliseconds from each policy decision's scan message (its header stamp, set by the publisher) to the
    moment the dynamic_reconfigure server received that decision. The node pushes one decision at a time and a
    server is called once per push, so the k-th push is the k-th update of each server."""
    ups = [u["wall"] for u in report["updates"] if u["server"] == server]
    pushes = [r for r in stream]
    n = min(len(ups), len(pushes))
    lat = [1e3 * (ups[k] - pushes[k]["scan_stamp"]) for k in range(n)
           if pushes[k]["source"] == "policy" and np.isfinite(pushes[k]["scan_stamp"])]
    return np.array(lat)
