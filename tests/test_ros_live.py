"""`appl ros run` against `appl ros sim` on a real ROS master (loopback): parameter updates at the policy period,
the robot reaches the goal, a killed scan publisher -> the Jackal defaults within the stale timeout, a policy
with the wrong Theta refused at start with one line. Needs rospy (ROS Noetic's Python client); where it is
absent these tests skip, unless APPL_REQUIRE_ROS=1 (CI), where that is a failure."""

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from appl.nav.params import APPL_SPACE, ROS_JACKAL_SPACE, Param, ParamSpace

try:
    import dynamic_reconfigure.client  # noqa: F401
    import rospy  # noqa: F401

    HAVE_ROS = shutil.which("rosmaster") is not None
    WHY = "rosmaster not on PATH (apt-get install python3-rosmaster)"
except ImportError as exc:
    HAVE_ROS, WHY = False, f"rospy / dynamic_reconfigure not importable by this Python ({exc}); see docs/ros.md"

if not HAVE_ROS and os.environ.get("APPL_REQUIRE_ROS") == "1":
    raise RuntimeError(f"APPL_REQUIRE_ROS=1 but {WHY}")
pytestmark = [pytest.mark.slow, pytest.mark.skipif(not HAVE_ROS, reason=WHY)]

ROOT = Path(__file__).resolve().parents[1]
APPLR = ROOT / "src" / "appl" / "data" / "applr.pt"
WORLD = "gen:seed=3"
BOOT = 240.0  # first start of a fresh checkout compiles the simulator's kernels (numba)


@pytest.fixture(scope="module")
def master(tmp_path_factory):
    from appl.ros.launch import free_port, ros_env, start_master, stop

    home = tmp_path_factory.mktemp("roshome")
    port = free_port()
    proc = start_master(port, home)
    yield ros_env(port, home)
    stop(proc)


def wait_exit(proc, timeout):
    from appl.ros.launch import stop

    try:
        return proc.wait(timeout)
    except Exception:
        stop(proc)
        raise


def run_pair(env, tmp, sim_args, node_args, sim_timeout=BOOT + 120):
    """The sim (standing still until parameters arrive) and the node; returns the sim report and the node's
    parameter stream, after the sim's episode ended."""
    from appl.ros.launch import appl_cmd, read_stream, spawn, stop

    result, stream = tmp / "sim.json", tmp / "params.csv"
    sim = spawn(appl_cmd("ros", "sim", WORLD, "--wait-for-params", "--result", str(result), *sim_args), env,
                tmp / "sim.log")
    node = spawn(appl_cmd("ros", "run", "--policy", str(APPLR), "--log", str(stream), "--server-timeout",
                          str(BOOT), *node_args), env, tmp / "node.log")
    try:
        code = wait_exit(sim, sim_timeout)
    finally:
        stop(node)
        stop(sim)
    assert code == 0, (tmp / "sim.log").read_text()[-3000:]
    return json.loads(result.read_text()), read_stream(stream), (tmp / "node.log").read_text()


def test_node_sets_parameters_every_period_and_the_robot_reaches_the_goal(master, tmp_path):
    from appl.ros.launch import update_latencies

    rep, stream, node_log = run_pair(master, tmp_path, [], ["--period", "1.0"])
    ep = rep["episodes"][0]
    assert ep["outcome"] == "success", ep
    n = rep["n_updates"]
    assert n["TrajectoryPlannerROS"] == n["local_costmap/inflater_layer"] == n["global_costmap/inflater_layer"] >= 4
    policy_rows = [r for r in stream if r["source"] == "policy"]
    assert len(policy_rows) >= 3, node_log
    # updates at the policy period, as the servers received them
    ups = [u for u in rep["updates"] if u["server"] == "TrajectoryPlannerROS"]
    # one server update per push of the node, in order (pushes after the sim ended reach no server)
    assert 4 <= len(ups) <= len(stream)
    walls = np.array([u["wall"] for u, r in zip(ups, stream) if r["source"] == "policy"])
    gaps = np.diff(walls)
    print(f"\nparameter update intervals at TrajectoryPlannerROS: median {np.median(gaps):.3f} s "
          f"(min {gaps.min():.3f}, max {gaps.max():.3f}) for period 1.0 s")
    assert abs(np.median(gaps) - 1.0) < 0.1 and gaps.min() > 0.5
    # what the servers received is the policy's stream, clipped into Theta
    last = ups[-1]["changed"]
    for r in policy_rows:
        for i, name in enumerate(APPL_SPACE.names):
            assert APPL_SPACE.low[i] <= r[name] <= APPL_SPACE.high[i]
    assert set(last) <= {"max_vel_x", "max_vel_theta", "min_vel_theta", "vx_samples", "vtheta_samples",
                         "occdist_scale", "path_distance_bias", "goal_distance_bias"}
    lat = update_latencies(rep, stream)
    pol = np.array([r["policy_ms"] for r in policy_rows])
    print(f"scan message -> parameter update at the server (APPLR network {APPL_SPACE.dim}-d, 2x256): median "
          f"{np.median(lat):.1f} ms, max {lat.max():.1f} ms over {len(lat)} decisions; policy step median "
          f"{np.median(pol):.2f} ms; node round trip median "
          f"{np.median([r['latency_ms'] for r in policy_rows]):.1f} ms (machine load {os.getloadavg()[0]:.1f})")
    assert len(lat) >= 3 and np.median(lat) < 500  # a broken pipeline is seconds; the figure is printed above


def test_killed_scan_falls_back_to_the_jackal_defaults_within_the_stale_timeout(master, tmp_path):
    stale = 0.5
    rep, stream, node_log = run_pair(master, tmp_path, ["--kill-scan-at", "3", "--time-limit", "8"],
                                     ["--period", "1.0", "--stale-timeout", str(stale)])
    killed = rep["scan_killed_wall"]
    assert killed is not None
    after = [u for u in rep["updates"] if u["server"] == "TrajectoryPlannerROS" and u["wall"] > killed]
    assert after, "no parameter update after the scan died"
    first = after[0]
    defaults = {"max_vel_x": 0.5, "max_vel_theta": 1.57, "vx_samples": 6, "vtheta_samples": 20,
                "occdist_scale": 0.1, "path_distance_bias": 0.75, "goal_distance_bias": 1.0}
    rows = [r for r in stream if r["source"] == "fallback" and "scan stale" in r["reason"]]
    assert rows, node_log
    delay = first["wall"] - killed
    print(f"\nscan killed -> Jackal defaults at TrajectoryPlannerROS after {delay:.3f} s (stale timeout {stale} s)")
    # staleness is age > timeout, seen by a 0.1 s watchdog, plus delivery: stale + 0.1 s + a few ms (slack for load)
    assert stale - 0.1 < delay <= stale + 0.3, delay  # (the last scan went out one tick before the kill)
    # the first update after the kill is the fallback: it brings every changed value back to the defaults
    assert all(abs(first["changed"][k] - defaults[k]) < 1e-9 for k in first["changed"] if k in defaults)
    assert all(rows[0][k] == pytest.approx(v) for k, v in
               {"max_vel_x": 0.5, "vx_samples": 6, "inflation_radius": 0.3}.items())
    assert "fallback to the Jackal defaults: scan stale" in node_log  # said on /rosout (and the console)


def _policy_file(tmp_path, space):
    from appl.policies.neural import NeuralPolicy, mlp

    path = tmp_path / f"{space.name}.pt"
    NeuralPolicy(mlp(720 + 1 + space.dim, (16,), space.dim), space, arch=(16,)).save(path)
    return path


def test_policy_for_another_theta_is_refused_with_one_line(master, tmp_path):
    import subprocess

    from appl.ros.launch import appl_cmd

    wrong = _policy_file(tmp_path, ROS_JACKAL_SPACE)
    out = subprocess.run(appl_cmd("ros", "run", "--policy", str(wrong), "--space", "appl8", "--log", ""),
                         env=master, capture_output=True, text=True, timeout=120)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert "was made for parameter space 'ros_jackal7'" in lines[0] and lines[0].startswith("appl ros: error:")


def test_policy_whose_bounds_move_base_cannot_take_is_refused_with_one_line(master, tmp_path):
    import subprocess

    from appl.ros.launch import appl_cmd, spawn, stop

    wide = ParamSpace((Param("max_vel_x", 0.2, 2.0), Param("cost_scaling_factor", 1.0, 250.0,
                                                            component="inflation")), name="too-wide")
    path = _policy_file(tmp_path, wide)
    sim = spawn(appl_cmd("ros", "sim", WORLD, "--wait-for-params"), master, tmp_path / "sim.log")
    try:
        out = subprocess.run(appl_cmd("ros", "run", "--policy", str(path), "--log", "", "--server-timeout",
                                      str(BOOT)), env=master, capture_output=True, text=True, timeout=BOOT + 60)
    finally:
        stop(sim)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert "cost_scaling_factor" in lines[0] and "accepts [0, 100]" in lines[0]
