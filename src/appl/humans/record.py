"""Record interaction segments from any driver of the simulated robot."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from appl.datasets.interaction import Segment, SegmentRecorder
from appl.episode.runner import EpisodeConfig, Simulation
from appl.world.world import World

Driver = Callable[[float, np.ndarray, np.ndarray], tuple[float, float]]


def record_tick(sim: Simulation, rec: SegmentRecorder, goal, driver: Driver | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One controller tick driven by `driver(t, pose, vel)` (None: move_base drives), recorded with the scan,
    odometry, the command that went out and the global plan in force. Returns (scan, pose, vel) of the tick."""
    scan = sim.sense().copy()
    pose, vel = sim.odometry()
    vel = np.array(vel)
    t = sim.t
    sim.tick(None if driver is None else driver(t, pose, vel))
    rec.add(t, scan, pose, vel, sim.cmd, goal, sim.nav.plan)
    return scan, pose, vel


def record_drive(world: World, driver: Driver, seed: int = 0, config: EpisodeConfig | None = None,
                 kind: str = "demonstration", meta: dict | None = None) -> tuple[Segment, str]:
    """Let `driver(t, pose, vel) -> (v, w)` drive one trial at the controller rate and record every step with
    what the planner needs to be queried again offline (scan, odometry, goal, the global plan in force).
    Returns the segment and the trial's outcome."""
    sim = Simulation(world, seed, config or EpisodeConfig())
    rec = SegmentRecorder(kind, {"world": world.name, "seed": seed, "nav_bounds": list(world.bounds), **(meta or {})})
    while not sim.done:
        record_tick(sim, rec, world.goal, driver)
    seg = rec.segment()
    seg.meta["outcome"] = sim.outcome
    seg.meta["time"] = sim.t_end
    return seg, sim.outcome
