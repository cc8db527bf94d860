"""Behaviour cloning of planner parameters: the replay is exact, and CMA-ES finds the demonstrator's set."""

import numpy as np
import pytest

from appl.datasets.interaction import SegmentRecorder
from appl.episode.runner import EpisodeConfig, Simulation
from appl.humans.record import record_tick
from appl.learners.bc import CMAConfig, bc_loss, clone_parameters
from appl.nav.params import APPL_SPACE, Param, ParamSpace
from appl.world.courses import make_course


def planner_demonstration(theta, seconds=8.0, seed=0):
    """A demonstration made by the navigation stack itself with parameters theta."""
    w = make_course(["open"], seed=0)
    sim = Simulation(w, seed, EpisodeConfig(time_limit=seconds))
    sim.set_params(theta)
    rec = SegmentRecorder("demonstration", {"nav_bounds": list(w.bounds)})
    while not sim.done:
        record_tick(sim, rec, w.goal)  # move_base drives
    return rec.segment()


def test_replay_of_the_planner_itself_has_zero_loss():
    theta = APPL_SPACE.validate({"max_vel_x": 1.0, "max_vel_theta": 2.0}, "raise")
    seg = planner_demonstration(theta)
    assert bc_loss(seg, theta) == 0.0
    assert bc_loss(seg, APPL_SPACE.default) > 0.01


def test_cma_es_recovers_a_known_parameter_set():
    space = ParamSpace((Param("max_vel_x", 0.2, 2.0, 0.5), Param("max_vel_theta", 0.314, 3.14, 1.57)), name="two")
    target = np.array([1.2, 1.57])
    seg = planner_demonstration(APPL_SPACE.validate({"max_vel_x": 1.2}, "raise"), seconds=6.0)
    theta, loss, hist = clone_parameters(seg, space, CMAConfig(popsize=6, maxiter=8, workers=1, seed=0))
    assert hist[-1] <= hist[0] and loss < 0.02
    assert abs(theta[0] - target[0]) < 0.15


@pytest.mark.xdist_group("ray")  # one local Ray cluster at a time
def test_ray_backend_gives_the_local_result():
    ray = pytest.importorskip("ray")
    seg = planner_demonstration(APPL_SPACE.validate({"max_vel_x": 1.0}, "raise"), seconds=3.0)
    space = ParamSpace((Param("max_vel_x", 0.2, 2.0, 0.5),), name="one")
    local = clone_parameters(seg, space, CMAConfig(popsize=4, maxiter=2, workers=1, seed=3))
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    try:
        remote = clone_parameters(seg, space, CMAConfig(popsize=4, maxiter=2, seed=3, backend="ray"))
    finally:
        ray.shutdown()
    assert np.allclose(local[0], remote[0]) and local[2] == remote[2]


def test_unknown_cma_backend_is_a_clear_error():
    seg = planner_demonstration(APPL_SPACE.default, seconds=1.0)
    with pytest.raises(ValueError, match="unknown CMA-ES backend"):
        clone_parameters(seg, APPL_SPACE, CMAConfig(backend="mpi"))
