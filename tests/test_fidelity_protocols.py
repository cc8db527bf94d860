"""The runner protocols of issue 19 (barn-timing, ros-jackal): start/goal, timer, contact, rows. No BARN needed."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import fake_barn

from appl.episode.runner import EpisodeConfig, Simulation, run_episode
from appl.eval.protocols import PROTOCOLS, EvalError, Protocol, apply_start_goal, episode_config, get_protocol
from appl.eval.runner import EXTRA_COLUMNS, evaluate, read_rows
from appl.policies.registry import parse_policy_arg
from appl.world.barn import load_barn_world, protocol_start_goal
from appl.world.world import Pose2D, World, WorldError


def test_runner_start_goal_conversion(tmp_path: Path) -> None:
    path = np.array([[1, 0], [2, 1], [3, 2]] + [[3, c] for c in range(3, 28)] + [[20, 29]], dtype=np.int64)
    root = fake_barn(tmp_path / "barn", path=path)
    w = load_barn_world(3, root)
    t = protocol_start_goal(w, "barn-timing")
    # x = -4.575 + 0.15 * 1 = -4.425, clamped to -3.9; y = 5.075 + 0 - 1
    assert (t.start.x, t.start.y, t.start.yaw) == pytest.approx((-3.9, 4.075, math.pi / 2))
    assert t.goal == pytest.approx((-4.575 + 0.15 * 20, 5.075 + 0.15 * 29 + 0.3))
    r = protocol_start_goal(w, "ros-jackal")
    assert (r.start.x, r.start.y) == pytest.approx((-4.425, 4.075))  # not clamped
    assert r.goal == pytest.approx((-4.575 + 3.0, 5.075 + 0.15 * 29 + 5.0))
    assert t.meta["start_goal"] == "barn-timing" and r.meta["start_goal"] == "ros-jackal"
    assert np.array_equal(t.circles, w.circles)
    # the world files' cylinders sit 0.15 m / 0.10 m above the runner's coordinates of the same cell
    assert w.reference_path[1] == pytest.approx((-4.425 + 0.15, 5.175))
    with pytest.raises(WorldError, match="not a BARN-format world"):
        protocol_start_goal(World("x", np.zeros((0, 3)), np.zeros((0, 4)), Pose2D(0, 0), (1, 1)), "ros-jackal")
    with pytest.raises(WorldError, match="unknown runner start/goal"):
        protocol_start_goal(w, "nope")


def test_existing_protocols_records_unchanged() -> None:
    for name in ("barn-challenge", "applr-paper", "physical-course"):
        d = PROTOCOLS[name].to_dict()
        assert not {"contact", "start_timer_radius", "reconfigure_on_update"} & set(d)
        assert Protocol.from_dict(d) == PROTOCOLS[name]
        cfg = episode_config(PROTOCOLS[name])
        assert cfg.contact == "end" and cfg.start_timer_radius is None and not cfg.reconfigure_on_update
    bt, rj = get_protocol("barn-timing"), get_protocol("ros-jackal")
    assert Protocol.from_dict(bt.to_dict()) == bt and Protocol.from_dict(rj.to_dict()) == rj
    assert (bt.time_limit, bt.goal_radius, bt.start_timer_radius, bt.contact) == (50.0, 0.387, 0.316, "block")
    assert (rj.time_limit, rj.success_y, rj.policy_period, rj.reconfigure_on_update) == (113.0, 11.0, 1.13, True)
    with pytest.raises(EvalError, match="contact must be one of"):
        Protocol("x", "gen:1", contact="bounce")
    with pytest.raises(EvalError, match="start_timer_radius"):
        Protocol("x", "gen:1", start_timer_radius=-1.0)


def _open_world(obstacle_y: float | None = None) -> World:
    circles = np.array([[0.0, obstacle_y, 0.2]]) if obstacle_y is not None else np.zeros((0, 3))
    return World("t", circles, np.array([[-3.0, -1.0, -3.0, 12.0]]), Pose2D(0.0, 0.0, math.pi / 2), (0.0, 10.0))


def test_movement_start_timer_restarts_near_the_start() -> None:
    cfg = EpisodeConfig(time_limit=5.0, start_timer_radius=0.316)
    sim = Simulation(_open_world(), 0, cfg)
    for _ in range(40):  # 2 s of rotation in place at the start: the clock keeps restarting
        sim.tick(command=(0.0, 1.0))
    assert sim.stats.timer_start == pytest.approx(2.0, abs=0.011)
    while not sim.done:
        sim.tick(command=(0.5, 0.0))
    res = sim.result()
    assert res.outcome == "timeout" and res.time == 5.0
    st = res.stats
    # 5 s on the clock after it last restarted, which was when the robot passed 0.316 m
    assert st.sim_end - st.timer_start == pytest.approx(5.0, abs=0.011)
    assert 2.0 + 0.316 / 0.5 - 0.1 < st.timer_start < 2.0 + 0.316 / 0.5 + 0.2
    near = [t for t, x, y in st.start_trace if math.hypot(x, y) <= 0.316]
    assert max(near) <= st.timer_start < max(near) + 0.1 + 1e-9  # recomputable from the trace (10 Hz)
    # without the option the clock starts at 0 and the limit applies to the simulated time
    sim2 = Simulation(_open_world(), 0, EpisodeConfig(time_limit=5.0))
    while not sim2.done:
        sim2.tick(command=(0.0, 1.0))
    assert sim2.result().time == 5.0 and sim2.stats.timer_start == 0.0
    assert sim2.stats.sim_end == pytest.approx(5.0, abs=0.011)


def test_movement_start_timer_has_a_simulated_time_cap() -> None:
    sim = Simulation(_open_world(), 0, EpisodeConfig(time_limit=2.0, start_timer_radius=0.3, max_sim_time=3.0))
    while not sim.done:
        sim.tick(command=(0.0, 1.0))
    assert sim.result().outcome == "timeout" and sim.stats.sim_end == pytest.approx(3.0, abs=0.011)


def test_blocking_contact_stalls_instead_of_ending_the_trial() -> None:
    world = _open_world(obstacle_y=1.0)
    ended = Simulation(world, 0, EpisodeConfig(time_limit=6.0, contact="end"))
    while not ended.done:
        ended.tick(command=(0.5, 0.0))
    assert ended.result().outcome == "collision"
    sim = Simulation(world, 0, EpisodeConfig(time_limit=6.0, contact="block"))
    hl, hw = sim.cfg.jackal.length / 2, sim.cfg.jackal.width / 2
    clear = []
    while not sim.done:
        sim.tick(command=(0.5, 0.0))
        s = sim.robot.state
        clear.append(sim.geometry.clearance(s.x, s.y, s.yaw, hl, hw, 0.05))
    res = sim.result()
    assert res.outcome == "timeout"
    assert min(clear) >= 0.0  # never inside the cylinder
    assert res.stats.contact > 3.0  # pressed against it for most of the trial
    # it got to the cylinder: the front (0.21 m ahead of the centre) touches its surface at y = 0.8
    assert sim.robot.state.y == pytest.approx(0.8 - 0.21, abs=0.03)
    with pytest.raises(ValueError, match="contact must be"):
        EpisodeConfig(contact="bounce")


def test_blocking_contact_slides_along_an_oblique_obstacle() -> None:
    # a cylinder slightly to the right of the heading: the pushed base slides past its left side
    world = World("s", np.array([[0.25, 1.0, 0.2]]), np.zeros((0, 4)), Pose2D(0.0, 0.0, math.pi / 2), (0.0, 10.0))
    sim = Simulation(world, 0, EpisodeConfig(time_limit=8.0, contact="block"))
    while not sim.done:
        sim.tick(command=(0.5, 0.0))
    assert sim.stats.contact > 0.0
    assert sim.robot.state.y > 1.5  # got past it
    assert sim.robot.state.x < 0.0  # pushed to the left while sliding


def test_reconfigure_callbacks_reset_only_reached_goal() -> None:
    sim = Simulation(_open_world(), 0, EpisodeConfig(reconfigure_on_update=True))
    tp = sim.nav.tp
    tp.flags[:] = [1, 0, 1, 0, 1]
    tp.fstate[:5] = [1.0, 2.0, 3.0, 4.0, 5.0]
    tp.reached_goal = True
    tp.rotating_to_goal = True
    sim.set_params(sim.nav.theta)
    assert not tp.reached_goal
    assert tp.flags.tolist() == [1, 0, 1, 0, 1] and tp.fstate[:5].tolist() == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert tp.rotating_to_goal


def test_ros_jackal_sets_parameters_once_per_step(tmp_path: Path) -> None:
    root = fake_barn(tmp_path / "barn")
    proto = get_protocol("ros-jackal")
    w = apply_start_goal([load_barn_world(3, root)], proto)[0]
    res = run_episode(w, None, 0, episode_config(proto))
    assert res.outcome == "success"
    assert res.log["y"][-1] < 11.0 <= w.goal[1]  # the finish line, not the goal
    n = len(res.log["theta_t"])
    assert n == math.floor(res.time / 1.13 - 1e-9) + 1
    assert np.diff(res.log["theta_t"]) == pytest.approx(1.13, abs=0.051)


@pytest.mark.parametrize("name", ["barn-timing", "ros-jackal"])
def test_evaluate_runner_protocol_rows(tmp_path: Path, name: str) -> None:
    root = fake_barn(tmp_path / "barn")
    run = evaluate([parse_policy_arg("default")], name, worlds_spec="barn:3", workers=1, out_dir=tmp_path / "run",
                   barn_root=root, progress=False)
    header = next(csv.reader(open(run / "rows.csv")))
    assert header[-len(EXTRA_COLUMNS):] == list(EXTRA_COLUMNS)
    (row,) = read_rows(run / "rows.csv").rows
    assert row["outcome"] == "success"
    if name == "barn-timing":
        # 5.65 m at 0.5 m/s with the clock started 0.316 m out: the timer, not the simulated time
        assert row["move_start"] > 0.5 and row["time"] == pytest.approx(row["sim_end"] - row["move_start"], abs=0.02)
        trace = [tuple(map(float, p.split(","))) for p in row["start_trace"].split(";")]
        start = protocol_start_goal(load_barn_world(3, root), name).start
        near = [t for t, x, y in trace if math.hypot(x - start.x, y - start.y) <= 0.316]
        assert max(near) <= row["move_start"] < max(near) + 0.1 + 1e-9
        assert 9.5 < row["time"] < 12.5
    else:
        assert row["move_start"] == 0.0 and row["time"] == pytest.approx(row["sim_end"], abs=0.02)
    with pytest.raises(EvalError, match="computes its own"):
        evaluate([parse_policy_arg("default")], name, worlds_spec="barn:3@applr", workers=1,
                 out_dir=tmp_path / "bad", barn_root=root, progress=False)
    with pytest.raises(EvalError, match="not a BARN-format world"):
        evaluate([parse_policy_arg("default")], name, worlds_spec="course:appld", workers=1,
                 out_dir=tmp_path / "bad2", progress=False)


def _fidelity_script():
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "fidelity.py"
    spec = importlib.util.spec_from_file_location("fidelity_benchmark", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fidelity_script_settings_and_summary() -> None:
    f = _fidelity_script()
    changes = f._parse_set(["planner.meter_scoring_effective=True", "episode.contact=end", "jackal.motion_noise_v=0"])
    cfg = f.episode_config_for("barn-timing", changes)
    assert cfg.nav.planner.meter_scoring_effective is True and cfg.contact == "end"
    assert cfg.jackal.motion_noise_v == 0 and cfg.start_timer_radius == 0.316
    with pytest.raises(SystemExit, match="SECTION.FIELD=VALUE"):
        f._parse_set(["meter_scoring=1"])
    with pytest.raises(SystemExit, match="has no field"):
        f.episode_config_for("ros-jackal", f._parse_set(["planner.nope=1"]))
    assert f.failure_kind("timeout", 50.0, 30.0, 0.0, False) == "rotation"
    assert f.failure_kind("timeout", 50.0, 10.0, 30.0, False) == "contact"
    assert f.failure_kind("timeout", 50.0, 10.0, 0.0, True) == "aborted"
    assert f.failure_kind("success", 20.0, 15.0, 0.0, False) == "success"
    rows = [{"index": i, "outcome": "success" if i % 4 else "timeout", "kind": "success" if i % 4 else "rotation",
             "time": 10.0 if i % 4 else 50.0, "trial_time": 10.0 if i % 4 else 50.0, "sim_end": 10.0,
             "rotating": 1.0, "contact": 0.0} for i in range(100)]
    s = f.summarize(rows, "barn-timing")
    assert s["success"] == 0.75 and s["mean_time"] == 20.0 and s["mean_success_time"] == 10.0
    assert s["rotation_share_of_failures"] == 1.0 and s["failure_kinds"] == {"rotation": 25}
    assert list(s["blocks"]) == ["0-49", "50-99"] and s["blocks"]["0-49"]["success"] == 0.74
