"""APPLR: Adaptive Planner Parameter Learning from Reinforcement (Xu et al., IROS 2021; seed Sec. 7).

A parameter policy pi_R(s_t) -> theta_t is learned with TD3 (Fujimoto et al. 2018, stable-baselines3's
implementation: twin critics, delayed actor updates, target policy smoothing) in the meta-environment
(appl.envs.meta_env). Exploration is Gaussian in the normalised action space with the seed's schedule shape:
sigma starts at 0.5 and decays linearly to 0.02 (the seed: over 4 M steps; here over `noise_decay_fraction` of
the run, since our runs are shorter), then stays there.

Parameters (APPLRConfig):
  env                the meta-environment: training worlds (seed: the 250 BARN training worlds with the APPLR
                     start/goal), period (seed: 2 s), reward weights, collision penalty, time limit, success line
  total_steps        meta-steps (transitions) to collect
  n_envs             parallel environments (subprocesses; 0 = all cores)
  net_arch           hidden layers of actor and critics
  learning_rate, gamma, tau, batch_size, buffer_size, learning_starts, policy_delay, target_policy_noise,
  target_noise_clip: TD3's settings; n_steps: n-step returns, as in the released code;
  gradient_steps: updates per collected step
  sigma_start, sigma_end, noise_decay_fraction: the exploration schedule
  checkpoint_every   steps between checkpoints (model, replay buffer and schedule state; `resume=True` continues)
  seed               seeds the networks, the exploration and the environments
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from appl.config import ConfigError, differences
from appl.envs.meta_env import MetaEnvConfig
from appl.episode.runner import EpisodeConfig
from appl.meta import run_record, write_json_atomic


def _applr_env() -> MetaEnvConfig:
    """The seed's BARN training set-up: APPLR start/goal, success past y = 10 m, 50 s, progress along +y, and a
    crash priced like a failed trial ((50 s + 20 s) / 2 s)."""
    return MetaEnvConfig(worlds="barn:train@applr", period=2.0, progress_axis="y", collision_penalty=35.0,
                         episode=EpisodeConfig(time_limit=50.0, success_y=10.0))


@dataclass
class APPLRConfig:
    env: MetaEnvConfig = field(default_factory=_applr_env)
    total_steps: int = 50_000
    n_envs: int = 0
    net_arch: tuple[int, ...] = (256, 256)
    learning_rate: float = 3e-4
    gamma: float = 0.95
    tau: float = 0.005
    batch_size: int = 128
    buffer_size: int = 200_000
    learning_starts: int = 1000
    policy_delay: int = 2
    target_policy_noise: float = 0.2
    target_noise_clip: float = 0.5
    n_steps: int = 4
    gradient_steps: int = 1
    sigma_start: float = 0.5
    sigma_end: float = 0.02
    noise_decay_fraction: float = 0.8
    checkpoint_every: int = 5000
    seed: int = 0

    def sigma(self, step: int) -> float:
        decay = max(1.0, self.noise_decay_fraction * self.total_steps)
        frac = min(1.0, step / decay)
        return self.sigma_start + (self.sigma_end - self.sigma_start) * frac


def _make_env(cfg: APPLRConfig, rank: int, barn_root, log_dir: str):
    def thunk():
        from stable_baselines3.common.monitor import Monitor

        from appl.envs.meta_env import MetaNavEnv

        env = MetaNavEnv(cfg.env, barn_root=barn_root)
        env.reset(seed=cfg.seed * 1000 + rank)
        return Monitor(env, os.path.join(log_dir, f"monitor_{rank}"), info_keywords=("outcome", "episode_time"))

    return thunk


def _atomic_sb3_save(save_fn, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    save_fn(str(tmp))
    produced = tmp if tmp.exists() else Path(str(tmp) + ".zip")  # SB3 appends .zip to model files
    os.replace(produced, path)


def train_applr(cfg: APPLRConfig, out: str | Path, resume: bool = True, barn_root=None, progress: bool = True,
                ray_address: str | None = None, use_ray: bool = False) -> Path:
    """Train (or continue training) APPLR; writes checkpoints, logs, the learning curve and `policy.pt`.

    With `use_ray`, the environments run in Ray actors (`ray_address`: None for a local Ray, 'auto' or
    host:port for a cluster) instead of local subprocesses; everything else is the same."""
    import torch
    from stable_baselines3 import TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.noise import NormalActionNoise, VectorizedActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from appl.nav.params import APPL_SPACE
    from appl.policies.neural import NeuralPolicy, mlp

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    n_envs = cfg.n_envs or os.cpu_count() or 1
    ckpt, rb_path, state_path = out / "checkpoint.zip", out / "replay_buffer.pkl", out / "state.json"
    cfg_path = out / "config.json"
    if resume and ckpt.exists() and cfg_path.exists():
        saved = json.loads(cfg_path.read_text())["applr"]
        diff = differences(saved, cfg, ignore=("total_steps", "checkpoint_every"), defaults=type(cfg)())
        if diff:
            raise ConfigError(f"{out} holds a run with other settings ({', '.join(diff)}); use another --out or "
                              "--no-resume")
    write_json_atomic(cfg_path, {"applr": asdict(cfg), **run_record(asdict(cfg), {"seed": cfg.seed})})

    envs = [_make_env(cfg, i, barn_root, str(out)) for i in range(n_envs)]
    if use_ray:
        from appl.learners.ray_vec_env import RayVecEnv

        vec = RayVecEnv(envs, address=ray_address)
    else:
        vec = SubprocVecEnv(envs) if n_envs > 1 else DummyVecEnv(envs)
    dim = vec.action_space.shape[0]
    noise = VectorizedActionNoise(NormalActionNoise(np.zeros(dim), cfg.sigma_start * np.ones(dim)), n_envs)
    logger = configure(str(out / "logs"), ["csv"])
    if resume and ckpt.exists():
        import warnings

        with warnings.catch_warnings():  # SB3 warns that n_steps is "ignored": the saved NStepReplayBuffer keeps it
            warnings.filterwarnings("ignore", message=".*n_steps.*")
            model = TD3.load(ckpt, env=vec, device="cpu")
        if rb_path.exists():
            model.load_replay_buffer(rb_path)
        model.action_noise = noise
        print(f"resuming {out} at step {model.num_timesteps}")
    else:
        model = TD3("MlpPolicy", vec, learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size,
                    learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma,
                    train_freq=1, gradient_steps=cfg.gradient_steps, action_noise=noise, n_steps=cfg.n_steps,
                    policy_delay=cfg.policy_delay, target_policy_noise=cfg.target_policy_noise,
                    target_noise_clip=cfg.target_noise_clip, policy_kwargs={"net_arch": list(cfg.net_arch)},
                    seed=cfg.seed, device="cpu")
    model.set_logger(logger)
    t_start = time.time()
    wall_before = json.loads(state_path.read_text())["wall_seconds"] if resume and state_path.exists() else 0.0

    class Schedule(BaseCallback):
        """The exploration schedule, checkpoints and a progress line."""

        def __init__(self) -> None:
            super().__init__()
            self.last_ckpt = model.num_timesteps
            self.bar = None

        def _on_training_start(self) -> None:
            if progress:
                from tqdm import tqdm

                self.bar = tqdm(total=cfg.total_steps, initial=model.num_timesteps, desc="APPLR", unit="step")

        def _on_step(self) -> bool:
            sigma = cfg.sigma(self.num_timesteps)
            for n in noise.noises:
                n._sigma = sigma * np.ones(dim)
            if self.bar is not None:
                self.bar.n = min(self.num_timesteps, cfg.total_steps)
                self.bar.set_postfix(sigma=f"{sigma:.3f}", refresh=False)
                self.bar.refresh()
            if self.num_timesteps - self.last_ckpt >= cfg.checkpoint_every:
                save_checkpoint()
                self.last_ckpt = self.num_timesteps
            return True

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()

    def save_checkpoint() -> None:
        _atomic_sb3_save(model.save, ckpt)
        _atomic_sb3_save(model.save_replay_buffer, rb_path)
        write_json_atomic(state_path, {"num_timesteps": model.num_timesteps, "sigma": cfg.sigma(model.num_timesteps),
                                       "wall_seconds": wall_before + time.time() - t_start})

    remaining = cfg.total_steps - model.num_timesteps
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=Schedule(), reset_num_timesteps=False)
        save_checkpoint()
    vec.close()
    # export the actor as a deployable appl policy (no SB3 needed to run it)
    net = mlp(vec.observation_space.shape[0], cfg.net_arch, dim)
    net.load_state_dict(model.actor.mu.state_dict())
    wall = wall_before + time.time() - t_start
    meta = {"algorithm": "TD3 (stable-baselines3)", "steps": int(model.num_timesteps), "wall_seconds": wall,
            "config": asdict(cfg), "command": run_record(None, None)["command"]}
    ep = cfg.env.episode
    policy = NeuralPolicy(net, APPL_SPACE, cfg.env.scan_cap, ep.laser.beams, ep.local_goal_lookahead, cfg.net_arch,
                          meta, name="applr")
    policy.save(out / "policy.pt")
    plot_learning_curve(out)
    return out / "policy.pt"


def learn(data: MetaEnvConfig | None, config: APPLRConfig | None = None, *, out: str | Path, log=print,
          barn_root=None, resume: bool = True):
    """The learner contract for APPLR: the meta-environment (None = config.env) -> the trained NeuralPolicy,
    with its lineage; `out` holds the checkpoints (rerun to resume)."""
    import dataclasses

    from appl.policies.lineage import LINEAGE_KEY, make_lineage
    from appl.policies.neural import NeuralPolicy

    cfg = config or APPLRConfig()
    if data is not None:
        cfg = dataclasses.replace(cfg, env=data)
    path = train_applr(cfg, out, resume=resume, barn_root=barn_root)
    policy = NeuralPolicy.load(path)
    policy.meta[LINEAGE_KEY] = make_lineage("applr", [{"kind": "meta-environment", "worlds": cfg.env.worlds}],
                                            config=asdict(cfg), seed=cfg.seed)
    policy.save(path)
    return policy


def read_monitor(out: Path) -> list[dict]:
    rows = []
    for f in sorted(Path(out).glob("monitor_*.monitor.csv")):
        lines = f.read_text().splitlines()[2:]
        for line in lines:
            parts = line.split(",")
            if len(parts) >= 3:
                try:
                    rows.append({"r": float(parts[0]), "l": int(parts[1]), "t": float(parts[2]),
                                 "outcome": parts[3] if len(parts) > 3 else ""})
                except ValueError:
                    continue
    rows.sort(key=lambda r: r["t"])
    return rows


def plot_learning_curve(out: str | Path) -> Path | None:
    """Episode return and success rate against wall time (moving averages over 50 episodes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_monitor(Path(out))
    if len(rows) < 2:
        return None
    t = np.array([r["t"] for r in rows]) / 60.0
    ret = np.array([r["r"] for r in rows])
    succ = np.array([r["outcome"] == "success" for r in rows], dtype=float)
    k = max(1, min(50, len(rows) // 5))
    kern = np.ones(k) / k
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(t, ret, ".", ms=2, alpha=0.3)
    ax[0].plot(t[k - 1:], np.convolve(ret, kern, "valid"))
    ax[0].set_xlabel("wall time (min)")
    ax[0].set_ylabel("episode return")
    ax[1].plot(t[k - 1:], np.convolve(succ, kern, "valid"))
    ax[1].set_xlabel("wall time (min)")
    ax[1].set_ylabel(f"success rate ({k}-episode mean)")
    fig.tight_layout()
    path = Path(out) / "learning_curve.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def export_policy(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Write the actor of a run's latest checkpoint as a deployable policy file (also while training runs)."""
    import warnings

    from stable_baselines3 import TD3

    from appl.nav.params import APPL_SPACE
    from appl.policies.neural import NeuralPolicy, mlp

    run_dir = Path(run_dir)
    ckpt = run_dir / "checkpoint.zip"
    if not ckpt.exists():
        raise FileNotFoundError(f"{ckpt} not found: the run has not written a checkpoint yet")
    cfg = json.loads((run_dir / "config.json").read_text())["applr"]
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*n_steps.*")
        model = TD3.load(ckpt, device="cpu")
    dim = model.action_space.shape[0]
    net = mlp(model.observation_space.shape[0], tuple(cfg["net_arch"]), dim)
    net.load_state_dict(model.actor.mu.state_dict())
    state = json.loads((run_dir / "state.json").read_text()) if (run_dir / "state.json").exists() else {}
    meta = {"algorithm": "TD3 (stable-baselines3)", "steps": int(model.num_timesteps),
            "wall_seconds": state.get("wall_seconds"), "config": cfg, "exported_from": str(ckpt)}
    env = cfg.get("env", {})  # runs saved before the env section existed used the defaults below
    policy = NeuralPolicy(net, APPL_SPACE, env.get("scan_cap", 2.0), env.get("episode", {}).get("laser", {}).get(
        "beams", 720), env.get("episode", {}).get("local_goal_lookahead", 1.0), tuple(cfg["net_arch"]), meta,
        name="applr")
    return policy.save(out or run_dir / "policy.pt")
