"""APPLR2: the simulated training that closes the cycle of learning (seed Sec. 8, Alg. 4 lines 18-27).

For every policy pi of the set Pi learned from people and every training world where pi beats pi_R, the robot
explores with pi with a probability that falls linearly from 1 to 0 over the run (else with pi_R's own action
plus Gaussian noise); the transitions fill TD3's replay buffer and pi_R is updated with TD3 (stable-baselines3:
twin critics, delayed actor updates, target policy smoothing, n-step returns), starting from pi_R's actor.

The shipped APPLR1 (src/appl/data/applr.pt) is an actor only. The critics start from TD3's fresh initialisation
and are first fitted alone (`critic_warmup` critic-only gradient steps on the first `learning_starts`
transitions, targets from pi_R's own target actor and Polyak-averaged target critics) before any actor update, so
pi_R is not pulled around by an untrained critic. Everything else is TD3 as APPLR1 was trained
(appl.learners.applr.APPLRConfig defaults: 2 x 256 MLPs, lr 3e-4, gamma 0.95, tau 0.005, batch 128, n-step 4,
policy delay 2, target noise 0.2 / clip 0.5), in APPLR1's meta-environment (2 s meta-steps, progress along +y,
collision penalty 35, 50 s, success past y = 10 m).

Resumable: the model, its replay buffer and the step count are checkpointed every `checkpoint_every` steps.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from appl.config import ConfigError, differences
from appl.envs.meta_env import MetaEnvConfig
from appl.learners.applr import _applr_env, _atomic_sb3_save
from appl.meta import run_record, write_json_atomic


@dataclass
class APPLR2Config:
    """APPLR2's settings (seed Sec. 8, Alg. 4 lines 18-27).

    env: the meta-environment of the exploration (the worlds come from the comparison; APPLR1's training env).
    total_steps: meta-steps (transitions) to collect; the exploration probability falls from 1 to 0 over them.
    learning_starts: transitions collected before any update; then the critic-only warm-up runs.
    critic_warmup: critic-only gradient steps before the first actor update (the critics start untrained).
    gradient_steps: TD3 updates per collected transition after the warm-up.
    sigma: std of the Gaussian noise on pi_R's own actions (normalised action space).
    learning_rate, gamma, tau, batch_size, buffer_size, policy_delay, target_policy_noise, target_noise_clip,
        n_steps: TD3's settings (APPLR1's).
    checkpoint_every: steps between checkpoints.
    seed: the exploration draws, the noise, the environments and the critics' initial weights.
    """

    env: MetaEnvConfig = field(default_factory=_applr_env)
    total_steps: int = 4000
    learning_starts: int = 500
    critic_warmup: int = 2000
    gradient_steps: int = 1
    sigma: float = 0.1
    learning_rate: float = 3e-4
    gamma: float = 0.95
    tau: float = 0.005
    batch_size: int = 128
    buffer_size: int = 200_000
    policy_delay: int = 2
    target_policy_noise: float = 0.2
    target_noise_clip: float = 0.5
    n_steps: int = 4
    checkpoint_every: int = 500
    seed: int = 0

    def explore_probability(self, step: int) -> float:
        """Probability of acting with the human-taught policy at transition `step` (1 at the start, 0 at the end)."""
        return max(0.0, 1.0 - step / max(1, self.total_steps - 1))


def _critic_warmup(model, steps: int) -> list[float]:
    """Critic-only TD3 updates (the actor and its target stay fixed; the target critics are Polyak-averaged)."""
    import torch as th
    import torch.nn.functional as F
    from stable_baselines3.common.utils import polyak_update

    model.policy.set_training_mode(True)
    losses = []
    for _ in range(steps):
        data = model.replay_buffer.sample(model.batch_size)
        discounts = data.discounts if data.discounts is not None else model.gamma
        with th.no_grad():
            noise = data.actions.clone().normal_(0, model.target_policy_noise).clamp(-model.target_noise_clip,
                                                                                     model.target_noise_clip)
            nxt = (model.actor_target(data.next_observations) + noise).clamp(-1, 1)
            q_next = th.min(th.cat(model.critic_target(data.next_observations, nxt), dim=1), dim=1, keepdim=True)[0]
            target = data.rewards + (1 - data.dones) * discounts * q_next
        loss = sum(F.mse_loss(q, target) for q in model.critic(data.observations, data.actions))
        model.critic.optimizer.zero_grad()
        loss.backward()
        model.critic.optimizer.step()
        polyak_update(model.critic.parameters(), model.critic_target.parameters(), model.tau)
        losses.append(float(loss.item()))
    model.policy.set_training_mode(False)
    return losses


def train_applr2(base_path: str | Path, explorers: Sequence[tuple[str, str | Path, Sequence]], cfg: APPLR2Config,
                 out: str | Path, log: Callable[[str], None] = print) -> Path:
    """Update the APPLR policy at `base_path` with TD3 on exploration by the human-taught policies.

    base_path: the pi_R policy file (a NeuralPolicy over APPL_SPACE).
    explorers: (name, policy file, worlds) triples: each human-taught policy with the training worlds where it
        beats pi_R (World objects). Episodes cycle through the (policy, world) pairs.
    cfg: APPLR2Config.
    out: the run folder (checkpoint.zip, replay_buffer.pkl, state.json, config.json); rerun to resume.
    Returns the path of the updated policy, out/policy.pt (a NeuralPolicy, lineage not yet attached)."""
    import torch
    from stable_baselines3 import TD3
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv

    from appl.envs.meta_env import MetaNavEnv
    from appl.policies.files import load_policy
    from appl.policies.neural import NeuralPolicy, mlp

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    pairs = [(name, load_policy(path), w) for name, path, worlds in explorers for w in worlds]
    if not pairs:
        raise ValueError("APPLR2 needs at least one (policy, world) pair where a human-taught policy beats pi_R")
    base = NeuralPolicy.load(base_path)
    for name, pol, _ in pairs:
        if pol.space.params != base.space.params:
            raise ValueError(f"explorer {name} acts in Theta {pol.space.name!r}, pi_R in {base.space.name!r}")
    ckpt, rb_path, state_path, cfg_path = (out / "checkpoint.zip", out / "replay_buffer.pkl", out / "state.json",
                                           out / "config.json")
    ident = {"applr2": asdict(cfg), "base": str(base_path), "pairs": [(n, w.name) for n, _, w in pairs]}
    if cfg_path.exists():
        saved = json.loads(cfg_path.read_text())
        diff = differences({k: saved.get(k) for k in ident}, json.loads(json.dumps(ident, default=str)),
                           ignore=("applr2.total_steps", "applr2.checkpoint_every"),
                           defaults={"applr2": asdict(APPLR2Config())})
        if diff:
            raise ConfigError(f"{out} holds an APPLR2 run with other settings ({', '.join(diff)}); use another folder")
    write_json_atomic(cfg_path, {**ident, **run_record(asdict(cfg), {"seed": cfg.seed})})

    env = MetaNavEnv(cfg.env, worlds=[w for _, _, w in pairs], space=base.space)
    vec = DummyVecEnv([lambda: MetaNavEnv(cfg.env, worlds=[pairs[0][2]], space=base.space)])  # spaces only
    if ckpt.exists():
        import warnings

        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*n_steps.*")
            model = TD3.load(ckpt, env=vec, device="cpu")
        if rb_path.exists():
            model.load_replay_buffer(rb_path)
        state = json.loads(state_path.read_text())
        log(f"APPLR2: resuming {out} at step {state['step']}")
    else:
        model = TD3("MlpPolicy", vec, learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size,
                    learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma,
                    train_freq=1, gradient_steps=cfg.gradient_steps, n_steps=cfg.n_steps,
                    policy_delay=cfg.policy_delay, target_policy_noise=cfg.target_policy_noise,
                    target_noise_clip=cfg.target_noise_clip, policy_kwargs={"net_arch": list(base.arch)},
                    seed=cfg.seed, device="cpu")
        model.actor.mu.load_state_dict(base.net.state_dict())  # pi_R's actor; the critics start fresh
        model.actor_target.mu.load_state_dict(base.net.state_dict())
        state = {"step": 0, "episode": 0, "warmed_up": False, "explorer_steps": 0, "episodes": [],
                 "wall_seconds": 0.0, "warmup_loss": None}
    model.set_logger(configure(str(out / "logs"), ["csv"]))
    rng = np.random.default_rng([cfg.seed, state["step"]])
    t0 = time.time()
    wall0 = state["wall_seconds"]

    def checkpoint() -> None:
        _atomic_sb3_save(model.save, ckpt)
        _atomic_sb3_save(model.save_replay_buffer, rb_path)
        write_json_atomic(state_path, {**state, "wall_seconds": wall0 + time.time() - t0})

    def new_episode():
        k = state["episode"] % len(pairs)
        obs, _ = env.reset(seed=int(rng.integers(2**31 - 1)), options={"world_index": k})
        pairs[k][1].reset()
        return k, obs

    k, obs = new_episode()
    ep_return, ep_explore = 0.0, 0
    last_log = time.time()
    while state["step"] < cfg.total_steps:
        step = state["step"]
        name, explorer, world = pairs[k]
        if rng.random() < cfg.explore_probability(step):
            action = base.space.normalize(explorer(env.sim.observe()))
            ep_explore += 1
            state["explorer_steps"] += 1
        else:
            with torch.no_grad():
                mu = model.actor(torch.as_tensor(obs[None], dtype=torch.float32)).numpy()[0]
            action = np.clip(mu + rng.normal(0.0, cfg.sigma, mu.shape), -1.0, 1.0)
        action = np.asarray(action, dtype=np.float32)
        nxt, reward, terminated, truncated, info = env.step(action)
        ep_return += reward
        done = terminated or truncated
        infos = [{"TimeLimit.truncated": bool(truncated and not terminated)}]
        model.replay_buffer.add(obs[None], nxt[None], action[None], np.array([reward]), np.array([done]), infos)
        model.num_timesteps += 1
        state["step"] = step + 1
        if state["step"] >= cfg.learning_starts:
            if not state["warmed_up"]:
                losses = _critic_warmup(model, cfg.critic_warmup)
                state["warmed_up"] = True
                state["warmup_loss"] = [losses[0], losses[-1]] if losses else None
                log(f"APPLR2: critic warm-up, {cfg.critic_warmup} critic-only steps, loss "
                    f"{losses[0] if losses else float('nan'):.3g} -> {losses[-1] if losses else float('nan'):.3g}")
            model.train(cfg.gradient_steps, cfg.batch_size)
        if done:
            state["episodes"].append({"explorer": name, "world": world.name, "return": ep_return,
                                      "outcome": info.get("outcome"), "time": info.get("episode_time"),
                                      "explorer_share": ep_explore / max(1, env.sim.t_end / cfg.env.period)})
            state["episode"] += 1
            k, obs = new_episode()
            ep_return, ep_explore = 0.0, 0
        else:
            obs = nxt
        if state["step"] % cfg.checkpoint_every == 0:
            checkpoint()
        if time.time() - last_log > 30:
            last_log = time.time()
            log(f"APPLR2: step {state['step']}/{cfg.total_steps}, p(explore) {cfg.explore_probability(step):.2f}, "
                f"{state['episode']} episodes")
    checkpoint()
    net = mlp(env.observation_space.shape[0], base.arch, base.space.dim)
    net.load_state_dict(model.actor.mu.state_dict())
    meta = {"algorithm": "TD3 (stable-baselines3), exploration by human-taught policies", "steps": state["step"],
            "explorer_steps": state["explorer_steps"], "episodes": len(state["episodes"]),
            "wall_seconds": wall0 + time.time() - t0, "base": str(base_path)}
    policy = NeuralPolicy(net, base.space, base.scan_cap, base.beams, base.local_goal_lookahead, base.arch, meta,
                          name="applr2")
    return policy.save(out / "policy.pt")
