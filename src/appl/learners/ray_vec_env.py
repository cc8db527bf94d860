"""Distributed rollouts for APPLR: each meta-environment lives in a Ray actor, anywhere on a Ray cluster.

`RayVecEnv` is a stable-baselines3 `VecEnv`, so the TD3 learner stays unchanged: at every step it sends the
actions to all actors at once and feeds their transitions into its replay buffer (the seed used one learner and
500 acting CPUs; this is the synchronous form of that layout, one environment per actor CPU). Auto-reset and the
`terminal_observation` / `TimeLimit.truncated` info keys follow SB3's SubprocVecEnv exactly.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv


def _require_ray():
    try:
        import ray
    except ImportError:
        raise RuntimeError("distributed rollouts need Ray: pip install 'appl[distributed]'") from None
    return ray


class _EnvHost:
    """The body of a Ray actor: one environment, stepped on request."""

    def __init__(self, make_env: Callable[[], gym.Env]):
        self.env = make_env()

    def reset(self, seed: int | None, options: dict | None):
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        done = terminated or truncated
        info["TimeLimit.truncated"] = truncated and not terminated
        reset_info: dict = {}
        if done:
            info["terminal_observation"] = obs
            obs, reset_info = self.env.reset()
        return obs, reward, done, info, reset_info

    def get_attr(self, name: str):
        return getattr(self.env, name)

    def set_attr(self, name: str, value: Any) -> None:
        setattr(self.env, name, value)

    def call(self, name: str, args, kwargs):
        return getattr(self.env, name)(*args, **kwargs)

    def is_wrapped(self, wrapper_class: type) -> bool:
        from stable_baselines3.common.env_util import is_wrapped

        return is_wrapped(self.env, wrapper_class)

    def close(self) -> None:
        self.env.close()


class RayVecEnv(VecEnv):
    """n environments in n Ray actors (`num_cpus` each). `address`: None (start or join a local Ray), 'auto' or
    host:port of a running cluster."""

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], address: str | None = None, num_cpus: float = 1.0):
        ray = _require_ray()
        self._ray = ray
        if not ray.is_initialized():
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        actor_cls = ray.remote(num_cpus=num_cpus)(_EnvHost)
        self.actors = [actor_cls.remote(fn) for fn in env_fns]
        obs_space, act_space = ray.get([self.actors[0].get_attr.remote("observation_space"),
                                        self.actors[0].get_attr.remote("action_space")])
        super().__init__(len(env_fns), obs_space, act_space)
        self._pending = None

    def reset(self):
        refs = [a.reset.remote(self._seeds[i], self._options[i]) for i, a in enumerate(self.actors)]
        results = self._ray.get(refs)
        obs, self.reset_infos = zip(*results)
        self._reset_seeds()
        self._reset_options()
        return np.stack(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._pending = [a.step.remote(act) for a, act in zip(self.actors, actions)]

    def step_wait(self):
        results = self._ray.get(self._pending)
        self._pending = None
        obs, rews, dones, infos, self.reset_infos = zip(*results)
        return np.stack(obs), np.array(rews, dtype=np.float32), np.array(dones), list(infos)

    def close(self) -> None:
        if self.actors:
            self._ray.get([a.close.remote() for a in self.actors])
            for a in self.actors:
                self._ray.kill(a)
            self.actors = []

    def _targets(self, indices) -> list:
        return [self.actors[i] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return self._ray.get([a.get_attr.remote(attr_name) for a in self._targets(indices)])

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        self._ray.get([a.set_attr.remote(attr_name, value) for a in self._targets(indices)])

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return self._ray.get([a.call.remote(method_name, method_args, method_kwargs) for a in self._targets(indices)])

    def env_is_wrapped(self, wrapper_class: type, indices=None) -> list[bool]:
        return self._ray.get([a.is_wrapped.remote(wrapper_class) for a in self._targets(indices)])
