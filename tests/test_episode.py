"""Episode runner, parameter policies, pictures, the CLI's user errors."""

import math

import numpy as np
import pytest

from appl.cli import main
from appl.episode.render import render_profile, render_run
from appl.episode.runner import EpisodeConfig, run_episode
from appl.nav.params import APPL_SPACE
from appl.policies.base import FixedPolicy
from appl.world.courses import make_course
from appl.world.world import Pose2D, World


@pytest.fixture(scope="module")
def open_world():
    return make_course(["open"], seed=0)


class RecordingPolicy:
    """Switches max_vel_x between two values and records when it was asked."""

    space = APPL_SPACE

    def __init__(self):
        self.asked = []

    def reset(self):
        self.asked.clear()

    def __call__(self, obs):
        self.asked.append(obs.t)
        assert obs.scan.shape == (720,) and math.isfinite(obs.local_goal_angle)
        theta = APPL_SPACE.default.copy()
        theta[0] = 0.5 if len(self.asked) % 2 else 1.0
        return theta


def test_default_planner_reaches_the_goal_in_open_space(open_world, tmp_path):
    res = run_episode(open_world, FixedPolicy(), seed=0, config=EpisodeConfig(time_limit=60))
    assert res.outcome == "success"
    d = math.hypot(open_world.goal[0] - open_world.start.x, open_world.goal[1] - open_world.start.y)
    assert res.time > (d - 1.0) / 0.5 * 0.95  # success within 1 m; the default caps max_vel_x at 0.5 m/s
    assert res.path_length > d - 1.0
    assert np.all(np.abs(res.log["cmd_v"]) <= 0.5 + 1e-9)
    png = render_run(tmp_path / "run.png", open_world, res, res.stack.global_, res.stack.plan, res.stack.padded)
    assert png.exists() and png.stat().st_size > 10_000


def test_policy_is_queried_every_period_and_logged(open_world, tmp_path):
    pol = RecordingPolicy()
    res = run_episode(open_world, pol, seed=1, config=EpisodeConfig(time_limit=6, policy_period=2.0))
    assert pol.asked == pytest.approx([0.0, 2.0, 4.0])
    assert res.log["theta"].shape == (3, 8) and list(res.log["theta"][:, 0]) == [0.5, 1.0, 0.5]
    assert render_profile(tmp_path / "p.png", res, APPL_SPACE.names).exists()


def test_out_of_bounds_policy_output_is_clipped_before_the_planner(open_world):
    class Wild:
        space = APPL_SPACE

        def reset(self):
            pass

        def __call__(self, obs):
            return np.array([50.0, -3, 1e6, 0, 9, 9, 9, -1])

    res = run_episode(open_world, Wild(), seed=0, config=EpisodeConfig(time_limit=3))
    th = res.log["theta"][0]
    assert np.all(th >= APPL_SPACE.low) and np.all(th <= APPL_SPACE.high)
    assert np.all(np.abs(res.log["cmd_v"]) <= APPL_SPACE.high[0] + 1e-9)


def test_collision_ends_the_trial():
    from appl.episode.runner import Simulation

    # a driver that ignores the planner goes straight into a cylinder 1 m ahead: the trial ends at the contact
    w = World("wall", circles=[[1.5, 0.0, 0.3]], segments=[], start=Pose2D(0, 0, 0), goal=(3.0, 0.0))
    sim = Simulation(w, seed=0, config=EpisodeConfig(time_limit=10))
    while not sim.tick(command=(0.5, 0.0)):
        pass
    res = sim.result()
    assert res.outcome == "collision"
    # contact when the front of the real footprint (half length 0.21 m) meets the cylinder (x = 1.2), within a tick
    assert res.log["x"][-1] + 0.21 == pytest.approx(1.2, abs=0.05) and res.time < 4.0


def test_repeated_trials_differ_with_the_seed(open_world):
    cfg = EpisodeConfig(time_limit=4, start_jitter_xy=0.05)
    a = run_episode(open_world, seed=1, config=cfg)
    b = run_episode(open_world, seed=1, config=cfg)
    c = run_episode(open_world, seed=2, config=cfg)
    assert np.array_equal(a.log["x"], b.log["x"]) and not np.array_equal(a.log["x"], c.log["x"])


def test_cli_errors_are_one_line(capsys, tmp_path):
    assert main(["run", "nowhere:1"]) == 2
    assert "error" in capsys.readouterr().err
    assert main(["run", "gen:seed=1", "--set", "max_vel_x=9", "--out", str(tmp_path)]) == 2
    assert "out of bounds" in capsys.readouterr().err
    assert main(["run", "gen:seed=1", "--set", "speed=1", "--out", str(tmp_path)]) == 2
    assert "unknown parameter" in capsys.readouterr().err
    assert main(["params", "export", "--set", "max_vel_x=1.5"]) == 0
    assert "max_vel_x: 1.5" in capsys.readouterr().out


def test_exact_optimisations_do_not_change_a_single_command():
    from appl.world.generator import generate_world

    w = generate_world(3, fill=0.25, passes=2)
    fast = EpisodeConfig(time_limit=12)
    plain = EpisodeConfig(time_limit=12)
    plain.nav.planner.exact_pruning = False
    a = run_episode(w, seed=5, config=fast)
    b = run_episode(w, seed=5, config=plain)
    assert a.stack.tp.counts[1] > 0  # the pruning did prune something
    for k in ("x", "y", "yaw", "cmd_v", "cmd_w"):
        assert np.array_equal(a.log[k], b.log[k]), k


@pytest.mark.parametrize("overrides", [{"max_vel_x": 1.5, "vx_samples": 20, "vtheta_samples": 60},
                                       {"max_vel_x": 2.0, "max_vel_theta": 3.0, "inflation_radius": 0.05,
                                        "occdist_scale": 0.9, "pdist_scale": 0.2, "gdist_scale": 0.9},
                                       {"max_vel_x": 0.3, "vx_samples": 4, "vtheta_samples": 8, "pdist_scale": 1.5}])
def test_exact_optimisations_are_exact_for_other_parameter_sets(overrides):
    from appl.world.generator import generate_world

    theta = APPL_SPACE.validate(overrides, "raise")
    w = generate_world(7, fill=0.3, passes=2)
    plain = EpisodeConfig(time_limit=8)
    plain.nav.planner.exact_pruning = False
    a = run_episode(w, FixedPolicy(theta), seed=2, config=EpisodeConfig(time_limit=8))
    b = run_episode(w, FixedPolicy(theta), seed=2, config=plain)
    for k in ("x", "y", "yaw", "cmd_v", "cmd_w"):
        assert np.array_equal(a.log[k], b.log[k]), k


def test_plan_ahead_is_the_plan_resampled_in_the_robot_frame():
    from appl.policies.observation import plan_ahead

    plan = np.stack([np.linspace(0.0, 5.0, 101), np.full(101, 1.0)], axis=1)  # along +x at y = 1
    pts = plan_ahead(plan, np.array([1.0, 1.0, np.pi / 2]))  # robot on the plan, facing +y
    assert pts.shape == (10, 2)
    # +x in the world is -y in the frame of a robot facing +y
    assert np.allclose(pts[:, 0], 0.0, atol=1e-9) and np.allclose(pts[:, 1], -0.2 * np.arange(1, 11))
    assert plan_ahead(plan, np.array([4.7, 1.0, 0.0])).shape == (1, 2)  # 0.3 m of plan left
    assert plan_ahead(None, np.zeros(3)) is None


def test_wheel_imu_odometry_is_exact_without_slip_and_blind_to_slip(open_world):
    """odometry='wheel-imu': dead reckoning from the wheels along the IMU heading equals the truth on a base that
    does not slip, misses the drift of a slipping base rotating in place, and the planner reads the wheel speed."""
    from appl.episode.runner import Simulation
    from appl.robot.jackal import JackalConfig

    still = EpisodeConfig(time_limit=8.0, odometry="wheel-imu", jackal=JackalConfig(motion_noise_v=0.0,
                                                                                       motion_noise_w=0.0))
    sim = Simulation(open_world, 0, still)
    while not sim.done:
        sim.tick()
        pose, vel = sim.odometry()
        assert np.allclose(pose, sim.pose(), atol=1e-4)
        assert vel == (sim.robot.wheel_v, sim.robot.state.w)
    assert sim.path_length > 2.0  # it drove; the check above compared a moving robot

    slip = EpisodeConfig(time_limit=20.0, odometry="wheel-imu")
    sim = Simulation(open_world, 3, slip)
    start = sim.odometry()[0]
    for _ in range(80):  # 4 s of rotating in place: the wheels do not advance, the slipping body drifts
        sim.tick((0.0, 1.0))
    pose, (v, w) = sim.odometry()
    assert np.allclose(pose[:2], start[:2], atol=1e-12) and v == 0.0
    assert pose[2] == sim.robot.state.yaw and w == sim.robot.state.w  # heading and yaw rate from the IMU
    drift = math.dist(pose[:2], sim.pose()[:2])
    assert drift > 0.005 and sim.stats.odom_error >= drift - 1e-12  # the largest error so far

    truth = Simulation(open_world, 3, EpisodeConfig(time_limit=20.0))
    for _ in range(80):
        truth.tick((0.0, 1.0))
    assert np.array_equal(truth.odometry()[0], truth.pose()) and truth.stats.odom_error == 0.0


def test_odometry_option_is_checked():
    with pytest.raises(ValueError, match="'truth' or 'wheel-imu'"):
        EpisodeConfig(odometry="ekf")


@pytest.mark.parametrize("judged", [True, False])
def test_the_goal_check_reads_the_odometry_when_the_protocol_says_so(open_world, judged):
    """BARN's timing runner judges success (and its movement-start timer) on odometry/filtered, not the truth."""
    from appl.episode.runner import Simulation
    from appl.eval.protocols import episode_config, get_protocol

    cfg = episode_config(get_protocol("barn-timing"))
    assert cfg.judged_on_odometry and cfg.goal_radius == pytest.approx(0.387)
    cfg = EpisodeConfig(time_limit=30.0, goal_radius=0.387, odometry="wheel-imu", judged_on_odometry=judged)
    sim = Simulation(open_world, 0, cfg)
    assert math.dist(sim.pose()[:2], open_world.goal) > 4.0
    sim.odom_xy = [float(open_world.goal[0]), float(open_world.goal[1])]  # odometry that drifted onto the goal
    sim.tick()
    assert (sim.outcome == "success") is judged
