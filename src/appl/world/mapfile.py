"""ROS map_server maps (YAML + PGM) in and out.

Import: a pixel's occupancy is p = (255 - v) / 255 (v / 255 with `negate: 1`), v scaled to 0..255 for 16-bit
images; the pixel is an obstacle when p > occupied_thresh ("trinary" and "scale" modes) or, in "raw" mode, when
occupied_thresh * 100 < v <= 100. Unknown pixels are not obstacles. The first image row is the top of the map
(largest y). Obstacles become wall segments on the boundary between occupied and other cells, with collinear
neighbouring edges merged, so a map gives few segments. Start and goal come from the arguments or from the
extra YAML keys `appl_start: [x, y, yaw]` and `appl_goal: [x, y]`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from appl.meta import write_bytes_atomic
from appl.world.validate import rasterize
from appl.world.world import Pose2D, World, WorldError

FREE_VALUE = 254  # what ROS map_saver writes for free cells
OCCUPIED_VALUE = 0


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise WorldError(f"{path}: cannot read the map YAML ({exc.strerror or exc})") from exc
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise WorldError(f"{path}: YAML syntax error{where}") from exc
    if not isinstance(data, dict):
        raise WorldError(f"{path}: a ROS map YAML must be a mapping with image, resolution and origin")
    return data


def _pgm_tokens(data: bytes, count: int) -> tuple[list[bytes], int]:
    """The first `count` whitespace-separated header tokens (skipping # comments) and the offset after them."""
    tokens: list[bytes] = []
    i = 0
    while len(tokens) < count:
        while i < len(data) and data[i:i + 1].isspace():
            i += 1
        if i < len(data) and data[i:i + 1] == b"#":
            while i < len(data) and data[i:i + 1] not in (b"\n", b"\r"):
                i += 1
            continue
        start = i
        while i < len(data) and not data[i:i + 1].isspace() and data[i:i + 1] != b"#":
            i += 1
        if start == i:
            raise ValueError("truncated header")
        tokens.append(data[start:i])
    return tokens, i


def read_pgm(path: Path) -> np.ndarray:
    """A P5 or P2 PGM (8 or 16 bit) as a float array of values scaled to 0..255, first row = top of the image."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise WorldError(f"{path}: cannot read the map image ({exc.strerror or exc})") from exc
    try:
        (magic, w, h, maxval), end = _pgm_tokens(data, 4)
        width, height, maxv = int(w), int(h), int(maxval)
        if magic not in (b"P5", b"P2") or width <= 0 or height <= 0 or not 0 < maxv < 65536:
            raise ValueError(f"unsupported header {magic!r} {width}x{height} maxval {maxv}")
        n = width * height
        if magic == b"P5":
            dtype = np.dtype(np.uint8) if maxv < 256 else np.dtype(">u2")
            raw = data[end + 1:end + 1 + n * dtype.itemsize]  # exactly one whitespace byte ends the header
            if len(raw) < n * dtype.itemsize:
                raise ValueError(f"expected {n * dtype.itemsize} bytes of pixels, found {len(raw)}")
            values = np.frombuffer(raw, dtype=dtype).astype(np.float64)
        else:
            values = np.array(data[end:].split()[:n], dtype=np.float64)
            if len(values) < n:
                raise ValueError(f"expected {n} pixel values, found {len(values)}")
    except ValueError as exc:
        raise WorldError(f"{path}: not a valid PGM image ({exc})") from exc
    return values.reshape(height, width) * (255.0 / maxv)


def _read_image(path: Path) -> np.ndarray:
    if path.suffix.lower() == ".pgm":
        return read_pgm(path)
    try:
        from PIL import Image  # optional: only non-PGM maps need Pillow
    except ImportError as exc:
        raise WorldError(f"{path}: only PGM map images can be read without Pillow; "
                         "install pillow or convert the image to PGM") from exc
    try:
        with Image.open(path) as img:
            return np.asarray(img.convert("L"), dtype=np.float64)
    except OSError as exc:
        raise WorldError(f"{path}: cannot read the map image ({exc})") from exc


def _number(data: dict[str, Any], key: str, path: Path, default: float | None = None) -> float:
    value = data.get(key, default)
    if value is None:
        raise WorldError(f"{path}: missing key {key!r}")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise WorldError(f"{path}: {key} must be a finite number (got {value!r})")
    return float(value)


def _floats(value: Any, n: tuple[int, ...], what: str, path: Path) -> list[float]:
    ok = isinstance(value, (list, tuple)) and len(value) in n and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    if not ok:
        raise WorldError(f"{path}: {what} must be a list of {' or '.join(map(str, n))} finite numbers (got {value!r})")
    return [float(v) for v in value]


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each row of a boolean array, the (row, first, last+1) of every run of True."""
    padded = np.zeros((mask.shape[0], mask.shape[1] + 2), dtype=np.int8)
    padded[:, 1:-1] = mask
    d = np.diff(padded, axis=1)
    rows_s, starts = np.nonzero(d == 1)
    _, ends = np.nonzero(d == -1)
    return rows_s, starts, ends


def occupancy_to_segments(occ: np.ndarray, x0: float, y0: float, res: float) -> np.ndarray:
    """Merged boundary edges of occupied cells; occ[iy, ix] covers [x0 + ix res, ...] with iy growing with y."""
    p = np.zeros((occ.shape[0] + 2, occ.shape[1] + 2), dtype=bool)
    p[1:-1, 1:-1] = occ
    # Horizontal edges lie on the line y = y0 + k res, between padded rows k and k+1.
    h = p[:-1, 1:-1] != p[1:, 1:-1]
    k, a, b = _runs(h)
    horiz = np.column_stack([x0 + a * res, y0 + k * res, x0 + b * res, y0 + k * res])
    v = (p[1:-1, :-1] != p[1:-1, 1:]).T  # rows of v are vertical lines x = x0 + k res
    k, a, b = _runs(v)
    vert = np.column_stack([x0 + k * res, y0 + a * res, x0 + k * res, y0 + b * res])
    return np.vstack([horiz, vert]).astype(np.float64)


def load_ros_map(yaml_path: str | Path, start: Pose2D | None = None, goal: tuple[float, float] | None = None) -> World:
    """A World from a ROS map_server YAML and its image; start/goal from the arguments or appl_start/appl_goal."""
    path = Path(yaml_path)
    data = _read_yaml(path)
    if "image" not in data or not isinstance(data["image"], str):
        raise WorldError(f"{path}: missing key 'image' (the map image file name)")
    res = _number(data, "resolution", path)
    if res <= 0:
        raise WorldError(f"{path}: resolution must be > 0 (got {res})")
    if "origin" not in data:
        raise WorldError(f"{path}: missing key 'origin' ([x, y, yaw] of the lower-left pixel)")
    origin = _floats(data["origin"], (2, 3), "origin", path)
    if len(origin) == 3 and abs(origin[2]) > 1e-12:
        raise WorldError(f"{path}: rotated maps (origin yaw {origin[2]}) are not supported; rotate the image "
                         "and set the yaw to 0")
    negate = bool(_number(data, "negate", path, 0))
    occupied_thresh = _number(data, "occupied_thresh", path, 0.65)
    _number(data, "free_thresh", path, 0.196)  # validated for the user's sake; unknown and free are both open space
    mode = data.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise WorldError(f"{path}: mode must be trinary, scale or raw (got {mode!r})")
    image_path = path.parent / data["image"]
    values = _read_image(image_path)
    if mode == "raw":
        occ_img = (values > occupied_thresh * 100) & (values <= 100)
    else:
        p = values / 255.0 if negate else (255.0 - values) / 255.0
        occ_img = p > occupied_thresh
    occ = occ_img[::-1]  # image row 0 is the top of the map
    x0, y0 = origin[0], origin[1]

    if start is None and "appl_start" in data:
        sx, sy, *yaw = _floats(data["appl_start"], (2, 3), "appl_start", path)
        start = Pose2D(sx, sy, yaw[0] if yaw else 0.0)
    if goal is None and "appl_goal" in data:
        gx, gy = _floats(data["appl_goal"], (2,), "appl_goal", path)
        goal = (gx, gy)
    if start is None or goal is None:
        missing = " and ".join(n for n, v in (("start", start), ("goal", goal)) if v is None)
        raise WorldError(f"{path}: a ROS map has no {missing}; pass them (e.g. --start X Y YAW --goal X Y) or add "
                         "appl_start: [x, y, yaw] and appl_goal: [x, y] to the map YAML")
    for label, (x, y) in (("start", (start.x, start.y)), ("goal", goal)):
        ix, iy = math.floor((x - x0) / res), math.floor((y - y0) / res)
        if 0 <= iy < occ.shape[0] and 0 <= ix < occ.shape[1] and occ[iy, ix]:
            raise WorldError(f"{path}: the {label} ({x:.2f}, {y:.2f}) lies in an occupied map cell; move the {label}")
    segments = occupancy_to_segments(occ, x0, y0, res)
    meta = {"source": "ros_map", "yaml": str(path), "image": str(image_path), "resolution": res,
            "origin": [x0, y0], "size": [int(occ.shape[1]), int(occ.shape[0])]}
    return World(f"map:{path.stem}", np.zeros((0, 3)), segments, start, (float(goal[0]), float(goal[1])), meta=meta)


def save_ros_map(world: World, yaml_path: str | Path, resolution: float = 0.05, margin: float = 1.0) -> Path:
    """Rasterise `world` into <stem>.pgm + the YAML (with appl_start/appl_goal); returns the image path."""
    path = Path(yaml_path)
    occ, (x0, y0) = rasterize(world, resolution, margin)
    img = np.where(occ[::-1], OCCUPIED_VALUE, FREE_VALUE).astype(np.uint8)
    header = f"P5\n# appl world {world.name}\n{img.shape[1]} {img.shape[0]}\n255\n".encode()
    image = path.with_suffix(".pgm")
    write_bytes_atomic(image, header + img.tobytes())
    doc = {"image": image.name, "resolution": float(resolution), "origin": [float(x0), float(y0), 0.0],
           "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196, "mode": "trinary",
           "appl_start": [world.start.x, world.start.y, world.start.yaw],
           "appl_goal": [float(world.goal[0]), float(world.goal[1])]}
    write_bytes_atomic(path, yaml.safe_dump(doc, sort_keys=False, default_flow_style=None).encode())
    return image
