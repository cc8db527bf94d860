"""Navigation stack: costmap inflation, footprint check, MapGrid, navfn, TrajectoryPlanner, move_base."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from appl.nav.costmap import Costmap2D, CostmapConfig, cell_distance, inflation_kernel, pad_footprint, polygon_radii
from appl.nav.navfn import POT_HIGH, navfn_plan, work_arrays
from appl.nav.params import APPL_SPACE
from appl.nav.trajectory_planner import (
    PlannerParams,
    TrajectoryPlanner,
    TrajectoryPlannerConfig,
    footprint_cost,
    map_grid,
)

JACKAL_FP = np.array([[-0.21, -0.165], [-0.21, 0.165], [0.21, 0.165], [0.21, -0.165]])
PADDED = pad_footprint(JACKAL_FP, 0.1)
NO_SAT = np.zeros((2, 1, 1), dtype=np.int32)


def test_padded_footprint_radii():
    ins, circ = polygon_radii(PADDED)
    assert ins == pytest.approx(0.265)
    assert circ == pytest.approx(math.hypot(0.31, 0.265))
    assert np.allclose(np.abs(PADDED), [[0.31, 0.265]] * 4)


def test_cell_distance_floating_point():
    assert cell_distance(0.30, 0.05) == 6  # 0.30 / 0.05 = 5.999999999999999 -> ceil 6


def test_inflation_kernel_matches_formula_and_reference_table():
    k = inflation_kernel(0.30, 0.05, 0.265, 10.0)
    r = 6
    assert k.shape == (13, 13)
    table = {(0, 0): 254, (5, 1): 253, (5, 2): 241, (4, 4): 210, (5, 3): 193, (6, 0): 177, (5, 4): 0, (6, 1): 0}
    for (dx, dy), cost in table.items():
        assert k[r + dx, r + dy] == cost, (dx, dy)
    # every entry follows floor(252 exp(-csf (d res - r_ins))) outside the inscribed radius
    for dx in range(-r, r + 1):
        for dy in range(-r, r + 1):
            d = math.hypot(dx, dy)
            if d > r:
                expect = 0
            elif d == 0:
                expect = 254
            elif d * 0.05 <= 0.265:
                expect = 253
            else:
                expect = int(252 * math.exp(-10.0 * (d * 0.05 - 0.265)))
            assert k[r + dx, r + dy] == expect


def test_small_inflation_radius_gives_pure_inscribed_band():
    k = inflation_kernel(0.1, 0.05, 0.265, 10.0)
    vals = set(np.unique(k)) - {0}
    assert vals == {253, 254}


def _costmap_with_lethal(cells, n=100, inflation=0.3):
    cm = Costmap2D(n, n, (0.0, 0.0), CostmapConfig(inflation_radius=inflation), PADDED, rolling=False)
    for c in cells:
        cm.obstacles[c] = 254
    cm.set_inflation_radius(inflation)
    return cm


def test_costmap_laser_update_marks_and_clears():
    cm = Costmap2D(100, 100, (0.0, 0.0), CostmapConfig(), PADDED, rolling=False)
    pose = np.array([1.0, 2.5, 0.0])
    cm.update(pose, (1.0, 2.5), np.array([3.0, 4.9]), np.array([2.5, 2.5]))
    assert cm.obstacles[60, 50] == 254  # 2 m away: marked
    assert cm.obstacles[98, 50] == 0  # 3.9 m away: beyond obstacle_range 2.5, not marked
    assert cm.costs[60, 50] == 254 and cm.costs[57, 50] == 253
    # the obstacle disappears: a beam through it clears it
    cm.update(pose, (1.0, 2.5), np.array([4.5]), np.array([2.5]))
    assert cm.obstacles[60, 50] == 0 and cm.costs[57, 50] == 0


def test_inflation_radius_change_reinflates():
    cm = _costmap_with_lethal([(50, 50)])
    assert cm.costs[56, 50] == 177
    cm.set_inflation_radius(0.5)
    assert cm.costs[56, 50] > 0 and cm.costs[59, 50] > 0
    cm.set_inflation_radius(0.1)
    assert cm.costs[56, 50] == 0 and cm.costs[52, 50] == 253


def test_footprint_check_perimeter_semantics():
    cm = _costmap_with_lethal([])
    c = cm.costs
    # lethal on the perimeter -> illegal
    c[:, :] = 0
    c[int((2.0 + 0.31) / 0.05), 50] = 254
    assert footprint_cost(c, 0.0, 0.0, 0.05, PADDED, 2.0, 2.525, 0.0, NO_SAT, 0) == -1.0
    # inscribed (253) on the perimeter is legal and is the footprint's cost
    c[:, :] = 0
    c[int((2.0 + 0.31) / 0.05), 50] = 253
    assert footprint_cost(c, 0.0, 0.0, 0.05, PADDED, 2.0, 2.525, 0.0, NO_SAT, 0) == 253.0
    # a lethal cell strictly inside the polygon, touching no edge, is not seen (as in CostmapModel)
    c[:, :] = 0
    c[40, 50] = 254
    assert footprint_cost(c, 0.0, 0.0, 0.05, PADDED, 2.0, 2.525, 0.0, NO_SAT, 0) == 0.0
    # off the map
    assert footprint_cost(c, 0.0, 0.0, 0.05, PADDED, 0.1, 2.5, 0.0, NO_SAT, 0) == -3.0


def test_map_grid_is_4_connected_bfs_around_obstacles():
    cm = _costmap_with_lethal([], n=40)
    c = cm.costs
    c[20, 0:30] = 254  # a wall with a gap at the top
    px = np.array([0.525])
    py = np.array([0.525])  # single seed at cell (10, 10)
    d = np.empty(c.shape, np.int32)
    qx = np.empty(c.size, np.int32)
    qy = np.empty(c.size, np.int32)
    within = np.zeros(c.shape, np.bool_)
    map_grid(c, px, py, 0.0, 0.0, 0.05, within, False, d, qx, qy)
    assert d[10, 10] == 0
    assert d[15, 12] == 5 + 2  # Manhattan in free space
    assert d[20, 5] == 40 * 40  # obstacle cell
    # the cell right behind the wall must go around through the gap at y >= 30
    assert d[21, 10] == (30 - 10) + (21 - 10) + (30 - 10)


def test_navfn_plans_around_a_wall_and_fails_when_enclosed():
    c = np.zeros((80, 80), np.uint8)
    c[40, 0:60] = 254
    plan = navfn_plan(c, (0.0, 0.0), 0.05, (1.0, 1.0), (3.0, 1.0))
    assert plan is not None
    assert np.allclose(plan[0], (1.0, 1.0), atol=0.06) and np.allclose(plan[-1], (3.0, 1.0))
    assert plan[:, 1].max() >= 3.0 - 1e-9  # it went around the wall, whose last cell row ends at y = 3
    # navfn writes origin + cell * res (a half-cell shift): the cell of a point is the rounded index
    cells = (np.round(plan[:-1, 0] / 0.05).astype(int), np.round(plan[:-1, 1] / 0.05).astype(int))
    assert (c[cells] < 253).all()
    c[:, :] = 0
    c[30:51, 30] = 254
    c[30:51, 50] = 254
    c[30, 30:51] = 254
    c[50, 30:51] = 254
    assert navfn_plan(c, (0.0, 0.0), 0.05, (0.5, 0.5), (2.0, 2.0)) is None


def test_navfn_reused_work_arrays_plan_like_fresh_ones():
    """The potential and pending arrays kept between plans are restored after each plan (also a failed one), so
    a sequence of plans on changing maps equals planning each with fresh arrays."""
    rng = np.random.default_rng(3)
    work = work_arrays(90 * 70)
    for _ in range(25):
        c = np.zeros((90, 70), np.uint8)
        for _k in range(int(rng.integers(0, 25))):
            x, y, r = int(rng.integers(0, 90)), int(rng.integers(0, 70)), int(rng.integers(1, 9))
            c[max(0, x - r):x + r, max(0, y - r):y + r] = rng.choice([254, 253, 180, 60, 255])
        s, g = tuple(rng.uniform(0.1, 3.4, 2)), tuple(rng.uniform(0.1, 3.4, 2))
        fresh = navfn_plan(c, (0.0, 0.0), 0.05, s, g)
        reused = navfn_plan(c, (0.0, 0.0), 0.05, s, g, work=work)
        assert (fresh is None) == (reused is None)
        if fresh is not None:
            assert np.array_equal(fresh, reused)
        assert (work[0] == np.float32(POT_HIGH)).all() and not work[1].any()


def _planner_scene(lethal_cells=(), v=0.0, w=0.0, params=None):
    cm = _costmap_with_lethal(list(lethal_cells), n=200)
    tp = TrajectoryPlanner(TrajectoryPlannerConfig(), PADDED, params or PlannerParams())
    plan = np.c_[np.full(200, 5.0), np.linspace(2.0, 9.9, 200)]  # straight up along x = 5
    tp.set_plan(plan, math.pi / 2)
    pose = np.array([5.0, 2.0, math.pi / 2])
    return cm, tp, pose, (v, w)


def test_clear_corridor_full_speed_ahead():
    cm, tp, pose, vel = _planner_scene(v=0.5)
    ok, v, w = tp.compute_velocity(cm, pose, vel)
    assert ok and v == pytest.approx(0.5) and abs(w) < 1e-9


def test_acceleration_window_from_rest():
    cm, tp, pose, vel = _planner_scene(v=0.0)
    ok, v, w = tp.compute_velocity(cm, pose, vel)
    assert ok and v == pytest.approx(0.5)  # acc 10 m/s^2 * 0.05 s = 0.5 m/s reachable in one cycle
    cm, tp, pose, vel = _planner_scene(v=0.0, params=PlannerParams(max_vel_x=2.0))
    ok, v, w = tp.compute_velocity(cm, pose, vel)
    assert ok and v == pytest.approx(0.5)  # window caps it at v + acc * sim_period


def test_wall_ahead_slows_then_turns_or_escapes():
    wall = [(x, 56) for x in range(60, 141)]  # wall 0.8 m ahead, across the way
    cm, tp, pose, vel = _planner_scene(lethal_cells=wall, v=0.5)
    ok, v, w = tp.compute_velocity(cm, pose, vel)
    assert ok and (v < 0.5 or abs(w) > 0.1)  # no full speed into the wall
    wall = [(x, 49) for x in range(60, 141)]  # wall 0.45 m ahead: every forward rollout hits it
    cm, tp, pose, vel = _planner_scene(lethal_cells=wall, v=0.0)
    ok, v, w = tp.compute_velocity(cm, pose, vel)
    assert (not ok and v == 0 and w == 0) or v <= 0  # rotate in place, back up, or report failure
    if ok:
        assert v < 0 or abs(w) >= tp.cfg.min_in_place_vel_theta - 1e-9


@settings(max_examples=40, deadline=None)
@given(action=st.lists(st.floats(-1, 1), min_size=8, max_size=8), v0=st.floats(-0.5, 2.0), w0=st.floats(-3, 3),
       n_obst=st.integers(0, 30), seed=st.integers(0, 1000))
def test_commands_never_exceed_active_limits(action, v0, w0, n_obst, seed):
    theta = APPL_SPACE.denormalize(np.array(action))
    p = dict(zip(APPL_SPACE.names, theta))
    params = PlannerParams(p["max_vel_x"], p["max_vel_theta"], int(p["vx_samples"]), int(p["vtheta_samples"]),
                           p["occdist_scale"], p["pdist_scale"], p["gdist_scale"])
    rng = np.random.default_rng(seed)
    cells = [tuple(c) for c in rng.integers(60, 140, size=(n_obst, 2))]
    cm, tp, pose, _ = _planner_scene(lethal_cells=cells, v=v0, w=w0, params=params)
    cm.set_inflation_radius(p["inflation_radius"])
    ok, v, w = tp.compute_velocity(cm, pose, (v0, w0))
    cfg = tp.cfg
    assert cfg.escape_vel - 1e-9 <= v <= max(p["max_vel_x"], cfg.min_vel_x) + 1e-9
    assert abs(w) <= max(p["max_vel_theta"], cfg.min_in_place_vel_theta) + 1e-9
    if not ok:
        assert v == 0 and w == 0


def test_lowered_max_vel_x_descends_like_ros_when_limits_are_not_enforced():
    cfg = TrajectoryPlannerConfig(enforce_velocity_limits=False)
    cm = _costmap_with_lethal([], n=200)
    tp = TrajectoryPlanner(cfg, PADDED, PlannerParams(max_vel_x=1.1))
    tp.set_plan(np.c_[np.full(200, 5.0), np.linspace(2.0, 9.9, 200)], math.pi / 2)
    ok, v, w = tp.compute_velocity(cm, np.array([5.0, 2.0, math.pi / 2]), (2.0, 0.0))
    assert ok and v == pytest.approx(1.5)  # window [v - acc * dt, max_vel_x] runs downward from 1.5
    cm, tp, pose, _ = _planner_scene(v=2.0, params=PlannerParams(max_vel_x=1.1))
    ok, v, w = tp.compute_velocity(cm, pose, (2.0, 0.0))
    assert ok and v == pytest.approx(1.1)  # default: clamped to the active limit


@pytest.mark.parametrize("rolling", [False, True])
def test_incremental_inflation_equals_full_reinflation(rolling):
    from appl.nav.costmap import _inflate

    rng = np.random.default_rng(0)
    cm = Costmap2D(120, 120, (0.0, 0.0), CostmapConfig(), PADDED, rolling=rolling)
    for _ in range(40):
        x, y = rng.uniform(2, 4, 2)
        ang = rng.uniform(-np.pi, np.pi, 200)
        r = rng.uniform(0.3, 3.5, 200)
        cm.update(np.array([x, y, 0.0]), (x, y), x + r * np.cos(ang), y + r * np.sin(ang))
    full = np.zeros_like(cm.costs)
    _inflate(cm.obstacles, full, cm.kernel, 0, cm.nx, 0, cm.ny)
    assert np.array_equal(cm.costs, full)


def test_three_angular_samples_turn_forward_one_way_only_like_ros():
    # ROS pairs forward speeds with omega_min + j * d_omega, j < vtheta_samples - 1, never with omega_max: with 3
    # samples and a symmetric window the forward arcs turn right only (why the appld8-vt4 box exists)
    def command(vtheta_samples):
        cm, tp, _, vel = _planner_scene(v=0.5, params=PlannerParams(vtheta_samples=vtheta_samples))
        pose = np.array([5.0, 2.0, math.pi / 2 - 0.4])  # pointing right of the plan: the fix is a left turn
        return tp.compute_velocity(cm, pose, vel)

    ok, v, w = command(3)
    assert ok and not (v > 0 and w > 1e-9)
    ok, v, w = command(4)
    assert ok and v > 0 and w > 1e-9
