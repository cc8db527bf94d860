"""The APPL meta-environment as a Gymnasium `Env` (seed Sec. 3 and 7).

Meta-state s_t = (x_t, theta_{t-1}): x_t is the laser scan capped at `scan_cap` metres (seed: 2 m) and the
relative angle of a local goal `local_goal_lookahead` metres ahead on the global plan (seed: 1 m).
Encoded as float32: scan / scan_cap in [0, 1] (no return = 1), angle / pi in [-1, 1], theta_{t-1} normalised
to [-1, 1].

Meta-action: theta in Theta, normalised to [-1, 1] (integer parameters rounded, everything clipped to Theta:
NaN maps to the default, +-inf to the bounds). One meta-step runs the navigation stack with theta for
`period` seconds (seed: 2 s; the released code: 1 s).

Reward R = c_f R_f + c_p R_p + c_c R_c (seed Sec. 7.1): R_f = -1 per step before the goal (0 on the terminal
step), R_p = (p_{t+1} - p_t) . (beta - p_t) / |beta - p_t| (progress towards the goal; `progress_axis="y"`
projects on +y instead, the seed's BARN simplification), R_c = -1 / d(p_{t+1}) with d the smallest laser range.
Terminal on success or collision; truncated at the time limit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from appl.episode.runner import EpisodeConfig, Simulation
from appl.nav.params import APPL_SPACE, ParamSpace
from appl.policies.observation import encode_observation, meta_observation
from appl.world.world import World


@dataclass
class MetaEnvConfig:
    """The meta-environment (seed Sec. 3 and 7.1).

    worlds: a world spec for `appl.world.registry.resolve_worlds` (or pass a list of worlds to the env).
    period: seconds of navigation per meta-step (seed: 2 s; the released code: 1 s).
    scan_cap: metres at which the encoded scan saturates (seed: 2 m).
    c_f, c_p, c_c: the reward weights of R_f, R_p and R_c.
    progress_axis: "goal" (the seed's general R_p) or "y" (the seed's BARN simplification).
    min_range_floor: d is floored here so R_c stays finite when a beam reads about 0.
    collision_penalty: extra cost of a collision (0 = the seed's reward exactly). With collisions ending the
        episode, the seed's -1 per step makes an early crash cheaper than a slow success; (time limit + 20 s) /
        period prices a crash like a failed trial of the applr-paper protocol.
    episode: the trial itself (time limit, success rule, local-goal lookahead, robot, laser, stack).
    """

    worlds: str = "gen:0-19"
    period: float = 2.0
    scan_cap: float = 2.0
    c_f: float = 1.0
    c_p: float = 1.0
    c_c: float = 0.1
    progress_axis: str = "goal"
    min_range_floor: float = 0.05
    collision_penalty: float = 0.0
    episode: EpisodeConfig = field(default_factory=lambda: EpisodeConfig(time_limit=50.0))


class MetaNavEnv(gym.Env):
    """s_t -> theta_t -> (navigate `period` s) -> r_t, s_{t+1}. Worlds are sampled uniformly per episode."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(self, config: MetaEnvConfig | None = None, worlds: list[World] | None = None,
                 space: ParamSpace = APPL_SPACE, render_mode: str | None = None, barn_root=None):
        self.cfg = cfg = config or MetaEnvConfig()
        if worlds is None:
            from appl.world.registry import resolve_worlds

            worlds = resolve_worlds(cfg.worlds, barn_root=barn_root)
        if not worlds:
            raise ValueError("the meta-environment needs at least one world")
        self.worlds = list(worlds)
        self.space = space
        self.render_mode = render_mode
        n = cfg.episode.laser.beams
        self.observation_space = gym.spaces.Box(
            low=np.concatenate([np.zeros(n), [-1.0], -np.ones(space.dim)]).astype(np.float32),
            high=np.ones(n + 1 + space.dim, dtype=np.float32), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(space.dim,), dtype=np.float32)
        self.sim: Simulation | None = None
        self._geometries: dict[int, object] = {}

    # ------------------------------------------------------------------------------------------ helpers
    def _obs(self) -> np.ndarray:
        return encode_observation(self.sim.observe(), self.space, self.cfg.scan_cap)

    def _info(self) -> dict:
        sim = self.sim
        return {"world": sim.world.name, "t": sim.t, "outcome": sim.outcome, "theta": sim.theta.copy(),
                "recoveries": sim.nav.n_recoveries}

    # ------------------------------------------------------------------------------------------ Env API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        i = int(options.get("world_index", self.np_random.integers(len(self.worlds))))
        world = self.worlds[i]
        geom = self._geometries.get(i)
        trial_seed = int(self.np_random.integers(2**31 - 1))
        self.sim = Simulation(world, trial_seed, self.cfg.episode, self.space, geom)
        self._geometries[i] = self.sim.geometry
        self.sim.set_params(self.space.default)
        return self._obs(), self._info()

    def step(self, action):
        if self.sim is None:
            raise RuntimeError("call reset() before step()")
        sim, cfg = self.sim, self.cfg
        theta = self.space.denormalize(np.asarray(action, dtype=np.float64))
        sim.set_params(theta)
        p0 = sim.pose()[:2]
        goal = np.array(sim.world.goal)
        t_end = sim.t + cfg.period
        while not sim.done and sim.t + 1e-9 < t_end:
            sim.tick()
        p1 = sim.pose()[:2]
        terminated = sim.outcome in ("success", "collision")
        truncated = sim.outcome == "timeout"
        r_f = 0.0 if terminated else -1.0  # seed: 1(s_t is terminal) - 1
        if cfg.progress_axis == "y":
            r_p = float(p1[1] - p0[1])
        else:
            to_goal = goal - p0
            dist = float(np.linalg.norm(to_goal))
            r_p = float((p1 - p0) @ to_goal / dist) if dist > 1e-9 else 0.0
        scan = sim.sense() if not sim.done else sim.laser.scan(*sim.pose())
        d = max(float(np.min(scan)) if np.isfinite(scan).any() else cfg.scan_cap, cfg.min_range_floor)
        r_c = -1.0 / d
        reward = cfg.c_f * r_f + cfg.c_p * r_p + cfg.c_c * r_c
        if sim.outcome == "collision":
            reward -= cfg.collision_penalty
        info = self._info()
        info.update(r_f=r_f, r_p=r_p, r_c=r_c)
        if sim.done:
            info["episode_time"] = sim.t_end
        obs = self._obs() if not sim.done else self._terminal_obs(scan)
        return obs, float(reward), terminated, truncated, info

    def _terminal_obs(self, scan: np.ndarray) -> np.ndarray:
        """The final meta-state: the scan at the end pose (the simulation has stopped ticking)."""
        sim = self.sim
        obs = meta_observation(sim.t_end, scan, sim.angles, sim.odometry()[0], (0.0, 0.0), sim.world.goal, sim.nav.plan,
                               sim.theta, self.cfg.episode.local_goal_lookahead)
        return encode_observation(obs, self.space, self.cfg.scan_cap)

    def render(self):
        if self.render_mode != "rgb_array" or self.sim is None:
            return None
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from appl.episode.render import draw_run

        res = self.sim.result()
        fig, ax = plt.subplots(figsize=(4, 8))
        draw_run(ax, self.sim.world, res.log, self.sim.nav.global_, self.sim.nav.plan, self.sim.nav.padded)
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        plt.close(fig)
        return img
