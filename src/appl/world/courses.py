"""Hand-built courses of named regions, like the physical test courses of the APPL papers.

Every region is built in a local frame: its entry port is a 1.2 m opening centred on the origin, facing +x, and
its exit port is a 1.2 m opening centred on its exit pose. The region's footprint polygon is exactly its free
space: the walls are the footprint's outline except the two ports, so chained regions form one closed passage and
the robot cannot go around a region. Sizes (centreline length x widest free width):

    open      6.0 x 4.0 m   1 m funnels to a 4 m wide, 4 m long space; 3 small obstacles >= 1 m off the centreline
    corridor  5.0 x 0.9 m   0.5 m funnels around a 4 m long, 0.9 m wide corridor
    gap       3.6 x 2.4 m   a wall across the middle with one 0.75 m opening (seeded lateral offset)
    curve     ~3.6 m, 1.2 m wide: 0.6 m legs around a 90-degree arc of centreline radius 1.5 m
    uturn     ~5.0 m, 1.2 m wide: 0.6 m legs, two 90-degree arcs of radius 0.8 m and a 1.2 m straight between
    field     6.0 x 4.0 m   like open, with seeded circles (r 0.1-0.2 m) at least 0.7 m from each other and the walls
    squeeze   5.5 x 0.9 m   a 0.9 m corridor with an extra-narrow part: 1.5 m at 0.65 m wide in its middle (the
                            seed's Env. 3; 6 cm of free space on either side of the padded footprint)

The 0.7 m clearance between any two obstacles of a field (and the 0.75 m gap, 0.9 m corridor) keeps every
passage wider than the 0.53 m a planner needs for the Jackal's 0.265 m padded inscribed radius; the squeeze's
0.65 m part is the one deliberately tight place.
Turns are "curve"/"uturn" (direction chosen so the course does not overlap itself) or "curve:left",
"curve:right", "uturn:left", "uturn:right". Overlapping layouts raise WorldError.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from appl.world.world import Pose2D, World, WorldError

PORT = 1.2  # width of every region's entry and exit opening
INSET = 0.6  # start and goal distance inside the first entry / last exit
FIELD_GAP = 0.7
ARC_STEPS = 12  # polygon segments per 90 degrees of arc
KINDS = ("open", "corridor", "gap", "curve", "uturn", "field", "squeeze")
TURN_KINDS = ("curve", "uturn")

COURSES: dict[str, list[str]] = {
    "appld": ["open", "corridor", "gap", "curve", "open"],
    "appli-train": ["open", "corridor", "curve", "field", "gap", "open"],
    "appli-unseen": ["field", "gap", "curve", "open", "corridor", "open"],
    "all": ["open", "corridor", "gap", "curve", "field", "uturn", "corridor"],
    # the seed's cycle-of-learning deployments (Sec. 8): Env. 1 open space, Env. 2 narrow gap, Env. 3 narrow
    # corridor with an extra-narrow part, Env. 4 obstacle field
    "env1": ["open", "open"],
    "env2": ["open", "gap", "open"],
    "env3": ["corridor", "squeeze", "corridor"],
    "env4": ["field", "field", "field"],
}

Point = tuple[float, float]


@dataclass
class _Region:
    kind: str
    right: list[Point]  # wall chain from the entry's right corner (0, -PORT/2) to the exit's right corner
    left: list[Point]  # wall chain from (0, PORT/2) to the exit's left corner
    exit: tuple[float, float, float]
    centre: list[Point]
    circles: list[tuple[float, float, float]] = field(default_factory=list)
    walls: list[tuple[float, float, float, float]] = field(default_factory=list)
    turn: str | None = None

    def polygon(self) -> list[Point]:
        return self.right + self.left[::-1]


def _funnel_chains(half: float, funnel: float, body: float) -> tuple[list[Point], list[Point], float]:
    length = 2 * funnel + body
    h0 = PORT / 2
    right = [(0.0, -h0), (funnel, -half), (funnel + body, -half), (length, -h0)]
    return right, [(x, -y) for x, y in right], length


def _arc(cx: float, cy: float, radius: float, a0: float, a1: float) -> list[Point]:
    n = max(2, math.ceil(abs(a1 - a0) / (math.pi / 2) * ARC_STEPS))
    return [(cx + radius * math.cos(a), cy + radius * math.sin(a)) for a in np.linspace(a0, a1, n + 1)]


def _point_segment_dist(px: float, py: float, seg: np.ndarray) -> float:
    d = seg[:, 2:] - seg[:, :2]
    t = np.clip(((px - seg[:, 0]) * d[:, 0] + (py - seg[:, 1]) * d[:, 1]) / np.maximum((d * d).sum(1), 1e-18), 0, 1)
    return float(np.hypot(seg[:, 0] + t * d[:, 0] - px, seg[:, 1] + t * d[:, 1] - py).min())


def _edges(poly: list[Point]) -> np.ndarray:
    p = np.asarray(poly, dtype=np.float64)
    return np.hstack([p, np.roll(p, -1, axis=0)])


def _inside(poly: list[Point] | np.ndarray, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
    """Even-odd point-in-polygon test, vectorised over points."""
    p = np.asarray(poly, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)[..., None]
    y = np.asarray(y, dtype=np.float64)[..., None]
    x1, y1 = p[:, 0], p[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    crosses = (y1 > y) != (y2 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
    return (np.count_nonzero(crosses & (x < xs), axis=-1) % 2) == 1


def _scatter(rng: np.random.Generator, region: _Region, x_range: tuple[float, float], count: int,
             radii: tuple[float, float], wall_gap: float, pair_gap: float, min_offset: float) -> None:
    """Rejection-sample `count` circles inside the footprint with the given clearances."""
    boundary = _edges(region.polygon())
    poly = region.polygon()
    for _ in range(count * 60):
        if len(region.circles) >= count:
            break
        r = float(rng.uniform(*radii))
        x = float(rng.uniform(*x_range))
        y = float(rng.uniform(-2.0, 2.0))
        if abs(y) - r < min_offset or not _inside(poly, x, y):
            continue
        if _point_segment_dist(x, y, boundary) < r + wall_gap:
            continue
        if any(math.hypot(x - cx, y - cy) < r + cr + pair_gap for cx, cy, cr in region.circles):
            continue
        region.circles.append((round(x, 4), round(y, 4), round(r, 4)))


def _build(kind: str, turn: str | None, rng: np.random.Generator) -> _Region:
    if kind in ("open", "field", "corridor", "gap"):
        half, funnel, body = {"open": (2.0, 1.0, 4.0), "field": (2.0, 1.0, 4.0),
                              "corridor": (0.45, 0.5, 4.0), "gap": (1.2, 0.6, 2.4)}[kind]
        right, left, length = _funnel_chains(half, funnel, body)
        region = _Region(kind, right, left, (length, 0.0, 0.0), [(0.0, 0.0), (length, 0.0)])
        if kind == "open":
            _scatter(rng, region, (funnel + 0.3, funnel + body - 0.3), 3, (0.15, 0.3), 0.1, 0.5, 1.0)
        elif kind == "field":
            _scatter(rng, region, (funnel + 0.2, funnel + body - 0.2), 14, (0.1, 0.2), FIELD_GAP, FIELD_GAP, 0.0)
        elif kind == "gap":
            x = funnel + body / 2
            mid = float(np.round(rng.uniform(-0.4, 0.4), 3))
            region.walls = [(x, -half, x, mid - 0.375), (x, mid + 0.375, x, half)]
        return region
    if kind == "squeeze":
        h0, half, narrow = PORT / 2, 0.45, 0.325
        right = [(0.0, -h0), (0.5, -half), (2.0, -half), (2.0, -narrow), (3.5, -narrow), (3.5, -half),
                 (5.0, -half), (5.5, -h0)]
        return _Region(kind, right, [(x, -y) for x, y in right], (5.5, 0.0, 0.0), [(0.0, 0.0), (5.5, 0.0)])
    leg, w = 0.6, PORT / 2
    if kind == "curve":
        rc = 1.5
        right = [(0.0, -w)] + _arc(leg, rc, rc + w, -math.pi / 2, 0.0) + [(leg + rc + w, rc + leg)]
        left = [(0.0, w)] + _arc(leg, rc, rc - w, -math.pi / 2, 0.0) + [(leg + rc - w, rc + leg)]
        centre = [(0.0, 0.0)] + _arc(leg, rc, rc, -math.pi / 2, 0.0) + [(leg + rc, rc + leg)]
        region = _Region(kind, right, left, (leg + rc, rc + leg, math.pi / 2), centre)
    else:
        ru, side = 0.8, 1.2

        def chain(rad: float, y0: float) -> list[Point]:
            return ([(0.0, y0)] + _arc(leg, ru, rad, -math.pi / 2, 0.0)
                    + _arc(leg, ru + side, rad, 0.0, math.pi / 2) + [(0.0, ru + side + rad)])

        region = _Region(kind, chain(ru + w, -w), chain(ru - w, w), (0.0, 2 * ru + side, math.pi), chain(ru, 0.0))
    if turn == "right":
        region = _Region(kind, [(x, -y) for x, y in region.left], [(x, -y) for x, y in region.right],
                         (region.exit[0], -region.exit[1], -region.exit[2]), [(x, -y) for x, y in region.centre])
    region.turn = turn
    return region


def _parse_kind(text: str) -> tuple[str, str | None]:
    kind, _, turn = str(text).strip().lower().partition(":")
    if kind not in KINDS:
        raise WorldError(f"unknown course region {text!r}; known kinds: {', '.join(KINDS)} "
                         "(turns may be written curve:left, curve:right, uturn:left, uturn:right)")
    if turn and (kind not in TURN_KINDS or turn not in ("left", "right")):
        raise WorldError(f"region {text!r}: only curve and uturn take a direction, left or right")
    return kind, turn or None


def _to_world(points: list[Point], pose: tuple[float, float, float]) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.column_stack([pose[0] + c * p[:, 0] - s * p[:, 1], pose[1] + s * p[:, 0] + c * p[:, 1]])


def _compose(pose: tuple[float, float, float], local: tuple[float, float, float]) -> tuple[float, float, float]:
    x, y = _to_world([local[:2]], pose)[0]
    yaw = math.atan2(math.sin(pose[2] + local[2]), math.cos(pose[2] + local[2]))
    return (float(x), float(y), yaw)


def _orient(seg: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Signed area of (seg start, seg end, q): which side of the segment q lies on."""
    return ((seg[..., 2] - seg[..., 0]) * (q[..., 1] - seg[..., 1])
            - (seg[..., 3] - seg[..., 1]) * (q[..., 0] - seg[..., 0]))


def _overlap(a: np.ndarray, b: np.ndarray, tol: float = 1e-6) -> bool:
    """True when the interiors of simple polygons a and b overlap (touching edges do not count)."""
    if (a[:, 0].max() <= b[:, 0].min() + tol or b[:, 0].max() <= a[:, 0].min() + tol
            or a[:, 1].max() <= b[:, 1].min() + tol or b[:, 1].max() <= a[:, 1].min() + tol):
        return False
    ea, eb = _edges(a.tolist())[:, None, :], _edges(b.tolist())[None, :, :]
    d1, d2 = _orient(eb, ea[..., 0:2]), _orient(eb, ea[..., 2:4])
    d3, d4 = _orient(ea, eb[..., 0:2]), _orient(ea, eb[..., 2:4])
    # A proper crossing has both segments' endpoints strictly on opposite sides of the other segment.
    if np.any((d1 * d2 < -tol) & (d3 * d4 < -tol)):
        return True
    for p, e_other, other in ((a, _edges(b.tolist()), b), (b, _edges(a.tolist()), a)):
        probes = np.vstack([p, (p + np.roll(p, -1, axis=0)) / 2])
        for (x, y), inside in zip(probes, _inside(other, probes[:, 0], probes[:, 1])):
            if inside and _point_segment_dist(x, y, e_other) > tol:
                return True
    return False


def _layout(regions: list[_Region]) -> tuple[list[tuple[float, float, float]], list[np.ndarray]] | None:
    poses, polys = [], []
    pose = (0.0, 0.0, 0.0)
    for region in regions:
        poses.append(pose)
        polys.append(_to_world(region.polygon(), pose))
        pose = _compose(pose, region.exit)
    for i, j in itertools.combinations(range(len(polys)), 2):
        if _overlap(polys[i], polys[j]):
            return None
    poses.append(pose)
    return poses, polys


def _turn_candidates(n_free: int, limit: int = 512) -> list[tuple[str, ...]]:
    """Turn directions to try, nearest first to the alternating pattern (left, right, left, ...)."""
    default = ["left" if k % 2 == 0 else "right" for k in range(n_free)]
    flip = {"left": "right", "right": "left"}
    out: list[tuple[str, ...]] = []
    for n_flips in range(n_free + 1):
        for idx in itertools.combinations(range(n_free), n_flips):
            out.append(tuple(flip[d] if k in idx else d for k, d in enumerate(default)))
            if len(out) >= limit:
                return out
    return out


def make_course(kinds: list[str], seed: int = 0, name: str | None = None) -> World:
    """Chain regions `kinds` into one closed course World; start inside the first entry, goal inside the last exit."""
    if isinstance(kinds, str) or not kinds:
        raise WorldError(f"a course needs a non-empty list of region kinds ({', '.join(KINDS)})")
    parsed = [_parse_kind(k) for k in kinds]
    free = [i for i, (kind, turn) in enumerate(parsed) if kind in TURN_KINDS and turn is None]
    layout = None
    for combo in _turn_candidates(len(free)):
        turns = dict(zip(free, combo))
        regions = [_build(kind, turns.get(i, turn), np.random.default_rng([int(seed), i]))
                   for i, (kind, turn) in enumerate(parsed)]
        layout = _layout(regions)
        if layout is not None:
            break
    if layout is None:
        raise WorldError(f"course {'+'.join(kinds)} overlaps itself for every turn direction; "
                         "put straight regions between turns or reorder the regions")
    poses, polys = layout
    circles, segments, centre, meta_regions = [], [], [], []
    for i, (region, pose, poly) in enumerate(zip(regions, poses, polys)):
        for chain in (region.right, region.left):
            pts = _to_world(chain, pose)
            segments.append(np.hstack([pts[:-1], pts[1:]]))
        if region.walls:
            w = np.asarray(region.walls, dtype=np.float64)
            segments.append(np.hstack([_to_world(w[:, :2].tolist(), pose), _to_world(w[:, 2:].tolist(), pose)]))
        if region.circles:
            c = np.asarray(region.circles, dtype=np.float64)
            circles.append(np.column_stack([_to_world(c[:, :2].tolist(), pose), c[:, 2]]))
        centre.append(_to_world(region.centre, pose))
        entry = _to_world([(0.0, 0.0)], pose)[0]
        info = {"kind": region.kind, "index": i, "polygon": np.round(poly, 6).tolist(),
                "entry": [float(entry[0]), float(entry[1]), pose[2]], "exit": list(poses[i + 1])}
        if region.turn:
            info["turn"] = region.turn
        meta_regions.append(info)
    # Close the course behind the start and beyond the goal.
    for pose in (poses[0], poses[-1]):
        ends = _to_world([(0.0, -PORT / 2), (0.0, PORT / 2)], pose)
        segments.append(ends.reshape(1, 4))
    s0, g0 = poses[0], poses[-1]
    start = Pose2D(s0[0] + INSET * math.cos(s0[2]), s0[1] + INSET * math.sin(s0[2]), s0[2])
    goal = (g0[0] - INSET * math.cos(g0[2]), g0[1] - INSET * math.sin(g0[2]))
    path = np.vstack(centre)
    path = np.vstack([[start.x, start.y], path[1:-1], [goal[0], goal[1]]])
    keep = np.concatenate([[True], np.hypot(*np.diff(path, axis=0).T) > 1e-9])
    meta = {"source": "course", "kinds": [k if t is None else f"{k}:{t}" for k, t in parsed],
            "seed": int(seed), "regions": meta_regions}
    return World(name or "course:" + "+".join(kinds), np.vstack(circles) if circles else np.zeros((0, 3)),
                 np.vstack(segments), start, goal, reference_path=path[keep], meta=meta)


def load_course(name: str, seed: int = 0) -> World:
    """The named course from COURSES."""
    if name not in COURSES:
        raise WorldError(f"unknown course {name!r}; known courses: {', '.join(COURSES)}")
    world = make_course(COURSES[name], seed=seed, name=f"course:{name}")
    world.meta["course"] = name
    return world


def region_at(world: World, x: float, y: float) -> str | None:
    """The kind of the course region containing (x, y), or None outside every region (or not a course)."""
    for region in world.meta.get("regions", []):
        if bool(_inside(region["polygon"], x, y)):
            return str(region["kind"])
    return None


def region_track(world: World, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The course-region index (in course order) at each point of a drive: the region containing it (the first
    one on a shared boundary), else the last region entered before it, else -1 (not yet in any region)."""
    regions = world.meta.get("regions", [])
    if not regions:
        raise WorldError(f"{world.name} is not a course of named regions")
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    label = np.full(len(x), -1)
    for i in reversed(range(len(regions))):  # the first region in course order wins on a shared boundary
        label[np.asarray(_inside(regions[i]["polygon"], x, y), dtype=bool)] = i
    seen = np.maximum.accumulate(np.where(label >= 0, np.arange(len(x)), -1))
    return np.where(seen >= 0, label[np.maximum(seen, 0)], -1)


def time_in_regions(world: World, t: np.ndarray, x: np.ndarray, y: np.ndarray) -> list[float]:
    """Seconds spent in each region of a course, in course order, from a logged drive (t, x, y).

    Each log interval is credited to the region holding its start point; intervals outside every region (the
    start and goal insets) go to the last region entered (the first region before any is entered), so the
    parts add up to the drive's duration."""
    label = np.maximum(region_track(world, x, y), 0)
    return np.bincount(label[:-1], weights=np.diff(np.asarray(t, dtype=np.float64)),
                       minlength=len(world.meta["regions"])).tolist()
