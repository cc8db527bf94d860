"""Robot and sensors: laser ranges against analytic distances, footprint collision, limits, noise."""

import math

import numpy as np
import pytest

from appl.robot.geometry import Geometry
from appl.robot.jackal import Jackal, JackalConfig, RobotState
from appl.robot.laser import Laser, LaserConfig
from appl.world.world import Pose2D, World


def _world():
    return World("t", circles=[[3.0, 0.0, 0.5], [0.0, 2.0, 0.25]], segments=[[-2.0, -3.0, 6.0, -3.0]],
                 start=Pose2D(0, 0, 0), goal=(5, 1))


def test_laser_ranges_match_analytic_distances():
    cfg = LaserConfig(noise_std=0.0, offset_x=0.0)
    laser = Laser(cfg, Geometry(_world()), np.random.default_rng(0))
    r = laser.scan(0.0, 0.0, 0.0)
    a = cfg.angles
    assert len(r) == 720 and a[0] == pytest.approx(-2.35619) and a[-1] == pytest.approx(2.35619)
    i0 = int(np.argmin(np.abs(a)))  # straight ahead: circle at x = 3, r = 0.5
    assert r[i0] == pytest.approx(3.0 - 0.5 - 0.0, abs=1e-3 + 3.0 * abs(a[i0]) ** 2)
    i90 = int(np.argmin(np.abs(a - math.pi / 2)))  # left: circle at y = 2, r = 0.25
    assert r[i90] == pytest.approx(1.75, abs=5e-3)
    im90 = int(np.argmin(np.abs(a + math.pi / 2)))  # right: wall at y = -3
    assert r[im90] == pytest.approx(3.0 / abs(math.sin(a[im90])), abs=1e-6)
    # a beam that hits nothing reports inf
    back = Laser(cfg, Geometry(World("e", [], [], Pose2D(0, 0, 0), (1, 0))), np.random.default_rng(0))
    assert np.all(np.isinf(back.scan(0, 0, 0)))


def test_laser_mount_offset_and_noise_are_seeded():
    w = _world()
    cfg = LaserConfig(noise_std=0.01)
    a = Laser(cfg, Geometry(w), np.random.default_rng(3)).scan(0, 0, 0)
    b = Laser(cfg, Geometry(w), np.random.default_rng(3)).scan(0, 0, 0)
    c = Laser(cfg, Geometry(w), np.random.default_rng(4)).scan(0, 0, 0)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    i0 = int(np.argmin(np.abs(cfg.angles)))
    assert a[i0] == pytest.approx(2.5 - cfg.offset_x, abs=0.05)


def test_footprint_collision_is_the_real_unpadded_rectangle():
    g = Geometry(World("c", [[1.0, 0.0, 0.1]], [], Pose2D(0, 0, 0), (2, 0)))
    hl, hw = 0.21, 0.165
    assert g.clearance(1.0 - 0.1 - hl - 0.01, 0.0, 0.0, hl, hw) == pytest.approx(0.01, abs=1e-9)
    assert g.clearance(1.0 - 0.1 - hl + 0.01, 0.0, 0.0, hl, hw) < 0
    # rotated by 90 degrees the short side faces the circle
    assert g.clearance(1.0 - 0.1 - hw - 0.01, 0.0, math.pi / 2, hl, hw) == pytest.approx(0.01, abs=1e-9)
    gw = Geometry(World("s", [], [[0.0, 0.5, 2.0, 0.5]], Pose2D(0, 0, 0), (2, 0)))
    assert gw.clearance(1.0, 0.5 - hw - 0.02, 0.0, hl, hw) == pytest.approx(0.02, abs=1e-9)
    assert gw.clearance(1.0, 0.5 - hw + 0.02, 0.0, hl, hw) < 0
    assert gw.clearance(1.0, 0.5, 0.0, hl, hw) < 0  # wall through the middle of the robot


def test_jackal_limits_and_timeout():
    cfg = JackalConfig(motion_noise_v=0.0, motion_noise_w=0.0)
    r = Jackal(cfg, RobotState(0, 0, 0))
    r.command(10.0, -10.0)
    r.step()
    assert r.state.v == pytest.approx(20.0 * 0.01) and r.state.w == pytest.approx(-25.0 * 0.01)
    for _ in range(100):
        r.step()
        r.command(10.0, -10.0)
    assert r.state.v == pytest.approx(2.0) and r.state.w == pytest.approx(-4.0)
    for _ in range(60):  # no command for 0.6 s > cmd_vel_timeout (+ braking): the base stops
        r.step()
    assert r.state.v == 0.0 and r.state.w == 0.0
    with pytest.raises(ValueError, match="finite"):
        r.command(float("nan"), 0.0)


def test_motion_noise_is_seeded_and_a_stopped_base_stays_still():
    def drive(seed):
        r = Jackal(JackalConfig(), RobotState(0, 0, 0), np.random.default_rng(seed))
        for _ in range(200):
            r.command(0.5, 0.3)
            r.step()
        for _ in range(100):
            r.command(0.0, 0.0)
            r.step()
        return r.state
    a, b, c = drive(1), drive(1), drive(2)
    assert (a.x, a.y, a.yaw) == (b.x, b.y, b.yaw) and (a.x, a.y) != (c.x, c.y)
    assert a.v == 0.0 and a.w == 0.0


def test_straight_motion_integrates_exactly():
    r = Jackal(JackalConfig(motion_noise_v=0.0, motion_noise_w=0.0), RobotState(0, 0, math.pi / 2, v=1.0))
    for _ in range(100):
        r.command(1.0, 0.0)
        r.step()
    assert r.state.x == pytest.approx(0.0, abs=1e-12) and r.state.y == pytest.approx(1.0)


def _drive(cfg, v, w, steps=300):
    r = Jackal(cfg, RobotState(0, 0, 0))
    for _ in range(steps):
        r.command(v, w)
        r.step()
    return r


def test_skid_steer_base_follows_friction_not_a_perfect_command():
    cfg = JackalConfig(base="skid-steer", motion_noise_v=0.0, motion_noise_w=0.0)
    # straight: the command is reached, no sideways motion, but no faster than friction allows (mu g = 4.9 m/s^2
    # against the controller's 20 m/s^2)
    r = _drive(cfg, 2.0, 0.0, steps=10)
    assert 0.45 < r.state.v < 0.5 and r.vy == 0.0 and r.state.w == 0.0
    r = _drive(cfg, 2.0, 0.0)
    assert r.state.v == pytest.approx(2.0, abs=1e-3) and r.state.y == pytest.approx(0.0, abs=1e-9)
    # in place: jackal_control's wheel separation multiplier (1.5) makes the scrubbing body turn at the command
    r = _drive(cfg, 0.0, 1.57)
    assert r.state.w == pytest.approx(1.57, rel=0.03) and abs(r.state.v) < 1e-6
    assert math.hypot(r.state.x, r.state.y) < 1e-6
    lazy = _drive(JackalConfig(base="skid-steer", wheel_separation_multiplier=1.0, motion_noise_v=0.0,
                               motion_noise_w=0.0), 0.0, 1.57)
    assert lazy.state.w < 0.75 * 1.57  # without it the wheels' speed difference is too small to turn the body
    # fast turns: the body slides outward (vy < 0 turning left) and its lateral acceleration stays within mu g
    r = _drive(cfg, 2.0, 3.0)
    assert r.vy < -0.1 and abs(r.state.v * r.state.w) <= 0.5 * 9.81 * 1.01
    slow = _drive(cfg, 0.3, 0.5)
    assert abs(slow.vy) < 0.02 and slow.state.w == pytest.approx(0.5, rel=0.05)  # slow turns barely slip
    # stopping: friction brings the body to rest
    for _ in range(100):
        r.command(0.0, 0.0)
        r.step()
    assert abs(r.state.v) < 1e-3 and abs(r.state.w) < 1e-3 and abs(r.vy) < 1e-3


def test_base_option_is_checked():
    with pytest.raises(ValueError, match="base must be 'kinematic' or 'skid-steer'"):
        JackalConfig(base="ackermann")
