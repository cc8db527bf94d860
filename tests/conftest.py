"""Shared fixtures: a BARN folder for the tests that need one.

`barn_dir` is the real dataset when it is found ($APPL_BARN_DIR or ../shared/barn), so CI also runs on the 300
real worlds; otherwise (a fresh clone) it is a fixture folder in the metrics-dataset layout, built here from the
generator. `APPL_TEST_BARN=fixture` uses the fixture even when the dataset is present. The tests only read it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from appl.world.barn import N_WORLDS, find_barn_root, world_from_grid
from appl.world.generator import generate_grid
from appl.world.world import WorldError


def pytest_collection_modifyitems(config, items):
    """The `slow` tests first (otherwise in collection order): with `-n auto` the long ones start at once instead
    of one of them running alone at the end while the other worker idles."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


#: distinct generated grids in a fixture; index N holds grid N mod this (300 distinct worlds take ~20 s to draw)
FIXTURE_GRIDS = 8


def _fixture_grids(n: int = FIXTURE_GRIDS) -> list[tuple[np.ndarray, np.ndarray]]:
    # fills and passes like BARN's (0.15 to 0.25, 2 to 4 passes), so some grids have buried cells
    return [generate_grid(seed, fill=(0.15, 0.2, 0.25)[seed % 3], passes=2 + seed % 3) for seed in range(n)]


def build_barn(root: Path, layout: str = "metrics", indices: range | list[int] = range(N_WORLDS)) -> Path:
    """Write a BARN folder from generated grids: "metrics" (grid/path/metrics files) or "gazebo"
    (the BARN Challenge's world_N.world files with the cylinders' poses, plus path_files/)."""
    grids = _fixture_grids()
    (root / "path_files").mkdir(parents=True, exist_ok=True)
    if layout == "metrics":
        (root / "grid_files").mkdir(exist_ok=True)
        (root / "metrics_files").mkdir(exist_ok=True)
    for i in indices:
        grid, path = grids[i % len(grids)]
        np.save(root / "path_files" / f"path_{i}.npy", path)
        if layout == "metrics":
            np.save(root / "grid_files" / f"grid_{i}.npy", grid)
            # stand-ins for the 5 difficulty metrics: fill, path cells, 0, 0, path length in cells / 29
            steps = np.hypot(*np.diff(path, axis=0).T).sum()
            np.save(root / "metrics_files" / f"metrics_{i}.npy",
                    np.array([grid[1:-1].mean(), len(path), 0.0, 0.0, steps / 29.0], dtype=np.float64))
        else:
            circles = world_from_grid(grid, path, f"barn:{i}").circles
            (root / f"world_{i}.world").write_text(gazebo_world_text(circles))
    return root


def gazebo_world_text(circles: np.ndarray) -> str:
    """A Gazebo world like the BARN Challenge's: one static unit_cylinder model per cylinder, then a <state>
    block that repeats them (shifted here, so a reader that took the state's poses would fail the tests)."""
    models, states = [], []
    for k, (x, y, r) in enumerate(circles):
        models.append(
            f"    <model name='unit_cylinder_{k}'>\n      <static>1</static>\n"
            f"      <pose frame=''>{x:.6f} {y:.6f} 0.000000 0.000000 0.000000 0.000000</pose>\n"
            f"      <link name='link'>\n        <collision name='collision'>\n          <geometry>\n"
            f"            <cylinder>\n              <radius>{r:.6f}</radius>\n              <length>1</length>\n"
            f"            </cylinder>\n          </geometry>\n        </collision>\n      </link>\n    </model>\n")
        states.append(f"      <model name='unit_cylinder_{k}'>\n        <pose frame=''>{x + 9:.6f} {y:.6f} 0.5 0 0 0"
                      f"</pose>\n        <scale>1 1 1</scale>\n      </model>\n")
    return ("<sdf version='1.6'>\n  <world name='default'>\n    <model name='ground_plane'>\n"
            "      <static>1</static>\n    </model>\n" + "".join(models)
            + "    <state world_name='default'>\n" + "".join(states) + "    </state>\n  </world>\n</sdf>\n")


@pytest.fixture(scope="session")
def barn_fixture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 300-world BARN folder in the metrics-dataset layout, built from the generator."""
    return build_barn(tmp_path_factory.mktemp("barn"))


@pytest.fixture(scope="session")
def barn_dir(request: pytest.FixtureRequest) -> Iterator[Path]:
    """The real BARN dataset when present (and APPL_TEST_BARN is not "fixture"), else the fixture."""
    root = None
    if os.environ.get("APPL_TEST_BARN", "").lower() != "fixture":
        try:
            root = find_barn_root()
        except WorldError:
            pass
    if root is None:
        root = request.getfixturevalue("barn_fixture")
    before = _snapshot(root)
    yield root
    # no test writes into the dataset folder (CI's copy is read-only)
    after = _snapshot(root)
    changed = sorted(set(before.items()) ^ set(after.items()))
    assert not changed, f"tests wrote into the BARN folder {root}: {changed[:5]}"


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_mtime_ns, p.stat().st_size) for p in root.rglob("*")}


def fake_barn(root: Path, index: int = 3, grid: np.ndarray | None = None, path: np.ndarray | None = None) -> Path:
    """A BARN-format folder (grid_files/grid_N.npy, path_files/path_N.npy) holding world `index`: `grid`, by default
    an empty 30x30 grid walled at rows 0 and 29, and `path`, by default straight along row 15."""
    (root / "grid_files").mkdir(parents=True, exist_ok=True)
    (root / "path_files").mkdir(parents=True, exist_ok=True)
    if grid is None:
        grid = np.zeros((30, 30), dtype=np.int64)
        grid[0] = grid[29] = 1
    if path is None:
        path = np.array([[15, c] for c in range(30)], dtype=np.int64)
    np.save(root / "grid_files" / f"grid_{index}.npy", grid)
    np.save(root / "path_files" / f"path_{index}.npy", path)
    return root
