"""appl.ros without a ROS master: the node's decision loop, message conversions, the dynamic_reconfigure
parameter sets, and that the node builds the simulator's meta-observation from the same data."""

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

from appl.episode.runner import EpisodeConfig, Simulation
from appl.nav.params import APPL_SPACE, ROS_JACKAL_SPACE, Param, ParamSpace, jackal_default
from appl.policies.base import FixedPolicy
from appl.policies.observation import encode_observation, meta_observation
from appl.robot.laser import LaserConfig
from appl.ros.bridge import (
    ParamStream,
    RosError,
    StreamConfig,
    check_fits_servers,
    goal_point,
    jackal_defaults,
    odometry,
    path_points,
    ros_changes,
    scan_ranges,
)
from appl.ros.reconfigure import BASE_LOCAL_PLANNER, INFLATION_PLUGIN, config_type
from appl.world.courses import make_course


# ---------------------------------------------------------------------------------------------- messages
def scan_msg(ranges, lc=None):
    lc = lc or LaserConfig()
    return NS(ranges=np.asarray(ranges, dtype=np.float32), angle_min=lc.angle_min, angle_max=lc.angle_max,
              angle_increment=lc.angle_increment, range_min=lc.range_min, range_max=lc.range_max)


def odom_msg(x, y, yaw, v, w):
    q = NS(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    return NS(pose=NS(pose=NS(position=NS(x=x, y=y, z=0.0), orientation=q)),
              twist=NS(twist=NS(linear=NS(x=v, y=0.0, z=0.0), angular=NS(x=0.0, y=0.0, z=w))))


def path_msg(points):
    return NS(poses=[NS(pose=NS(position=NS(x=float(x), y=float(y), z=0.0))) for x, y in points])


def pose_msg(x, y):
    return NS(pose=NS(position=NS(x=x, y=y, z=0.0)))


def test_node_builds_the_simulators_observation_from_the_same_data():
    world = make_course(["open", "corridor"], seed=1)
    sim = Simulation(world, seed=0, config=EpisodeConfig())
    for _ in range(30):  # drive a little so that pose, velocity and plan are not trivial
        sim.tick()
    obs_sim = sim.observe()
    s = sim.robot.state
    # what `appl ros sim` publishes for this tick, read back as the node reads it
    ranges = scan_ranges(scan_msg(sim.sense()), LaserConfig())
    pose, vel = odometry(odom_msg(s.x, s.y, s.yaw, s.v, s.w))
    plan = path_points(path_msg(sim.nav.plan))
    goal = goal_point(pose_msg(*world.goal))
    obs_node = meta_observation(sim.t, ranges, LaserConfig().angles, pose, vel, goal, plan, sim.nav.theta)
    # the scan travels as float32 (sensor_msgs/LaserScan); everything else is float64
    assert np.array_equal(obs_node.scan, sim.sense().astype(np.float32).astype(np.float64))
    assert np.allclose(obs_node.pose, obs_sim.pose, atol=1e-12) and np.allclose(obs_node.velocity, obs_sim.velocity)
    assert obs_node.local_goal_angle == pytest.approx(obs_sim.local_goal_angle, abs=1e-9)
    assert np.allclose(obs_node.plan_ahead, obs_sim.plan_ahead, atol=1e-9)
    assert np.array_equal(obs_node.prev_theta, obs_sim.prev_theta) and np.array_equal(obs_node.goal, obs_sim.goal)
    a, b = encode_observation(obs_node, APPL_SPACE, 2.0), encode_observation(obs_sim, APPL_SPACE, 2.0)
    assert np.abs(a - b).max() < 1e-6


def test_scan_outside_its_range_is_no_return_and_other_lasers_are_resampled():
    lc = LaserConfig()
    r = np.full(lc.beams, 3.0)
    r[:5] = [0.0, np.nan, 50.0, np.inf, 0.05]
    out = scan_ranges(scan_msg(r), lc)
    assert np.isinf(out[:5]).all() and np.allclose(out[5:], 3.0)
    wide = NS(ranges=np.full(1081, 2.0, dtype=np.float32), angle_min=-2.35619, angle_max=2.35619,
              angle_increment=4.71238 / 1080, range_min=0.1, range_max=30.0)
    assert scan_ranges(wide, lc).shape == (720,) and np.allclose(scan_ranges(wide, lc), 2.0)


# ---------------------------------------------------------------------------------------------- parameters
def test_parameters_reach_ros_names_and_both_inflation_layers():
    theta = APPL_SPACE.default.copy()
    theta[APPL_SPACE.index("vx_samples")] = 7.6  # rounded, sent as an int
    ch = ros_changes(APPL_SPACE, theta)
    assert set(ch) == {"TrajectoryPlannerROS", "local_costmap/inflater_layer", "global_costmap/inflater_layer"}
    tp = ch["TrajectoryPlannerROS"]
    assert tp["vx_samples"] == 8 and isinstance(tp["vx_samples"], int)
    assert tp["min_vel_theta"] == -tp["max_vel_theta"] and "path_distance_bias" in tp and "pdist_scale" not in tp
    assert ch["local_costmap/inflater_layer"] == ch["global_costmap/inflater_layer"] == {"inflation_radius": 0.3}
    wild = APPL_SPACE.high * 10  # whatever comes in is clipped into Theta
    assert ros_changes(APPL_SPACE, wild)["TrajectoryPlannerROS"]["max_vel_x"] == 2.0


def served(params):
    return [{"name": p.name, "min": p.min, "max": p.max, "type": p.type} for p in params]


SERVERS = {"TrajectoryPlannerROS": served(BASE_LOCAL_PLANNER), "local_costmap/inflater_layer": served(INFLATION_PLUGIN),
           "global_costmap/inflater_layer": served(INFLATION_PLUGIN)}


def test_a_theta_that_the_servers_cannot_take_is_refused():
    check_fits_servers(APPL_SPACE, SERVERS)
    check_fits_servers(ROS_JACKAL_SPACE, SERVERS)
    wide = ParamSpace((Param("max_vel_x", 0.2, 30.0),), name="wide")
    with pytest.raises(RosError, match=r"max_vel_x.*\[0.2, 30\] outside.*TrajectoryPlannerROS accepts \[0, 20\]"):
        check_fits_servers(wide, SERVERS)
    without_inflation = {k: v for k, v in SERVERS.items() if "global" not in k}
    with pytest.raises(RosError, match="not served by global_costmap/inflater_layer"):
        check_fits_servers(APPL_SPACE, without_inflation)


def test_config_type_is_what_the_server_reads():
    ct = config_type(BASE_LOCAL_PLANNER)
    assert ct.defaults["max_vel_x"] == 0.55 and ct.max["vx_samples"] == 300 and ct.type["dwa"] == "bool"
    names = [p["name"] for p in ct.config_description["parameters"]]
    assert "path_distance_bias" in names and "pdist_scale" not in names and len(names) == len(set(names))
    enc = pytest.importorskip("dynamic_reconfigure.encoding", reason="dynamic_reconfigure (ROS) is not installed")
    msg = enc.encode_description(ct)
    back = enc.decode_description(msg)
    assert {p["name"]: (p["min"], p["max"]) for p in back["parameters"]}["vx_samples"] == (1, 300)


# ---------------------------------------------------------------------------------------------- the loop
class Scripted:
    """A policy that returns what it is told, raises on request and records its inputs."""

    space = APPL_SPACE

    def __init__(self):
        self.out = APPL_SPACE.default.copy()
        self.fail = False
        self.seen = []
        self.resets = 0

    def reset(self):
        self.resets += 1

    def __call__(self, obs):
        self.seen.append(obs)
        if self.fail:
            raise RuntimeError("boom")
        return self.out


def fed(stream, t):
    stream.on_scan(t, np.full(720, 2.0), stamp=t)
    stream.on_odom(t, np.array([0.0, 0.0, 0.0]), np.zeros(2))


def test_stream_decides_every_period_and_falls_back_when_inputs_go_stale():
    pol = Scripted()
    st = ParamStream(pol, StreamConfig(period=1.0, stale_timeout=0.5))
    d = st.step(0.0, "watchdog")
    assert d.source == "fallback" and "no scan" in d.reason and np.array_equal(d.theta, jackal_defaults(APPL_SPACE))
    fed(st, 0.0)
    assert st.step(0.0).source == "fallback" and "no goal" in st.reason  # odometry and scan, no goal yet
    st.on_goal(np.array([5.0, 0.0]))
    pol.out = APPL_SPACE.high * 3
    decisions = []
    for k in range(1, 61):  # 3 s of scans at 20 Hz
        t = 0.05 * k
        fed(st, t)
        d = st.step(t)
        if d is not None:
            decisions.append(d)
    # the first waits out the rate limit (0.2 s after the fallback push at t = 0), then one per period
    assert [round(d.t, 2) for d in decisions] == [0.2, 1.2, 2.2]
    assert decisions[0].transition.startswith("policy in control")
    assert np.array_equal(decisions[0].theta, APPL_SPACE.high)  # clipped into Theta
    assert np.array_equal(pol.seen[1].prev_theta, APPL_SPACE.high)  # theta_{t-1} is what was sent
    # the scan stops: the watchdog falls back within the stale timeout, once
    outs = [st.step(3.0 + 0.1 * k, "watchdog") for k in range(1, 10)]
    got = [(round(3.0 + 0.1 * (k + 1), 1), d) for k, d in enumerate(outs) if d is not None]
    assert len(got) == 1 and got[0][0] == 3.6 and got[0][1].source == "fallback" and "scan stale" in got[0][1].reason
    assert got[0][1].transition.startswith("fallback to the Jackal defaults")
    # scans come back: the policy resumes at once
    fed(st, 4.0)
    d = st.step(4.0)
    assert d.source == "policy" and "recovered" in d.transition


def test_a_raising_policy_gets_the_defaults_and_a_goal_change_resets_it():
    pol = Scripted()
    st = ParamStream(pol, StreamConfig(period=1.0))
    st.on_goal(np.array([5.0, 0.0]))
    fed(st, 0.0)
    pol.fail = True
    d = st.step(0.0)
    assert d.source == "fallback" and d.reason == "policy raised RuntimeError: boom"
    fed(st, 1.0)
    assert st.step(1.0) is None  # still failing: no repeated push
    pol.fail = False
    fed(st, 2.0)
    assert st.step(2.0).source == "policy"
    resets = pol.resets
    st.on_goal(np.array([1.0, 1.0]))
    assert pol.resets == resets + 1


def test_max_step_limits_the_change_per_decision():
    pol = Scripted()
    st = ParamStream(pol, StreamConfig(period=1.0, max_step=0.1))
    st.on_goal(np.array([5.0, 0.0]))
    pol.out = APPL_SPACE.high
    fed(st, 0.0)
    d = st.step(0.0)
    span = APPL_SPACE.high - APPL_SPACE.low
    assert np.all(d.theta - jackal_defaults(APPL_SPACE) <= 0.1 * span + 0.5)  # + rounding of the sample counts


def test_fallback_values_are_the_jackal_defaults():
    vals = jackal_defaults(APPL_SPACE)
    assert vals[APPL_SPACE.index("max_vel_x")] == jackal_default("max_vel_x") == 0.5
    assert vals[APPL_SPACE.index("inflation_radius")] == jackal_default("inflation_radius", "inflation") == 0.3


def test_fixed_policy_runs_in_the_stream():
    st = ParamStream(FixedPolicy(space=ROS_JACKAL_SPACE))
    st.on_goal(np.array([1.0, 0.0]))
    fed(st, 0.0)
    d = st.step(0.0)
    assert d.source == "policy" and set(ros_changes(ROS_JACKAL_SPACE, d.theta)["TrajectoryPlannerROS"]) >= {
        "max_vel_x", "min_vel_theta", "goal_distance_bias"}


def test_without_rospy_the_ros_commands_say_so_in_one_line(capsys):
    try:
        import rospy  # noqa: F401

        pytest.skip("rospy is importable here; the message is for interpreters without it")
    except ImportError:
        pass
    from appl.cli import main

    assert main(["ros", "sim", "gen:seed=3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rospy is not importable" in err[0] and "--system-site-packages" in err[0]


def test_library_policy_file_runs_in_the_stream(tmp_path):
    from appl.policies.context import appld_mlp
    from appl.policies.library import ParameterLibraryPolicy
    from appl.ros.node import load_node_policy

    fast = APPL_SPACE.default.copy()
    fast[0] = 1.5
    path = tmp_path / "lib.pt"
    ParameterLibraryPolicy("appld", {1: fast, 2: APPL_SPACE.default}, appld_mlp(718, 2), APPL_SPACE).save(path)
    pol = load_node_policy(str(path), APPL_SPACE)
    st = ParamStream(pol, StreamConfig(period=1.0))
    st.on_goal(np.array([5.0, 0.0]))
    fed(st, 0.0)
    d = st.step(0.0)
    assert d.source == "policy" and d.theta[0] in (0.5, 1.5) and pol.contexts in ([1], [2])
    with pytest.raises(Exception, match="was made for parameter space"):
        load_node_policy(str(path), ROS_JACKAL_SPACE)
