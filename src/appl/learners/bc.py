"""Behaviour cloning of planner parameters (seed Eq. 2, APPLD Sec. 4.1.2):

    theta* = argmin_theta  sum_i || a_i - G_theta(x_i) ||_H

G_theta(x_i) is the real navigation stack queried on the recorded states, open loop, as the authors' code did
with a rosbag replay (appl_reference Part B 2.4): a fresh move_base with the candidate parameters is fed the
recorded scans and odometry of the segment in order, so its costmaps are rebuilt from the scans (inflated with
the candidate inflation_radius) and navfn re-plans from the recorded goal; its cmd_vel at every step is
compared with the driver's. When move_base publishes nothing at a step, its last command counts if it is at
most `stale` seconds old, else zero (the authors' 0.25 s rule). H = diag(h_v, h_w), default I (MSE_v + MSE_w).

The minimisation is CMA-ES (pycma), bounded, in the authors' normalised box [0, 10]^d with x0 = 5, sigma0 = 2
and population 12 (Part B 2.5), mapped linearly onto the bounds of the given parameter space: APPLD and APPLI
pass their `bc_space` (by default `appld8-vt4`, nav/params.py); candidates of a generation are evaluated in
parallel: a local process pool (backend "local", `workers` processes) or Ray tasks (backend "ray", on
`ray_address` or a local Ray), the segment put once in Ray's object store. The authors ran up to 800
generations (Part B 2.5); the experiments default to `EXPERIMENT_CMA_ITERS` (docs/deviations.md gives the
budget's measured learning times).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from appl.datasets.interaction import Segment
from appl.meta import spawn_pool_possible
from appl.nav.move_base import NavConfig, NavigationStack
from appl.nav.params import APPL_SPACE, ParamSpace
from appl.robot.laser import LaserConfig, scan_points


def segment_bounds(seg: Segment, margin: float = 6.0) -> tuple[float, float, float, float]:
    pts = np.vstack([seg.pose[:, :2], seg.goal, seg.plan_xy if len(seg.plan_xy) else seg.goal])
    return (float(pts[:, 0].min() - margin), float(pts[:, 1].min() - margin), float(pts[:, 0].max() + margin),
            float(pts[:, 1].max() + margin))


def replay_commands(seg: Segment, theta: np.ndarray, space: ParamSpace = APPL_SPACE, nav: NavConfig | None = None,
                    laser: LaserConfig | None = None, stale: float = 0.25) -> np.ndarray:
    """The stack's cmd_vel (n, 2) at every recorded step, open loop, with parameters theta."""
    laser = laser or LaserConfig()
    if seg.scan.shape[1] != laser.beams:
        raise ValueError(f"segment has {seg.scan.shape[1]} beams; the laser model has {laser.beams}")
    goal = tuple(seg.goal[0])
    start_yaw = math.atan2(goal[1] - seg.pose[0, 1], goal[0] - seg.pose[0, 0])
    # the recording's own navigation bounds make the replay exact; a real robot's bag falls back to its poses
    bounds = tuple(seg.meta["nav_bounds"]) if "nav_bounds" in seg.meta else segment_bounds(seg)
    stack = NavigationStack(bounds, goal, start_yaw, np.asarray(theta), nav or NavConfig(), space)
    out = np.zeros((len(seg), 2))
    last, last_t = (0.0, 0.0), -math.inf
    t0 = float(seg.t[0])
    for i in range(len(seg)):
        sensor_xy, hits = scan_points(laser, seg.scan[i], *seg.pose[i])
        t = float(seg.t[i]) - t0
        stack.update_costmaps(t, seg.pose[i], sensor_xy, hits)
        cmd = stack.control(t, seg.pose[i], (float(seg.vel[i, 0]), float(seg.vel[i, 1])))
        if cmd is not None:
            last, last_t = cmd, t
        out[i] = last if t - last_t <= stale + 1e-9 else (0.0, 0.0)
    return out


def bc_loss(seg: Segment, theta: np.ndarray, space: ParamSpace = APPL_SPACE, h: tuple[float, float] = (1.0, 1.0),
            nav: NavConfig | None = None) -> float:
    """mean_i (h_v (v_i - v_i^G)^2 + h_w (w_i - w_i^G)^2): the seed's Eq. 2 with H = diag(h)."""
    g = replay_commands(seg, theta, space, nav)
    err = seg.action - g
    return float(np.mean(h[0] * err[:, 0] ** 2 + h[1] * err[:, 1] ** 2))


# generations per context in the experiments (`appl experiment ... --cma-iters`), see the module docstring
EXPERIMENT_CMA_ITERS = 40

# the box behaviour cloning searches by default: the authors' bounds with at least 4 angular samples
# (nav/params.py APPLD_BC_VT4_SPACE); "appld8" is the authors' box exactly
DEFAULT_BC_SPACE = "appld8-vt4"

# the box every library was cloned in before the box was a setting (APPLR's ranges): saved settings without
# "bc_space" mean it
LEGACY_BC_SPACE = "appl8"


def saved_settings(config: dict | None) -> dict:
    """The settings a saved APPLD / APPLI library records, with the box it was cloned in made explicit."""
    return {"bc_space": LEGACY_BC_SPACE, **(config or {})}


@dataclass
class CMAConfig:
    popsize: int = 12
    maxiter: int = 60
    sigma0: float = 2.0
    seed: int = 0
    tolfun: float = 1e-11
    workers: int = 0  # local backend: 0 = all cores; 1 = in process
    backend: str = "local"  # "local" (process pool) or "ray"
    ray_address: str | None = None  # ray backend: a cluster address, None = start or join a local Ray

    def budget(self) -> dict:
        """The settings that shape the result (not where it runs): what decides whether saved sets can be reused."""
        return {k: getattr(self, k) for k in ("popsize", "maxiter", "sigma0", "seed", "tolfun")}


def _loss_task(args) -> float:
    seg, theta, space, h, nav = args
    return bc_loss(seg, theta, space, h, nav)


def _ray_evaluator(seg: Segment, space: ParamSpace, h: tuple[float, float], nav: NavConfig | None,
                   address: str | None):
    """thetas -> losses as Ray tasks; the segment travels once, through the object store."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("the ray backend needs Ray: pip install 'appl[distributed]'") from None
    if not ray.is_initialized():
        ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    remote_loss = ray.remote(bc_loss)
    seg_ref = ray.put(seg)

    def evaluate_all(thetas: list[np.ndarray]) -> list[float]:
        return ray.get([remote_loss.remote(seg_ref, th, space, h, nav) for th in thetas])

    return evaluate_all


def clone_parameters(seg: Segment, space: ParamSpace = APPL_SPACE, cfg: CMAConfig | None = None,
                     h: tuple[float, float] = (1.0, 1.0), nav: NavConfig | None = None,
                     x0: np.ndarray | None = None, log=None) -> tuple[np.ndarray, float, list[float]]:
    """CMA-ES over Theta (normalised to [0, 10]^d). Returns (theta*, its loss, best loss per generation)."""
    import cma

    cfg = cfg or CMAConfig()
    lo, hi = space.low, space.high

    def to_theta(z: np.ndarray) -> np.ndarray:
        return space.validate(lo + np.clip(z, 0, 10) / 10.0 * (hi - lo), "clip")

    z0 = np.full(space.dim, 5.0) if x0 is None else 10.0 * (space.validate(x0, "clip") - lo) / (hi - lo)
    es = cma.CMAEvolutionStrategy(z0, cfg.sigma0, {"bounds": [0, 10], "popsize": cfg.popsize, "maxiter": cfg.maxiter,
                                                    "tolfun": cfg.tolfun, "seed": cfg.seed + 1, "verbose": -9})
    if cfg.backend not in ("local", "ray"):
        raise ValueError(f"unknown CMA-ES backend {cfg.backend!r}; use 'local' or 'ray'")
    workers = cfg.workers or os.cpu_count() or 1
    pool = None
    evaluate_all = None
    if cfg.backend == "ray":
        evaluate_all = _ray_evaluator(seg, space, h, nav, cfg.ray_address)
    elif workers > 1 and spawn_pool_possible():  # a script read from stdin cannot start spawned workers
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(workers)
    best_theta, best_loss, history = space.validate(to_theta(z0), "clip"), math.inf, []
    try:
        while not es.stop():
            zs = es.ask()
            thetas = [to_theta(np.asarray(z)) for z in zs]
            if evaluate_all is not None:
                losses = evaluate_all(thetas)
            else:
                tasks = [(seg, th, space, h, nav) for th in thetas]
                losses = pool.map(_loss_task, tasks, chunksize=1) if pool else [_loss_task(t) for t in tasks]
            es.tell(zs, losses)
            i = int(np.argmin(losses))
            if losses[i] < best_loss:
                best_loss, best_theta = float(losses[i]), thetas[i]
            history.append(best_loss)
            if log:
                log(f"generation {len(history)}: best loss {best_loss:.5f}")
    finally:
        if pool:
            pool.close()
            pool.join()
    return best_theta, best_loss, history
