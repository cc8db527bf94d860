"""The appl world file: YAML (.yaml/.yml) or JSON (.json), one schema.

    format: appl-world            # required
    version: 1                    # required
    name: my-world                # optional, default: the file name without extension
    start: [x, y, yaw]            # required ([x, y] means yaw 0)
    goal: [x, y]                  # required
    circles: [[x, y, r], ...]     # optional, r > 0
    segments: [[x1, y1, x2, y2], ...]  # optional, zero-thickness walls
    reference_path: [[x, y], ...] # optional
    meta: {...}                   # optional mapping, kept as is

Loading reports every problem at once with its location, then checks that the goal is reachable.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from appl.meta import write_text_atomic
from appl.world.validate import world_problems
from appl.world.world import Pose2D, World, WorldError

FORMAT = "appl-world"
VERSION = 1
KEYS = ("format", "version", "name", "start", "goal", "circles", "segments", "reference_path", "meta")
REQUIRED = ("format", "version", "start", "goal")
SUFFIXES = (".yaml", ".yml", ".json")


def _plain(value: Any) -> Any:
    """Numpy and tuple values as plain YAML/JSON types."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def world_to_dict(world: World) -> dict[str, Any]:
    doc: dict[str, Any] = {"format": FORMAT, "version": VERSION, "name": world.name,
                           "start": [world.start.x, world.start.y, world.start.yaw],
                           "goal": [float(world.goal[0]), float(world.goal[1])],
                           "circles": world.circles.tolist(), "segments": world.segments.tolist()}
    if world.reference_path is not None:
        doc["reference_path"] = np.asarray(world.reference_path, dtype=np.float64).tolist()
    if world.meta:
        doc["meta"] = _plain(world.meta)
    return _plain(doc)


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise WorldError(f"{path}: a world file must end in .yaml, .yml or .json (got {path.suffix or 'no suffix'!r})")
    return suffix


def save_world(world: World, path: str | Path) -> Path:
    """Write `world` as YAML or JSON (by extension), atomically."""
    path = Path(path)
    doc = world_to_dict(world)
    if _suffix(path) == ".json":
        text = json.dumps(doc, indent=1) + "\n"
    else:
        text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120)
    write_text_atomic(path, text)
    return path


def _parse(path: Path) -> Any:
    suffix = _suffix(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise WorldError(f"{path}: cannot read the world file ({exc.strerror or exc})") from exc
    if suffix == ".json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise WorldError(f"{path}: JSON syntax error at line {exc.lineno}, column {exc.colno}: {exc.msg}") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None)
        raise WorldError(f"{path}: YAML syntax error{where}" + (f": {problem}" if problem else "")) from exc


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _vector(value: Any, where: str, sizes: tuple[int, ...], problems: list[str]) -> list[float] | None:
    """A list of finite numbers of one of `sizes`, or None after recording what is wrong."""
    want = " or ".join(str(n) for n in sizes)
    if not isinstance(value, list) or len(value) not in sizes:
        problems.append(f"{where}: must be a list of {want} numbers (got {value!r})")
        return None
    ok = True
    for j, v in enumerate(value):
        if not _is_number(v):
            problems.append(f"{where}[{j}]: must be a number (got {v!r})")
            ok = False
        elif not math.isfinite(v):
            problems.append(f"{where}[{j}]: must be a finite number (got {v!r})")
            ok = False
    return [float(v) for v in value] if ok else None


def _rows(doc: dict[str, Any], key: str, size: int, problems: list[str]) -> np.ndarray:
    value = doc.get(key, [])
    if value is None:
        value = []
    if not isinstance(value, list):
        problems.append(f"{key}: must be a list of [{', '.join(['...'] * size)}] rows (got {type(value).__name__})")
        return np.zeros((0, size))
    rows = []
    for i, row in enumerate(value):
        vec = _vector(row, f"{key}[{i}]", (size,), problems)
        if vec is None:
            continue
        if key == "circles" and vec[2] <= 0:
            problems.append(f"circles[{i}]: radius must be > 0 (got {vec[2]:g})")
            continue
        rows.append(vec)
    return np.asarray(rows, dtype=np.float64).reshape(-1, size)


def world_from_dict(doc: Any, source: str = "world") -> tuple[World | None, list[str]]:
    """Build a World from a parsed document; returns (world or None, every problem found)."""
    if not isinstance(doc, dict):
        return None, [f"the file must hold a mapping with keys {', '.join(REQUIRED)} ... (got {type(doc).__name__})"]
    problems = [f"missing key {key!r}" for key in REQUIRED if key not in doc]
    problems += [f"unknown key {key!r} (known keys: {', '.join(KEYS)})" for key in doc if key not in KEYS]
    if "format" in doc and doc["format"] != FORMAT:
        problems.append(f"format must be {FORMAT!r} (got {doc['format']!r})")
    if "version" in doc:
        version = doc["version"]
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            problems.append(f"version must be a positive integer (got {version!r})")
        elif version > VERSION:
            problems.append(f"version {version} is newer than this appl supports ({VERSION}); upgrade appl")
    name = doc.get("name", source)
    if not isinstance(name, str) or not name:
        problems.append(f"name must be a non-empty string (got {name!r})")
    start = _vector(doc["start"], "start", (2, 3), problems) if "start" in doc else None
    goal = _vector(doc["goal"], "goal", (2,), problems) if "goal" in doc else None
    circles = _rows(doc, "circles", 3, problems)
    segments = _rows(doc, "segments", 4, problems)
    reference = _rows(doc, "reference_path", 2, problems) if doc.get("reference_path") is not None else None
    meta = doc.get("meta", {})
    if meta is None:
        meta = {}
    if not isinstance(meta, dict):
        problems.append(f"meta must be a mapping (got {type(meta).__name__})")
    if problems or start is None or goal is None:
        return None, problems
    world = World(name, circles, segments, Pose2D(*start), (goal[0], goal[1]),
                  reference_path=reference, meta=dict(meta))
    return world, []


def load_world_file(path: str | Path, check: bool = True, robot_radius: float = 0.2) -> World:
    """Load and validate a world file; with `check`, also require the goal to be reachable."""
    path = Path(path)
    doc = _parse(path)
    world, problems = world_from_dict(doc, source=path.stem)
    if world is not None and check:
        problems = world_problems(world, robot_radius)
    if problems:
        raise WorldError("\n".join(f"{path}: {p}" for p in problems))
    assert world is not None
    return world
