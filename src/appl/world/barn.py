"""BARN dataset loader (Perille et al., "Benchmarking Metric Ground Navigation", SSRR 2020).

Two public layouts are read:

- the metrics dataset (dperille/jackal_timer `benchmarking_dataset/`): `grid_files/grid_N.npy` (30x30 occupancy),
  `path_files/path_N.npy` (A* path of (row, col) cells) and `metrics_files/metrics_N.npy` (5 difficulty metrics);
- the BARN Challenge repository (Daffan/the-barn-challenge `jackal_helper/worlds/BARN/`): Gazebo `world_N.world`
  files whose `unit_cylinder_*` models hold the cylinders' poses and radii, plus `path_files/path_N.npy`.
  The repository root or its `jackal_helper/worlds/BARN` folder may be given.

The data is never shipped with appl: the folder is found with `find_barn_root`. Geometry follows the dataset
README: cell (r, c) is a cylinder of radius 0.075 m at x = -4.425 + 0.15 r, y = 5.175 + 0.15 c, and an enclosure
of cylinders closes the start area behind the grid (the Gazebo files hold the same cylinders).
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from appl.world.world import Pose2D, World, WorldError

CELL = 0.15
CYLINDER_RADIUS = 0.075
X0 = -4.425
Y0 = 5.175
GRID_SHAPE = (30, 30)
N_WORLDS = 300
OT_SPEED = 2.0  # m/s, the BARN Challenge's optimal-time speed
START_GOAL_MODES = ("challenge", "applr")
# The runners' cell conversion (BARN's run.py and the APPLR code's BARN environment): 0.15 m below / 0.10 m below
# the cell centres the world files place the cylinders at (X0, Y0 above).
RUNNER_X0 = -4.575
RUNNER_Y0 = 5.075
PROTOCOL_START_GOALS = ("barn-timing", "ros-jackal")

BARN_TEST_IDS: tuple[int, ...] = (
    0, 8, 17, 19, 27, 32, 41, 47, 48, 57, 64, 69, 76, 78, 88, 93, 100, 104, 112, 118, 123, 129, 133, 138, 144,
    150, 159, 163, 168, 175, 184, 189, 193, 201, 208, 214, 218, 226, 229, 237, 240, 246, 256, 258, 265, 270, 277,
    284, 290, 294,
)
_TEST_SET = frozenset(BARN_TEST_IDS)
BARN_TRAIN_IDS: tuple[int, ...] = tuple(i for i in range(N_WORLDS) if i not in _TEST_SET)

_FIX = ("pass --barn DIR or set APPL_BARN_DIR to a BARN folder: the metrics dataset (grid_files/, path_files/) "
        "or the BARN Challenge's jackal_helper/worlds/BARN (world_N.world, path_files/)")
GAZEBO_SUBDIR = Path("jackal_helper") / "worlds" / "BARN"
#: the repository root, for the default ../shared/barn beside it
_REPO = Path(__file__).resolve().parents[3]


def _exact_range(start: float, stop: float, step: float) -> np.ndarray:
    """Inclusive range built from integer counts, so 0.15-steps do not drift."""
    n = round((stop - start) / step)
    return np.round(start + step * np.arange(n + 1), 6)


def cell_centres(cells: np.ndarray) -> np.ndarray:
    """(n, 2) int (row, col) cells -> (n, 2) float world (x, y) of their centres."""
    cells = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([X0 + CELL * cells[:, 0], Y0 + CELL * cells[:, 1]])


def enclosure_circles() -> np.ndarray:
    """The cylinders that close the start area behind the grid: a back wall and two side walls."""
    back_x = _exact_range(-4.425, -0.075, CELL)
    side_y = _exact_range(0.225, 5.025, CELL)
    back = np.column_stack([back_x, np.full_like(back_x, 0.075)])
    left = np.column_stack([np.full_like(side_y, -4.425), side_y])
    right = np.column_stack([np.full_like(side_y, -0.075), side_y])
    xy = np.vstack([back, left, right])
    return np.column_stack([xy, np.full(len(xy), CYLINDER_RADIUS)])


def grid_circles(grid: np.ndarray) -> np.ndarray:
    """Cylinders of the occupied cells, skipping interior cells whose 8 in-grid neighbours are all occupied."""
    occ = np.asarray(grid) != 0
    buried = np.zeros_like(occ)
    # Only cells with all 8 neighbours inside the grid can be buried; Gazebo keeps border cylinders.
    inner = np.ones((occ.shape[0] - 2, occ.shape[1] - 2), dtype=bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            inner &= occ[1 + dr:occ.shape[0] - 1 + dr, 1 + dc:occ.shape[1] - 1 + dc]
    buried[1:-1, 1:-1] = inner
    cells = np.argwhere(occ & ~buried)
    xy = np.round(cell_centres(cells), 6)
    return np.column_stack([xy, np.full(len(xy), CYLINDER_RADIUS)])


def world_from_grid(grid: np.ndarray, path: np.ndarray, name: str, start_goal: str = "challenge",
                    meta: dict[str, Any] | None = None) -> World:
    """Build a BARN-style World from a 30x30 grid and its (row, col) path; shared by the loader and the generator."""
    circles = np.vstack([enclosure_circles(), grid_circles(grid)])
    return world_from_circles(circles, path, name, start_goal, meta)


def world_from_circles(circles: np.ndarray, path: np.ndarray, name: str, start_goal: str = "challenge",
                       meta: dict[str, Any] | None = None) -> World:
    """A BARN World from its (n, 3) cylinders (x, y, radius) and its (row, col) path (start, goal, reference)."""
    if start_goal not in START_GOAL_MODES:
        raise WorldError(f"unknown start_goal {start_goal!r}; use one of {', '.join(START_GOAL_MODES)}")
    path_xy = np.round(cell_centres(path), 6)
    if start_goal == "challenge":
        start = Pose2D(-2.25, 3.0, math.pi / 2)
        goal = (-2.25, 13.0)
    else:
        if len(path_xy) == 0:
            raise WorldError(f"world {name!r}: the APPLR start/goal needs a non-empty path")
        start = Pose2D(float(path_xy[0, 0]), float(path_xy[0, 1]) - 1.0, math.pi / 2)
        goal = (float(path_xy[-1, 0]), float(path_xy[-1, 1]) + 5.0)
    reference = np.vstack([[start.x, start.y], path_xy, [goal[0], goal[1]]])
    full_meta = dict(meta or {})
    full_meta["start_goal"] = start_goal
    return World(name, circles, np.zeros((0, 4)), start, goal, reference_path=reference, meta=full_meta)


def barn_layout(folder: Path) -> str | None:
    """"metrics" (grid_files/), "gazebo" (world_N.world files) or None for a folder in neither BARN layout."""
    if (folder / "grid_files").is_dir():
        return "metrics"
    if folder.is_dir() and any(folder.glob("world_*.world")):
        return "gazebo"
    return None


def path_cells(world: World) -> np.ndarray:
    """The (row, col) cells of a BARN-format world's A* path, recovered from its reference path (start and goal
    removed); a WorldError for worlds not built from a BARN grid."""
    ref = world.reference_path
    if world.meta.get("source") not in ("barn", "generator") or ref is None or len(ref) < 3:
        raise WorldError(f"world {world.name!r} is not a BARN-format world (no A* path of grid cells); the "
                         "barn-timing and ros-jackal start/goal need barn: or gen: worlds")
    xy = np.asarray(ref[1:-1], dtype=np.float64)
    cells = np.column_stack([(xy[:, 0] - X0) / CELL, (xy[:, 1] - Y0) / CELL])
    rounded = np.round(cells)
    if np.abs(cells - rounded).max() > 1e-6:
        raise WorldError(f"world {world.name!r}: its reference path is not on the BARN cell lattice")
    return rounded.astype(np.int64)


def runner_cell_xy(cell: np.ndarray) -> tuple[float, float]:
    """A (row, col) cell in the runners' coordinates: x = -4.575 + 0.15 r, y = 5.075 + 0.15 c."""
    return RUNNER_X0 + CELL * float(cell[0]), RUNNER_Y0 + CELL * float(cell[1])


def protocol_start_goal(world: World, mode: str) -> World:
    """The world with the start and goal of a benchmark runner, from its A* path cells:

    * "barn-timing" (BARN's original benchmark runner): start = first cell in runner coordinates, y - 1 m, x
      clamped to [-3.9, -0.5], yaw pi/2; goal = last cell, y + 0.3 m;
    * "ros-jackal" (the APPLR code's BARN environment): start = first cell, y - 1 m, not clamped, yaw pi/2; goal =
      last cell, y + 5 m (a direction for the planner: success is a finish line, see the protocol).

    :param world: a world built from a BARN grid (barn:N, gen:N), with its challenge start/goal
    :param mode: "barn-timing" or "ros-jackal"
    """
    if mode not in PROTOCOL_START_GOALS:
        raise WorldError(f"unknown runner start/goal {mode!r}; use one of {', '.join(PROTOCOL_START_GOALS)}")
    cells = path_cells(world)
    sx, sy = runner_cell_xy(cells[0])
    gx, gy = runner_cell_xy(cells[-1])
    if mode == "barn-timing":
        start = Pose2D(min(max(sx, -3.9), -0.5), sy - 1.0, math.pi / 2)
        goal = (gx, gy + 0.3)
    else:
        start = Pose2D(sx, sy - 1.0, math.pi / 2)
        goal = (gx, gy + 5.0)
    meta = dict(world.meta)
    meta["start_goal"] = mode
    ref = np.vstack([[start.x, start.y], np.asarray(world.reference_path)[1:-1], [goal[0], goal[1]]])
    return World(world.name, world.circles, world.segments, start, goal, reference_path=ref, meta=meta)


def find_barn_root(root: str | Path | None = None) -> Path:
    """The BARN folder: `root`, else $APPL_BARN_DIR, else ../shared/barn beside the repository or the cwd.

    A BARN Challenge checkout is accepted at its root too (its jackal_helper/worlds/BARN folder is used).
    """
    if root is not None:
        candidates = [Path(root)]
    elif os.environ.get("APPL_BARN_DIR"):
        candidates = [Path(os.environ["APPL_BARN_DIR"])]
    else:
        candidates = []
        for cand in (_REPO / ".." / "shared" / "barn", Path.cwd() / ".." / "shared" / "barn"):
            if cand.resolve() not in [c.resolve() for c in candidates]:
                candidates.append(cand)
    for cand in candidates:
        for folder in (cand, cand / GAZEBO_SUBDIR):
            if barn_layout(folder):
                return folder.resolve()
    tried = ", ".join(str(c.resolve()) for c in candidates)
    if len(candidates) == 1 and candidates[0].is_dir():
        why = ("a folder in neither BARN layout: no grid_files/ (metrics dataset) and no world_N.world files "
               "(BARN Challenge)")
    else:
        why = "not found"
    raise WorldError(f"no BARN dataset at {tried} ({why}); {_FIX}")


def _load_array(file: Path, shape: tuple[int | None, ...], kind: str) -> np.ndarray:
    if not file.is_file():
        raise WorldError(f"BARN file {file} is missing; {_FIX}")
    try:
        arr = np.load(file, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise WorldError(f"BARN file {file} is not a readable .npy file ({why}); it may be truncated: "
                         "fetch it again") from None
    ok_shape = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
    ok_kind = arr.dtype.kind in kind
    if not (ok_shape and ok_kind):
        want = "x".join("n" if s is None else str(s) for s in shape)
        raise WorldError(f"BARN file {file} has shape {arr.shape} and dtype {arr.dtype}; expected shape {want} "
                         f"and an {'integer' if 'i' in kind else 'float'} dtype")
    return arr


def _check_path(path: np.ndarray, path_file: Path) -> None:
    if len(path) == 0 or path.min() < 0 or path.max() >= GRID_SHAPE[0]:
        raise WorldError(f"BARN file {path_file} must hold (row, col) cells inside the 30x30 grid")


def load_gazebo_cylinders(file: Path) -> np.ndarray:
    """(n, 3) cylinders (x, y, radius) of the `unit_cylinder*` models of a BARN Challenge Gazebo world file."""
    if not file.is_file():
        raise WorldError(f"BARN file {file} is missing; {_FIX}")
    try:
        root = ET.parse(file).getroot()
    except (OSError, ET.ParseError) as exc:
        raise WorldError(f"BARN file {file} is not a readable Gazebo world ({exc}); it may be truncated: "
                         "fetch it again") from None
    world = root.find("world")
    rows = []
    # Only the <world>'s own models: its <state> block repeats every pose.
    for model in (world.findall("model") if world is not None else []):
        if not model.get("name", "").startswith("unit_cylinder"):
            continue
        pose, radius = model.find("pose"), model.find("link/collision/geometry/cylinder/radius")
        try:
            x, y = (float(v) for v in (pose.text or "").split()[:2])  # type: ignore[union-attr]
            r = float(radius.text)  # type: ignore[union-attr, arg-type]
        except (AttributeError, TypeError, ValueError):
            raise WorldError(f"BARN file {file}: model {model.get('name')!r} has no readable pose or cylinder "
                             "radius") from None
        rows.append((x, y, r))
    if not rows:
        raise WorldError(f"BARN file {file} holds no unit_cylinder models; is it a BARN Challenge world?")
    return np.round(np.array(rows, dtype=np.float64), 6)


def load_barn_world(index: int, root: str | Path | None = None, start_goal: str = "challenge") -> World:
    """BARN world `index` (0..299) with the BARN Challenge ("challenge") or APPLR ("applr") start and goal."""
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= int(index) < N_WORLDS:
        raise WorldError(f"BARN world index must be an integer in 0..{N_WORLDS - 1} (got {index!r})")
    index = int(index)
    base = find_barn_root(root)
    path_file = base / "path_files" / f"path_{index}.npy"
    meta: dict[str, Any] = {"source": "barn", "index": index, "split": "test" if index in _TEST_SET else "train"}
    if barn_layout(base) == "gazebo":
        circles = load_gazebo_cylinders(base / f"world_{index}.world")
        path = _load_array(path_file, (None, 2), "iu")
        _check_path(path, path_file)
        return world_from_circles(circles, path, f"barn:{index}", start_goal, meta)
    grid_file = base / "grid_files" / f"grid_{index}.npy"
    grid = _load_array(grid_file, GRID_SHAPE, "iub")
    if not np.isin(grid, (0, 1)).all():
        raise WorldError(f"BARN file {grid_file} must contain only 0 and 1")
    path = _load_array(path_file, (None, 2), "iu")
    _check_path(path, path_file)
    metrics_file = base / "metrics_files" / f"metrics_{index}.npy"
    if metrics_file.exists():
        meta["metrics"] = [float(v) for v in _load_array(metrics_file, (5,), "f")]
    return world_from_grid(grid, path, f"barn:{index}", start_goal, meta)


def path_length(points: np.ndarray) -> float:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0


def barn_optimal_time(world: World) -> float:
    """BARN Challenge optimal time OT: reference path length / 2 m/s (straight start-goal line if no path)."""
    if world.reference_path is not None and len(world.reference_path) > 1:
        length = path_length(world.reference_path)
    else:
        length = math.hypot(world.goal[0] - world.start.x, world.goal[1] - world.start.y)
    return length / OT_SPEED

