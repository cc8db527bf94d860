"""`appl bench`: speed figures, one line each, medians over worlds, the peer side by side in the same run.

  real-time factor of the full stack (laser + costmaps + navfn + TrajectoryPlanner + move_base) per core,
  at the Jackal defaults and at the largest sample counts of Theta; microseconds per component call;
  the simulator alone (physics + 720-beam laser) and ir-sim stepping the same obstacles with a 720-beam lidar.

Worlds: BARN when the dataset is found (spread over the difficulty order), generated worlds otherwise.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from appl.episode.runner import EpisodeConfig, run_episode
from appl.nav.params import APPL_SPACE
from appl.policies.base import FixedPolicy
from appl.robot.geometry import Geometry
from appl.robot.jackal import Jackal, JackalConfig, RobotState
from appl.robot.laser import Laser, LaserConfig
from appl.world.world import World, WorldError


def bench_worlds(quick: bool, barn_root=None) -> list[World]:
    from appl.world.barn import load_barn_world

    ids = [0, 150] if quick else [0, 50, 100, 150, 200, 250]
    try:
        return [load_barn_world(i, barn_root) for i in ids]
    except WorldError:
        from appl.world.generator import generate_world

        return [generate_world(s) for s in range(len(ids))]


def stack_rtf(worlds: list[World], theta: np.ndarray, sim_seconds: float, seed: int = 0,
              planner_frequency: float | None = None) -> dict:
    """Full-stack real-time factor per world (episodes capped at `sim_seconds`)."""
    rtfs, walls, comp = [], [], {}
    cfg = EpisodeConfig(time_limit=sim_seconds)
    if planner_frequency is not None:
        cfg.nav.planner_frequency = planner_frequency
    for i, w in enumerate(worlds):
        geom = Geometry(w)
        run_episode(w, FixedPolicy(theta), seed=seed + i, config=EpisodeConfig(time_limit=0.5), geometry=geom)
        t0 = time.perf_counter()
        res = run_episode(w, FixedPolicy(theta), seed=seed + i, config=cfg, geometry=geom)
        wall = time.perf_counter() - t0
        walls.append(wall * (20.0 / res.time))  # wall time per 20 simulated seconds
        rtfs.append(res.time / wall)
        for k, v in res.stack.timing.items():
            n = max(res.stack.calls[k], 1)
            comp.setdefault(k, []).append(1e6 * v / n)
    return {"rtf": statistics.median(rtfs), "rtf_all": rtfs, "wall_per_20s": statistics.median(walls),
            "us_per_call": {k: statistics.median(v) for k, v in comp.items()}}


def sim_only_rtf(world: World, sim_seconds: float, dt_laser: float = 0.05) -> float:
    """Our simulator without the navigation stack: Jackal physics at 10 ms and the 720-beam laser at 20 Hz."""
    geom = Geometry(world)
    rng = np.random.default_rng(0)
    robot = Jackal(JackalConfig(), RobotState(world.start.x, world.start.y, world.start.yaw), rng)
    laser = Laser(LaserConfig(), geom, rng)
    n_ctrl = int(sim_seconds / dt_laser)
    t0 = time.perf_counter()
    for _ in range(n_ctrl):
        s = robot.state
        laser.scan(s.x, s.y, s.yaw)
        robot.command(0.5, 0.0)
        for _k in range(5):
            robot.step()
            geom.clearance(s.x, s.y, s.yaw, 0.21, 0.165, 0.05)
    return sim_seconds / (time.perf_counter() - t0)


def run_bench(quick: bool = False, barn_root=None, peer: bool = True) -> dict:
    worlds = bench_worlds(quick, barn_root)
    sim_s = 10.0 if quick else 20.0
    src = worlds[0].meta.get("source", "generated")
    print(f"appl bench: {len(worlds)} {src} worlds, {sim_s:.0f} simulated s each, 1 process (medians)")
    out: dict = {}
    d = stack_rtf(worlds, APPL_SPACE.default, sim_s)
    out["defaults"] = d
    print(f"real-time factor (Jackal defaults, 1 core): {d['rtf']:.0f}x   "
          f"[min {min(d['rtf_all']):.0f}x, max {max(d['rtf_all']):.0f}x]")
    print(f"wall time per 20 simulated seconds (Jackal defaults): {d['wall_per_20s']:.3f} s")
    largest = APPL_SPACE.validate({"vx_samples": 20, "vtheta_samples": 60}, "raise")
    big = stack_rtf(worlds[:1] if quick else worlds[:3], largest, sim_s)
    out["largest_samples"] = big
    print(f"real-time factor (vx_samples 20, vtheta_samples 60, 1 core): {big['rtf']:.0f}x")
    slow = stack_rtf(worlds[:1] if quick else worlds[:3], APPL_SPACE.default, sim_s, planner_frequency=5.0)
    out["planner_5hz"] = slow
    print(f"real-time factor (Jackal defaults but navfn at 5 Hz instead of 20, a named option): {slow['rtf']:.0f}x")
    for k in ("local_planner", "navfn", "local_costmap", "global_costmap", "laser"):
        if k in d["us_per_call"]:
            extra = f" (largest samples: {big['us_per_call'][k]:.0f} us)" if k == "local_planner" else ""
            print(f"us per call, {k.replace('_', ' ')}: {d['us_per_call'][k]:.0f} us{extra}")
    ours = sim_only_rtf(worlds[0], sim_s)
    out["sim_only_rtf"] = ours
    print(f"real-time factor, simulator only (10 ms physics + 720-beam laser at 20 Hz): {ours:.0f}x")
    if peer:
        try:
            from appl.bench_peer import irsim_available, irsim_rtf
        except ImportError:
            irsim_available = None  # noqa: N806
        if irsim_available is None or not irsim_available():
            print("ir-sim: not installed (pip install 'appl[bench]' to compare)")
        else:
            p = irsim_rtf(worlds[0], sim_s)
            out["irsim"] = p
            # per laser scan: the peer steps once per scan at its dt
            ratio = ours / p["rtf"] * (0.05 / p["dt"]) if p["rtf"] > 0 else math.nan
            print(f"real-time factor, ir-sim {p.get('irsim_version', '')} (dt {p['dt']} s, 720-beam lidar, same "
                  f"{p['n_obstacles']} obstacles): {p['rtf']:.0f}x")
            print(f"scans per wall second, ours / ir-sim: {ratio:.1f}x "
                  f"(ours {ours / 0.05:.0f}/s, ir-sim {p['rtf'] / p['dt']:.0f}/s)")
    return out
