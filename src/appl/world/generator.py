"""New BARN-like worlds from the published cellular-automaton procedure (BARN README, last section).

Exact choices where the description leaves room:
- Smoothing is synchronous (all counts come from the previous pass); rows 0 and 29 stay walls. Cells beyond the
  top/bottom count as filled; cells beyond the left/right edges (columns -1 and 30) count as FREE, because the
  corridor is open at both ends (the robot enters from the empty enclosure and leaves into open space) and
  counting them filled would grow walls across the entrance and the exit.
- The C-space is the grid dilated by a 5x5 square (out-of-grid cells free), like BARN's cspace files. Its free
  cells are 8-connected and diagonal moves may cut the corner of blocked C-space cells, as the BARN paths do: the
  5x5 dilation already leaves more than 0.5 m between such a diagonal and any cylinder.
- A* state is (cell, heading); a move may change the heading by at most 45 degrees (the first move is free).
  Moving into a cell costs the step length (1 or sqrt 2) plus 5 / d, d = Euclidean distance in cells from that
  cell to the nearest occupied cell of the grid. The heuristic is the Euclidean distance to the end cell.
- A grid whose C-space does not connect column 0 to column 29, or where the turn-limited A* finds no path, is
  dropped and the next grid is drawn from the same generator, so a seed always gives the same world.

This rule leaves scattered obstacles, so dense fills rarely connect: about 96% of draws are kept at fill 0.15,
50-70% at 0.2, 5-10% at 0.25 and under 0.5% at 0.3 (BARN's own dense worlds are more clustered). A draw costs
about 0.15 ms; after MAX_ATTEMPTS draws (a few seconds) the generator gives up with a WorldError.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from scipy import ndimage

from appl.world.barn import world_from_grid
from appl.world.world import World, WorldError

SIZE = 30
MAX_ATTEMPTS = 20000
PENALTY = 5.0
# The 8 moves in angular order, so index distance 1 (mod 8) is a 45-degree turn.
_MOVES = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))


def _validate(fill: float, passes: int) -> None:
    if not (isinstance(fill, (int, float)) and 0.0 < float(fill) < 0.6):
        raise WorldError(f"generator fill must be a number in (0, 0.6) (got {fill!r})")
    if isinstance(passes, bool) or not isinstance(passes, (int, np.integer)) or not 0 <= passes <= 10:
        raise WorldError(f"generator passes must be an integer in 0..10 (got {passes!r})")


def _smooth(grid: np.ndarray) -> np.ndarray:
    padded = np.zeros((SIZE + 2, SIZE + 2), dtype=np.int64)
    padded[1:-1, 1:-1] = grid
    padded[0, :] = 1
    padded[-1, :] = 1
    counts = sum(padded[1 + dr:SIZE + 1 + dr, 1 + dc:SIZE + 1 + dc]
                 for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0))
    out = grid.copy()
    out[counts >= 5] = 1
    out[counts <= 1] = 0
    out[0, :] = 1
    out[-1, :] = 1
    return out


def _cspace(grid: np.ndarray) -> np.ndarray:
    return ndimage.binary_dilation(grid.astype(bool), structure=np.ones((5, 5), dtype=bool))


def _astar(free: np.ndarray, dist: np.ndarray, start: tuple[int, int], end: tuple[int, int]) -> np.ndarray | None:
    """Turn-limited 8-connected A* over free C-space cells; None when no path exists."""
    er, ec = end
    best: dict[tuple[int, int, int], float] = {}
    parent: dict[tuple[int, int, int], tuple[int, int, int] | None] = {}
    heap: list[tuple[float, float, tuple[int, int, int]]] = []
    for h in range(8):
        state = (start[0], start[1], h)
        best[state] = 0.0
        parent[state] = None
        heapq.heappush(heap, (math.hypot(start[0] - er, start[1] - ec), 0.0, state))
    while heap:
        _, g, state = heapq.heappop(heap)
        if g > best[state]:
            continue
        r, c, h = state
        if (r, c) == end:
            cells = []
            node: tuple[int, int, int] | None = state
            while node is not None:
                cells.append(node[:2])
                node = parent[node]
            return np.array(cells[::-1], dtype=np.int64)
        # The start is seeded with all 8 headings, so its first move is unconstrained.
        for nh in ((h + 7) % 8, h, (h + 1) % 8):
            dr, dc = _MOVES[nh]
            nr, nc = r + dr, c + dc
            if not (0 <= nr < SIZE and 0 <= nc < SIZE) or not free[nr, nc]:
                continue
            ng = g + math.hypot(dr, dc) + PENALTY / dist[nr, nc]
            nstate = (nr, nc, nh)
            if ng < best.get(nstate, math.inf):
                best[nstate] = ng
                parent[nstate] = state
                heapq.heappush(heap, (ng + math.hypot(nr - er, nc - ec), ng, nstate))
    return None


def generate_grid(seed: int, fill: float = 0.2, passes: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A BARN-like (30, 30) int64 grid and its (n, 2) int64 (row, col) A* path, deterministic in `seed`."""
    _validate(fill, passes)
    rng = np.random.default_rng(seed)
    for _ in range(MAX_ATTEMPTS):
        grid = np.ones((SIZE, SIZE), dtype=np.int64)
        grid[1:-1, :] = (rng.random((SIZE - 2, SIZE)) < fill).astype(np.int64)
        for _ in range(passes):
            grid = _smooth(grid)
        free = ~_cspace(grid)
        labels, _ = ndimage.label(free, structure=np.ones((3, 3), dtype=bool))
        common = np.intersect1d(labels[:, 0][labels[:, 0] > 0], labels[:, -1][labels[:, -1] > 0])
        if not len(common):
            continue
        start_rows = np.flatnonzero(np.isin(labels[:, 0], common))
        start_row = int(rng.choice(start_rows))
        end_rows = np.flatnonzero(labels[:, -1] == labels[start_row, 0])
        end_row = int(rng.choice(end_rows))
        dist = ndimage.distance_transform_edt(grid == 0)
        path = _astar(free, dist, (start_row, 0), (end_row, SIZE - 1))
        if path is not None:
            return grid, path
    raise WorldError(f"no solvable world after {MAX_ATTEMPTS} draws with fill={fill}, passes={passes}; "
                     "lower the fill (BARN used 0.15 to 0.30)")


def generate_world(seed: int, fill: float = 0.2, passes: int = 3, start_goal: str = "challenge") -> World:
    """A BARN-like World built from `generate_grid(seed, fill, passes)` exactly like a BARN world."""
    grid, path = generate_grid(seed, fill, passes)
    meta = {"source": "generator", "seed": int(seed), "fill": float(fill), "passes": int(passes)}
    return world_from_grid(grid, path, f"gen:{seed}", start_goal, meta)
