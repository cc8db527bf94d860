"""A neural parameter policy pi(s_t) -> theta_t (APPLR's actor), deployable without the RL library.

File format (`torch.save` of a dict, written atomically):
  format "appl-policy", version 1, kind "neural"; space: the ParamSpace declaration (names, bounds, integer
  flags, defaults); obs: {"scan_cap", "beams", "local_goal_lookahead"}; arch: hidden layer sizes; state_dict of
  the MLP (ReLU hidden layers, tanh output in [-1, 1]); meta: how it was trained (command, steps, seed, time).
Loading a file made for another Theta is an error that names the difference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from appl.nav.params import APPL_SPACE, ParamSpace
from appl.policies.base import MetaObservation
from appl.policies.files import FORMAT, VERSION, check_space, read_blob, save_blob, space_to_dict
from appl.policies.observation import encode_observation


def mlp(n_in: int, hidden: tuple[int, ...], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    last = n_in
    for h in hidden:
        layers += [nn.Linear(last, h), nn.ReLU()]
        last = h
    layers += [nn.Linear(last, n_out), nn.Tanh()]
    return nn.Sequential(*layers)


class NeuralPolicy:
    """MLP actor over the encoded meta-state; output in [-1, 1] mapped (and clipped) into Theta."""

    def __init__(self, net: nn.Module, space: ParamSpace = APPL_SPACE, scan_cap: float = 2.0, beams: int = 720,
                 local_goal_lookahead: float = 1.0, arch: tuple[int, ...] = (256, 256), meta: dict | None = None,
                 name: str = "neural"):
        self.net = net.eval()
        self.space = space
        self.scan_cap = scan_cap
        self.beams = beams
        self.local_goal_lookahead = local_goal_lookahead
        self.arch = tuple(arch)
        self.meta = meta or {}
        self.name = name

    def reset(self) -> None:
        pass

    def act_normalized(self, vec: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.net(torch.as_tensor(vec, dtype=torch.float32)[None]).numpy()[0].astype(np.float64)

    def __call__(self, obs: MetaObservation) -> np.ndarray:
        if obs.scan.shape[0] != self.beams:
            raise ValueError(f"policy expects {self.beams} laser beams, got {obs.scan.shape[0]}")
        vec = encode_observation(obs, self.space, self.scan_cap)
        return self.space.denormalize(self.act_normalized(vec))

    # ---------------------------------------------------------------------------------------------- files
    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        blob = {"format": FORMAT, "version": VERSION, "kind": "neural", "space": space_to_dict(self.space),
                "obs": {"scan_cap": self.scan_cap, "beams": self.beams,
                        "local_goal_lookahead": self.local_goal_lookahead},
                "arch": list(self.arch), "state_dict": self.net.state_dict(), "meta": self.meta}
        return save_blob(blob, path)

    @classmethod
    def load(cls, path: str | Path, space: ParamSpace | None = None) -> NeuralPolicy:
        """Load a policy file; `space` (if given) must be the Theta the file was made for."""
        blob = read_blob(path, "neural")
        file_space = check_space(path, blob, space)
        obs = blob["obs"]
        arch = tuple(blob["arch"])
        net = mlp(obs["beams"] + 1 + file_space.dim, arch, file_space.dim)
        net.load_state_dict(blob["state_dict"])
        return cls(net, file_space, obs["scan_cap"], obs["beams"], obs["local_goal_lookahead"], arch,
                   blob.get("meta", {}), name=Path(path).stem)
