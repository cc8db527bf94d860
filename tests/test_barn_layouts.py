"""The BARN loader reads both public layouts and refuses anything else with one line naming the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import build_barn

from appl.cli import main
from appl.world import barn
from appl.world.barn import find_barn_root, load_barn_world
from appl.world.registry import resolve_worlds
from appl.world.world import WorldError


def test_gazebo_layout_gives_the_same_worlds_as_the_metrics_layout(tmp_path: Path) -> None:
    metrics = build_barn(tmp_path / "metrics", "metrics", range(4))
    gazebo = build_barn(tmp_path / "repo" / "jackal_helper" / "worlds" / "BARN", "gazebo", range(4))
    for i in range(4):
        for mode in ("challenge", "applr"):
            a, b = load_barn_world(i, metrics, mode), load_barn_world(i, gazebo, mode)
            assert np.allclose(np.sort(a.circles, axis=0), np.sort(b.circles, axis=0))
            assert a.start == b.start and a.goal == b.goal and np.allclose(a.reference_path, b.reference_path)
            assert b.meta["source"] == "barn" and b.meta["index"] == i
    # the checkout's root is accepted too
    assert find_barn_root(tmp_path / "repo") == gazebo.resolve()
    assert [w.name for w in resolve_worlds("barn:1-2", tmp_path / "repo")] == ["barn:1", "barn:2"]


def test_a_folder_in_neither_layout_is_refused_in_one_line(tmp_path: Path, capsys) -> None:
    other = tmp_path / "other"
    (other / "some_files").mkdir(parents=True)
    with pytest.raises(WorldError, match="neither BARN layout") as err:
        find_barn_root(other)
    assert str(other) in str(err.value) and "\n" not in str(err.value)
    assert main(["worlds", "list", "barn:0", "--barn", str(other)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "neither BARN layout" in lines[0]


def test_missing_and_truncated_files_name_the_file(tmp_path: Path) -> None:
    gazebo = build_barn(tmp_path / "gz", "gazebo", range(3))
    text = (gazebo / "world_1.world").read_text()
    (gazebo / "world_1.world").write_text(text[: len(text) // 2])
    with pytest.raises(WorldError, match=r"world_1\.world is not a readable Gazebo world.*truncated"):
        load_barn_world(1, gazebo)
    (gazebo / "world_2.world").unlink()
    with pytest.raises(WorldError, match=r"world_2\.world is missing"):
        load_barn_world(2, gazebo)
    (gazebo / "path_files" / "path_0.npy").unlink()
    with pytest.raises(WorldError, match=r"path_0\.npy is missing"):
        load_barn_world(0, gazebo)
    metrics = build_barn(tmp_path / "m", "metrics", range(1))
    data = (metrics / "grid_files" / "grid_0.npy").read_bytes()
    (metrics / "grid_files" / "grid_0.npy").write_bytes(data[: len(data) - 100])
    with pytest.raises(WorldError, match=r"grid_0\.npy is not a readable \.npy file") as err:
        load_barn_world(0, metrics)
    assert "\n" not in str(err.value)


def test_the_missing_barn_error_names_each_folder_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    repo = tmp_path / "repo"
    repo.mkdir()
    monkeypatch.delenv("APPL_BARN_DIR", raising=False)
    monkeypatch.setattr(barn, "_REPO", repo)
    monkeypatch.chdir(repo)  # ../shared/barn beside the repository and beside the cwd: the same folder
    with pytest.raises(WorldError) as err:
        find_barn_root()
    where = str((tmp_path / "shared" / "barn").resolve())
    assert str(err.value).count(where) == 1
