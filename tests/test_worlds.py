"""Tests of the world sources: BARN, the generator, courses, ROS maps, world files, validation and the registry."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import fake_barn
from hypothesis import given, settings
from hypothesis import strategies as st

from appl.world import (
    Pose2D,
    World,
    WorldError,
    check_world,
    generate_world,
    load_barn_world,
    load_course,
    load_ros_map,
    load_world_file,
    make_course,
    resolve_worlds,
    save_world,
)
from appl.world.barn import (
    BARN_TEST_IDS,
    BARN_TRAIN_IDS,
    barn_optimal_time,
    find_barn_root,
    path_length,
    world_from_grid,
)
from appl.world.courses import COURSES, KINDS, region_at, time_in_regions
from appl.world.generator import generate_grid
from appl.world.mapfile import save_ros_map
from appl.world.registry import list_world_sources
from appl.world.validate import clearance, rasterize


@pytest.fixture(scope="module")
def barn_root(barn_dir: Path) -> Path:
    return barn_dir  # the real dataset when present, else the generated fixture (tests/conftest.py)


def has_circle(world: World, x: float, y: float, r: float = 0.075, tol: float = 1e-6) -> bool:
    c = world.circles
    return bool(np.any((np.abs(c[:, 0] - x) < tol) & (np.abs(c[:, 1] - y) < tol) & (np.abs(c[:, 2] - r) < tol)))


# ---------------------------------------------------------------- BARN


def test_barn_cylinders_at_their_cells(barn_root: Path) -> None:
    grid = np.load(barn_root / "grid_files" / "grid_0.npy")
    world = load_barn_world(0, barn_root)
    assert grid[1, 1] == 1 and has_circle(world, -4.425 + 0.15 * 1, 5.175 + 0.15 * 1)
    for r, c in np.argwhere(grid == 0)[:50]:
        assert not has_circle(world, -4.425 + 0.15 * r, 5.175 + 0.15 * c)
    for c in range(30):  # rows 0 and 29 are the corridor's side walls
        assert has_circle(world, -4.425, 5.175 + 0.15 * c)
        assert has_circle(world, -0.075, 5.175 + 0.15 * c)


def test_barn_buried_cells_have_no_cylinder(barn_root: Path) -> None:
    for index in range(300):
        grid = np.load(barn_root / "grid_files" / f"grid_{index}.npy")
        inner = np.ones((28, 28), dtype=bool)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                inner &= grid[1 + dr:29 + dr, 1 + dc:29 + dc] == 1
        if inner.any():
            r, c = np.argwhere(inner)[0] + 1
            world = load_barn_world(index, barn_root)
            assert not has_circle(world, -4.425 + 0.15 * r, 5.175 + 0.15 * c)
            assert has_circle(world, -4.425 + 0.15 * (r - 1), 5.175 + 0.15 * (c - 1)) or grid[r - 1, c - 1] == 1
            expected = 30 + 66 + int(grid.sum()) - int(inner.sum())
            assert len(world.circles) == expected
            return
    pytest.skip("no BARN world with a buried cell")


def test_barn_enclosure_exact_positions(barn_root: Path) -> None:
    world = load_barn_world(7, barn_root)
    back = world.circles[np.abs(world.circles[:, 1] - 0.075) < 1e-9]
    assert len(back) == 30 and np.allclose(np.sort(back[:, 0]), -4.425 + 0.15 * np.arange(30), atol=1e-9)
    for x in (-0.075, -4.425):
        c = world.circles
        side = c[(np.abs(c[:, 0] - x) < 1e-9) & (c[:, 1] > 0.1) & (c[:, 1] < 5.1)]
        assert len(side) == 33 and np.allclose(np.sort(side[:, 1]), 0.225 + 0.15 * np.arange(33), atol=1e-9)
    assert has_circle(world, -0.075, 5.025) and has_circle(world, -4.425, 0.225)
    assert len(world.segments) == 0


def test_barn_start_goal_reference_and_meta(barn_root: Path) -> None:
    path = np.load(barn_root / "path_files" / "path_12.npy")
    world = load_barn_world(12, barn_root)
    assert world.name == "barn:12"
    assert (world.start.x, world.start.y, world.start.yaw) == (-2.25, 3.0, math.pi / 2)
    assert world.goal == (-2.25, 13.0)
    ref = world.reference_path
    assert ref is not None and len(ref) == len(path) + 2
    assert np.allclose(ref[1], [-4.425 + 0.15 * path[0, 0], 5.175 + 0.15 * path[0, 1]])
    assert barn_optimal_time(world) == pytest.approx(path_length(ref) / 2.0)
    assert world.meta["source"] == "barn" and world.meta["index"] == 12 and world.meta["split"] == "train"
    assert len(world.meta["metrics"]) == 5 and all(isinstance(v, float) for v in world.meta["metrics"])
    applr = load_barn_world(0, barn_root, start_goal="applr")
    first = np.load(barn_root / "path_files" / "path_0.npy")[0]
    last = np.load(barn_root / "path_files" / "path_0.npy")[-1]
    assert applr.start.x == pytest.approx(-4.425 + 0.15 * first[0])
    assert applr.start.y == pytest.approx(5.175 + 0.15 * first[1] - 1.0)
    assert applr.goal == pytest.approx((-4.425 + 0.15 * last[0], 5.175 + 0.15 * last[1] + 5.0))
    assert applr.meta["split"] == "test"


def test_barn_worlds_are_solvable(barn_root: Path) -> None:
    for index in (0, 50, 150, 299):
        for mode in ("challenge", "applr"):
            check_world(load_barn_world(index, barn_root, mode))  # raises WorldError when start and goal disconnect


def test_barn_all_resolves_every_world(barn_root: Path) -> None:
    worlds = resolve_worlds("barn:all", barn_root)
    assert [w.meta["index"] for w in worlds] == list(range(300))
    assert len(resolve_worlds("barn:test@applr", barn_root)) == 50
    assert resolve_worlds("barn:test@applr", barn_root)[0].meta["start_goal"] == "applr"
    assert [w.meta["index"] for w in resolve_worlds("barn:0-9", barn_root)] == list(range(10))
    # every third world, the 100-world subset of the APPLI write-up
    assert [w.meta["index"] for w in resolve_worlds("barn:0-297/3@applr", barn_root)] == list(range(0, 298, 3))
    assert [w.meta["index"] for w in resolve_worlds("barn:1,5,7", barn_root)] == [1, 5, 7]
    assert [w.meta["index"] for w in resolve_worlds("barn:2,10-12", barn_root)] == [2, 10, 11, 12]
    assert {w.meta["split"] for w in resolve_worlds("barn:train", barn_root)} == {"train"}


def test_barn_ros_map_matches(barn_root: Path) -> None:
    yaml_file = barn_root / "map_files" / "yaml_0.yaml"
    if not yaml_file.exists():
        pytest.skip("no BARN map files")
    with pytest.raises(WorldError, match="appl_start"):
        load_ros_map(yaml_file)
    world = load_ros_map(yaml_file, Pose2D(-2.25, 3.0, math.pi / 2), (-2.25, 13.0))
    assert len(world.segments) > 0
    check_world(world)


def test_split_sizes() -> None:
    assert len(BARN_TEST_IDS) == 50 and len(BARN_TRAIN_IDS) == 250
    assert not set(BARN_TEST_IDS) & set(BARN_TRAIN_IDS)
    assert sorted(BARN_TEST_IDS + BARN_TRAIN_IDS) == list(range(300))
    assert all(isinstance(i, int) for i in BARN_TEST_IDS + BARN_TRAIN_IDS)


def test_barn_bad_index_and_files(tmp_path: Path) -> None:
    root = fake_barn(tmp_path / "barn")
    assert load_barn_world(3, root).meta["index"] == 3
    assert "metrics" not in load_barn_world(3, root).meta
    for bad in (-1, 300, 1.5, "3"):
        with pytest.raises(WorldError, match="0..299"):
            load_barn_world(bad, root)  # type: ignore[arg-type]
    with pytest.raises(WorldError, match="grid_4.npy is missing"):
        load_barn_world(4, root)
    for spec, why in (("barn:0-9/0", "step must be >= 1"), ("barn:5/2", "needs a range"),
                      ("barn:0,3,...,297", "must be an integer, got '...'")):
        with pytest.raises(WorldError, match=re.escape(why)):
            resolve_worlds(spec, root)
    fake_barn(root, 5, grid=np.zeros((29, 30), dtype=np.int64))
    with pytest.raises(WorldError, match=r"grid_5\.npy has shape \(29, 30\)"):
        load_barn_world(5, root)
    fake_barn(root, 6, grid=np.zeros((30, 30), dtype=np.float64))
    with pytest.raises(WorldError, match="grid_6.npy"):
        load_barn_world(6, root)
    fake_barn(root, 8, path=np.zeros((5, 3), dtype=np.int64))
    with pytest.raises(WorldError, match="path_8.npy"):
        load_barn_world(8, root)
    (root / "metrics_files").mkdir()
    np.save(root / "metrics_files" / "metrics_3.npy", np.zeros(4))
    with pytest.raises(WorldError, match="metrics_3.npy"):
        load_barn_world(3, root)


def test_missing_barn_folder_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("APPL_BARN_DIR", str(empty))
    with pytest.raises(WorldError) as err:
        find_barn_root()
    assert str(empty) in str(err.value) and "APPL_BARN_DIR" in str(err.value) and "--barn" in str(err.value)
    with pytest.raises(WorldError, match="APPL_BARN_DIR"):
        resolve_worlds("barn:0")
    good = fake_barn(tmp_path / "good")
    assert find_barn_root(good) == good.resolve()  # the explicit root beats the environment
    assert resolve_worlds("barn:3", barn_root=good)[0].name == "barn:3"
    monkeypatch.setenv("APPL_BARN_DIR", str(good))
    missing = tmp_path / "nowhere"
    with pytest.raises(WorldError) as err:
        find_barn_root(missing)
    assert str(missing) in str(err.value) and str(good) not in str(err.value)
    assert find_barn_root() == good.resolve()


# ---------------------------------------------------------------- generator


def test_generator_is_deterministic() -> None:
    g1, p1 = generate_grid(7)
    g2, p2 = generate_grid(7)
    assert g1.shape == (30, 30) and g1.dtype == np.int64 and p1.dtype == np.int64 and p1.shape[1] == 2
    assert np.array_equal(g1, g2) and np.array_equal(p1, p2)
    g3, _ = generate_grid(8)
    assert not np.array_equal(g1, g3)
    assert not np.array_equal(generate_grid(7, fill=0.3)[0], g1)
    w1, w2 = generate_world(7), generate_world(7)
    assert np.array_equal(w1.circles, w2.circles) and w1.name == "gen:7"
    assert w1.meta == {"source": "generator", "seed": 7, "fill": 0.2, "passes": 3, "start_goal": "challenge"}


@settings(max_examples=10, deadline=None, database=None)
@given(seed=st.integers(0, 10**6), fill=st.sampled_from([0.15, 0.2, 0.25, 0.3]), passes=st.sampled_from([2, 3, 4]))
def test_generated_worlds_are_solvable(seed: int, fill: float, passes: int) -> None:
    grid, path = generate_grid(seed, fill, passes)
    assert grid[0].all() and grid[29].all()
    assert path[0, 1] == 0 and path[-1, 1] == 29
    assert not grid[path[:, 0], path[:, 1]].any()
    steps = np.diff(path, axis=0)
    assert np.abs(steps).max() == 1 and np.all(np.abs(steps).sum(axis=1) > 0)
    angles = np.arctan2(steps[:, 1], steps[:, 0])
    turns = np.abs((np.diff(angles) + np.pi) % (2 * np.pi) - np.pi)
    assert np.all(turns <= np.pi / 4 + 1e-9)
    world = world_from_grid(grid, path, "g", "challenge")
    check_world(world)
    check_world(world_from_grid(grid, path, "g", "applr"))


def test_generator_validation() -> None:
    for fill in (0.0, 0.6, -0.1, 1.0):
        with pytest.raises(WorldError, match="fill"):
            generate_grid(0, fill=fill)
    for passes in (-1, 11, 2.5):
        with pytest.raises(WorldError, match="passes"):
            generate_grid(0, passes=passes)  # type: ignore[arg-type]


# ---------------------------------------------------------------- courses


def region_cells(world: World, res: float = 0.05) -> np.ndarray:
    """How many region polygons contain each point of an offset sample grid."""
    from appl.world.courses import _inside

    xmin, ymin, xmax, ymax = world.bounds
    xs, ys = np.meshgrid(np.arange(xmin + 0.0123, xmax, res), np.arange(ymin + 0.0171, ymax, res))
    return sum(_inside(r["polygon"], xs, ys).astype(int) for r in world.meta["regions"])


@pytest.mark.parametrize("name", list(COURSES))
def test_courses_are_solvable_and_do_not_overlap(name: str) -> None:
    world = load_course(name)
    check_world(world)
    check_world(world, robot_radius=0.3)  # margin above the planner's 0.265 m
    assert region_cells(world).max() == 1
    assert [r["kind"] for r in world.meta["regions"]] == [k.split(":")[0] for k in COURSES[name]]
    assert region_at(world, world.start.x, world.start.y) == COURSES[name][0]
    assert region_at(world, *world.goal) == COURSES[name][-1]
    assert all(region_at(world, x, y) is not None for x, y in world.reference_path)
    assert region_at(world, world.bounds[0] - 5, world.bounds[1] - 5) is None


def test_course_contents() -> None:
    assert {"open", "corridor", "gap", "curve"} <= set(COURSES["appld"])
    assert sorted(COURSES["appli-train"]) == sorted(COURSES["appli-unseen"])
    assert COURSES["appli-train"] != COURSES["appli-unseen"]
    assert set(KINDS) - {"squeeze"} <= set(COURSES["all"])  # the squeeze (Env. 3's extra-narrow part) is in env3
    assert "squeeze" in COURSES["env3"]
    seeded = [make_course(["field"], seed=s).circles for s in (0, 0, 1)]
    assert np.array_equal(seeded[0], seeded[1]) and not np.array_equal(seeded[0], seeded[2])


def test_course_passages_have_the_stated_widths() -> None:
    corridor = make_course(["corridor"])
    assert clearance(corridor, 2.5, 0.0) == pytest.approx(0.45)
    gap = make_course(["gap"])
    check_world(gap, robot_radius=0.35)
    with pytest.raises(WorldError, match="cannot be reached"):
        check_world(gap, robot_radius=0.4)  # the 0.75 m gap stops a 0.8 m robot
    field = make_course(["field"], seed=4)
    c = field.circles
    gaps = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1]) - c[:, None, 2] - c[None, :, 2]
    assert len(c) >= 5 and gaps[~np.eye(len(c), dtype=bool)].min() >= 0.7 - 1e-6


def test_course_errors() -> None:
    with pytest.raises(WorldError, match="overlaps itself"):
        make_course(["open", "uturn", "open"])
    with pytest.raises(WorldError, match="known kinds: open, corridor"):
        make_course(["open", "stairs"])
    with pytest.raises(WorldError, match="known courses: appld"):
        load_course("nope")
    with pytest.raises(WorldError):
        make_course([])
    four_lefts = ["curve:left"] * 4
    with pytest.raises(WorldError, match="overlaps"):
        make_course(["open", *four_lefts])


# ---------------------------------------------------------------- ROS maps


def box_world(blocked: bool = False) -> World:
    walls = [[-1, -1, 7, -1], [7, -1, 7, 7], [7, 7, -1, 7], [-1, 7, -1, -1]]
    if blocked:
        walls.append([-1, 3.0, 7, 3.0])
    return World("box", [[3.0, 1.5, 0.5]], walls, Pose2D(0.0, 0.0, 0.0), (5.0, 5.0))


def test_ros_map_round_trip(tmp_path: Path) -> None:
    world = box_world()
    image = save_ros_map(world, tmp_path / "box.yaml", resolution=0.05)
    assert image.read_bytes().startswith(b"P5")
    assert not [p for p in tmp_path.iterdir() if p.suffix == ".tmp"]
    loaded = load_ros_map(tmp_path / "box.yaml")
    assert loaded.start == world.start and loaded.goal == world.goal
    near = loaded.segments[np.hypot((loaded.segments[:, 0] + loaded.segments[:, 2]) / 2 - 3.0,
                                    (loaded.segments[:, 1] + loaded.segments[:, 3]) / 2 - 1.5) < 1.0]
    x0, x1 = near[:, [0, 2]].min(), near[:, [0, 2]].max()
    y0, y1 = near[:, [1, 3]].min(), near[:, [1, 3]].max()
    assert x0 < 3.0 < x1 and y0 < 1.5 < y1
    assert (x0, x1, y0, y1) == pytest.approx((2.5, 3.5, 1.0, 2.0), abs=0.06)
    check_world(loaded)
    blocked = box_world(blocked=True)
    save_ros_map(blocked, tmp_path / "blocked.yaml")
    for w in (blocked, load_ros_map(tmp_path / "blocked.yaml")):
        with pytest.raises(WorldError, match="cannot be reached"):
            check_world(w)
    assert resolve_worlds(str(tmp_path / "box.yaml"))[0].meta["source"] == "ros_map"


def test_ros_map_pgm_variants(tmp_path: Path) -> None:
    # 3 rows x 5 columns; the top row is occupied except the last pixel.
    (tmp_path / "a.pgm").write_text("P2\n# comment\n5 3\n255\n0 0 0 0 255\n255 255 255 255 255\n255 255 255 255 255\n")
    (tmp_path / "a.yaml").write_text("image: a.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\n"
                                     "occupied_thresh: 0.65\nfree_thresh: 0.196\nnegate: 0\n")
    world = load_ros_map(tmp_path / "a.yaml", Pose2D(1.25, 2.25), (3.25, 2.25))
    assert len(world.segments) == 4  # one merged 4-cell block: 2 long and 2 short edges
    assert world.segments[:, [0, 2]].min() == 1.0 and world.segments[:, [0, 2]].max() == 3.0
    assert world.segments[:, [1, 3]].min() == 3.0 and world.segments[:, [1, 3]].max() == 3.5
    big = np.full((3, 5), 65535, dtype=">u2")
    big[0, :4] = 0
    (tmp_path / "b.pgm").write_bytes(b"P5\n5 3\n65535\n" + big.tobytes())
    (tmp_path / "b.yaml").write_text("image: b.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0]\n"
                                     "appl_start: [1.25, 2.25, 0.5]\nappl_goal: [3.25, 2.25]\n")
    w16 = load_ros_map(tmp_path / "b.yaml")
    assert np.array_equal(np.sort(w16.segments, axis=0), np.sort(world.segments, axis=0))
    assert w16.start == Pose2D(1.25, 2.25, 0.5)
    (tmp_path / "c.yaml").write_text("image: a.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0]\nnegate: 1\n")
    assert len(load_ros_map(tmp_path / "c.yaml", Pose2D(1.25, 3.25), (2.75, 3.25)).segments) == 6  # inverted: L
    (tmp_path / "d.yaml").write_text("image: a.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.3]\n")
    with pytest.raises(WorldError, match="yaw"):
        load_ros_map(tmp_path / "d.yaml", Pose2D(1.25, 2.25), (3.25, 2.25))
    with pytest.raises(WorldError, match="appl_goal"):
        load_ros_map(tmp_path / "a.yaml")
    with pytest.raises(WorldError, match="occupied map cell"):
        load_ros_map(tmp_path / "a.yaml", Pose2D(1.25, 3.25), (3.25, 2.25))
    (tmp_path / "e.yaml").write_text("image: missing.pgm\nresolution: 0.5\norigin: [0, 0, 0]\n")
    with pytest.raises(WorldError, match="missing.pgm"):
        load_ros_map(tmp_path / "e.yaml", Pose2D(0, 0), (1, 1))


# ---------------------------------------------------------------- world files


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_world_file_round_trip(tmp_path: Path, suffix: str) -> None:
    world = load_course("appld")
    path = save_world(world, tmp_path / f"w{suffix}")
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    loaded = load_world_file(path)
    assert loaded.name == world.name and loaded.start == world.start and loaded.goal == world.goal
    assert np.array_equal(loaded.circles, world.circles) and np.array_equal(loaded.segments, world.segments)
    assert np.array_equal(loaded.reference_path, world.reference_path)
    assert loaded.meta == json.loads(json.dumps(world.meta))
    assert region_at(loaded, world.start.x, world.start.y) == "open"
    assert resolve_worlds(str(path))[0].name == world.name


def write(tmp_path: Path, text: str, name: str = "world.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD = "format: appl-world\nversion: 1\nstart: [0, 0, 0]\ngoal: [3, 0]\n"


def test_world_file_errors(tmp_path: Path) -> None:
    assert load_world_file(write(tmp_path, GOOD)).name == "world"
    cases = {
        "format: appl-world\nversion: 1\nstart: [0, 0, 0]\n": ["missing key 'goal'"],
        GOOD + "circles: [[1, 1, 0.2], [2, 2, 0.1], [3, 3, 0.3], [5, 5, -0.1]]\n":
            ["world.yaml: circles[3]: radius must be > 0 (got -0.1)"],
        GOOD.replace("version: 1", "version: 2"): ["version 2 is newer than this appl supports (1); upgrade appl"],
        GOOD + "circles: [[1, .nan, 0.2]]\nsegments: [[0, 1, 2]]\n":
            ["circles[0][1]: must be a finite number (got nan)", "segments[0]: must be a list of 4 numbers"],
        "- 1\n- 2\n": ["must hold a mapping"],
        GOOD + "circle: []\n": ["unknown key 'circle'"],
        GOOD + "circles: [[0, 0, 0.5]]\n": ["the start (0.00, 0.00) lies inside an obstacle"],
        GOOD + "segments: [[1.5, -9, 1.5, 9], [-9, -9, 9, -9], [9, -9, 9, 9], [9, 9, -9, 9], [-9, 9, -9, -9]]\n": [
            ("world.yaml: the goal (3.00, 0.00) cannot be reached from the start by a robot of radius 0.2 m; "
             "widen the passages or move the goal")],
    }
    for text, expected in cases.items():
        with pytest.raises(WorldError) as err:
            load_world_file(write(tmp_path, text))
        for piece in expected:
            assert piece in str(err.value), (text, str(err.value))
    with pytest.raises(WorldError) as err:  # every problem at once
        load_world_file(write(tmp_path, "format: appl-world\nversion: 3\ncircles: [[0, 0, -1]]\n"))
    msg = str(err.value)
    assert all(p in msg for p in ("missing key 'start'", "missing key 'goal'", "version 3", "circles[0]"))
    with pytest.raises(WorldError, match=r"YAML syntax error at line 4"):
        load_world_file(write(tmp_path, "format: appl-world\nversion: 1\nstart: [0, 0\ngoal: [1, 1]\n"))
    with pytest.raises(WorldError, match=r"JSON syntax error at line 2"):
        load_world_file(write(tmp_path, '{"format": "appl-world",\n "version": 1,,\n}', "w.json"))
    with pytest.raises(WorldError, match=r"\.yaml, \.yml or \.json"):
        load_world_file(write(tmp_path, GOOD, "world.txt"))


# ---------------------------------------------------------------- validation and registry


def test_check_world_and_rasterize() -> None:
    world = World("w", [[2.0, 0.0, 0.3]], [[0, 1, 4, 1]], Pose2D(0, 0), (4, 0))
    check_world(world)
    occ, (x0, y0) = rasterize(world, 0.05, 1.0)
    assert occ[int((0.0 - y0) / 0.05), int((2.0 - x0) / 0.05)]
    assert occ[int((1.0 - y0) / 0.05), int((3.0 - x0) / 0.05)]
    assert not occ[int((0.0 - y0) / 0.05), int((3.0 - x0) / 0.05)]
    with pytest.raises(WorldError, match="start .* is 0.10 m from an obstacle"):
        check_world(World("w", [[0.4, 0.0, 0.3]], [], Pose2D(0, 0), (4, 0)))
    with pytest.raises(WorldError, match="goal .* lies inside an obstacle"):
        check_world(World("w", [[4.0, 0.0, 0.3]], [], Pose2D(0, 0), (4, 0)))
    wall = World("w", [], [[2, -5, 2, 5], [-2, -5, 6, -5], [-2, 5, 6, 5], [-2, -5, -2, 5], [6, -5, 6, 5]],
                 Pose2D(0, 0), (4, 0))
    with pytest.raises(WorldError, match="cannot be reached"):
        check_world(wall)


def test_registry_specs_and_errors(tmp_path: Path) -> None:
    assert [w.meta["seed"] for w in resolve_worlds("gen:0-2")] == [0, 1, 2]
    assert [w.meta["seed"] for w in resolve_worlds("gen:seed=5")] == [5]
    worlds = resolve_worlds("gen:100-101,fill=0.25,passes=2")
    assert [(w.meta["seed"], w.meta["fill"], w.meta["passes"]) for w in worlds] == [(100, 0.25, 2), (101, 0.25, 2)]
    assert resolve_worlds("gen:seed=1@applr")[0].meta["start_goal"] == "applr"
    assert resolve_worlds("course:appld")[0].name == "course:appld"
    assert resolve_worlds("course:all,seed=2")[0].meta["seed"] == 2
    assert [r["kind"] for r in resolve_worlds("course:open+curve:right+corridor")[0].meta["regions"]] == [
        "open", "curve", "corridor"]
    with pytest.raises(WorldError, match="accepted forms: .*barn:N.*gen:A-B.*course:NAME"):
        resolve_worlds("bogus")
    with pytest.raises(WorldError, match="known courses: appld, appli-train, appli-unseen, all"):
        resolve_worlds("course:nope")
    for bad in ("gen:3,seed=2", "gen:x", "gen:3,foo=1", "barn:abc", "barn:5-2", "barn:test@fast", "barn:"):
        with pytest.raises(WorldError):
            resolve_worlds(bad)
    with pytest.raises(WorldError, match="not found"):
        resolve_worlds(str(tmp_path / "none.yaml"))
    text = list_world_sources()
    assert all(p in text for p in ("barn:", "gen:", "course:", "appld", ".json", "image:"))


def test_time_in_regions_splits_a_drive_along_the_course():
    w = make_course(["open", "corridor", "open"], seed=0)
    path = w.reference_path
    # walk the reference path at 1 m/s, densely sampled
    seg = np.hypot(*np.diff(path, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], 2000)
    x, y = np.interp(t, s, path[:, 0]), np.interp(t, s, path[:, 1])
    parts = time_in_regions(w, t, x, y)
    assert len(parts) == 3 and all(p > 1.0 for p in parts)
    assert abs(sum(parts) - t[-1]) < 1e-9
    with pytest.raises(WorldError, match="not a course"):
        time_in_regions(generate_world(0), t, x, y)
