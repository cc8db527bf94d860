"""Record interaction segments from any driver of the simulated robot."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from appl.datasets.interaction import Segment, SegmentRecorder
from appl.episode.runner import EpisodeConfig, Simulation
from appl.world.world import World

Driver = Callable[[float, np.ndarray, np.ndarray], tuple[float, float]]


def record_drive(world: World, driver: Driver, seed: int = 0, config: EpisodeConfig | None = None,
                 kind: str = "demonstration", meta: dict | None = None) -> tuple[Segment, str]:
    """Let `driver(t, pose, vel) -> (v, w)` drive one trial at the controller rate and record every step with
    what the planner needs to be queried again offline (scan, odometry, goal, the global plan in force).
    Returns the segment and the trial's outcome."""
    sim = Simulation(world, seed, config or EpisodeConfig())
    rec = SegmentRecorder(kind, {"world": world.name, "seed": seed, "nav_bounds": list(world.bounds), **(meta or {})})
    while not sim.done:
        scan = sim.sense().copy()
        pose = sim.pose()
        s = sim.robot.state
        vel = np.array([s.v, s.w])
        cmd = driver(sim.t, pose, vel)
        t = sim.t
        sim.tick(cmd)
        rec.add(t, scan, pose, vel, cmd, world.goal, sim.nav.plan)
    seg = rec.segment()
    seg.meta["outcome"] = sim.outcome
    seg.meta["time"] = sim.t_end
    return seg, sim.outcome
