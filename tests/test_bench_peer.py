"""The ir-sim peer benchmark: runs headless and silent, and its lidar sees the same obstacles appl's laser does."""

import math

import numpy as np
import pytest

pytest.importorskip("irsim")

from appl.bench_peer import LASER_OFFSET_X, irsim_available, irsim_first_scan, irsim_rtf  # noqa: E402
from appl.world.world import Pose2D, World  # noqa: E402


def _tiny_world() -> World:
    return World("t", circles=[[2.0, 0.0, 0.2], [3, 1, 0.3]], segments=[[0, -2, 5, -2]],
                 start=Pose2D(0, 0, 0), goal=(4, 0))


def test_available_is_false_when_irsim_cannot_import(monkeypatch):
    import sys

    assert irsim_available()
    import appl.bench_peer as bp

    monkeypatch.setattr(bp, "_irsim", None)  # forget the module imported so far
    monkeypatch.setitem(sys.modules, "irsim", None)  # an import of irsim now raises ImportError
    assert not irsim_available()


def test_rtf_positive_finite_and_silent(capfd):
    res = irsim_rtf(_tiny_world(), sim_seconds=2.0)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert res["steps"] == 20 and res["beams"] == 720 and res["n_obstacles"] == 3
    assert res["sim_seconds"] == pytest.approx(2.0) and res["dt"] == pytest.approx(0.1)
    for key in ("wall_seconds", "rtf", "us_per_step"):
        assert math.isfinite(res[key]) and res[key] > 0, key
    assert res["rtf"] == pytest.approx(res["sim_seconds"] / res["wall_seconds"])
    assert isinstance(res["irsim_version"], str) and res["irsim_version"]


def test_lidar_sees_circle_at_analytic_distance():
    world = _tiny_world()
    scan = irsim_first_scan(world)
    ranges, angles = scan["ranges"], scan["angles"]
    assert len(ranges) == 720
    assert angles[0] == pytest.approx(-2.35619, abs=1e-4) and angles[-1] == pytest.approx(2.35619, abs=1e-4)
    # Robot at the origin facing +x; the laser sits LASER_OFFSET_X ahead, the circle (2, 0, r 0.2) is dead ahead.
    expected = 2.0 - LASER_OFFSET_X - 0.2
    assert abs(float(ranges.min()) - expected) < 0.1
    assert abs(float(ranges[np.argmin(np.abs(angles))]) - expected) < 0.1
    # The wall y = -2 is seen straight to the right at 2 m: line obstacles are ray-cast too.
    assert abs(float(ranges[np.argmin(np.abs(angles + math.pi / 2))]) - 2.0) < 0.1


def test_lidar_distance_follows_the_obstacle():
    for d in (1.0, 4.0):
        world = World("one", circles=[[d, 0.0, 0.3]], segments=np.zeros((0, 4)), start=Pose2D(0, 0, 0),
                      goal=(d + 2, 0))
        ranges = irsim_first_scan(world, beams=181)["ranges"]
        assert abs(float(ranges.min()) - (d - LASER_OFFSET_X - 0.3)) < 0.1
