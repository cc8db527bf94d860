"""APPLE parameter policies learned from evaluative feedback (Wang, Xiao, Warnell, Stone, RA-L 2021; seed Sec. 6).

Discrete (Eq. 7-8): a feedback predictor F_phi(x) -> K predicted feedbacks, one per parameter set of a library
L = {theta^1..theta^K}; deployment picks argmax_i F_phi(x)_i. The network and input are the authors' deployed
ones (Daffan/APPLR jackal_navi_envs/APPLX/APPLE_policy.py, appl_reference Part B 4.2): 720 laser beams clipped at
5 m and mapped to scan/5 - 0.5, plus the local-goal bearing (radians) of the first 0.3 m of the global plan
(the sum of unit vectors to the plan points until 0.3 m of path, then atan2); Linear(721, 128)-ReLU-
Linear(128, K)-sigmoid. Exploration while learning: epsilon-greedy (with probability epsilon a uniformly random
set, as the authors' argmax over uniform random scores).

Continuous (Eq. 9): a squashed-Gaussian actor pi_psi(x) over Theta (normalised to [-1, 1], tanh-squashed, like
SAC) and a critic F_phi(x, theta) in [0, 1]; deployment takes the actor's mean, exploration samples it.

File format (torch.save dict, atomic): format "appl-policy", version 1, kind "feedback", variant "discrete" or
"continuous", the Theta declaration, the library (K x P, discrete) with its names, the networks' state_dicts and
sizes (F for discrete; actor, critic and log_alpha for continuous) and meta (learning record and lineage).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
from torch import nn

from appl.nav.params import ParamSpace
from appl.policies.base import MetaObservation
from appl.policies.files import FORMAT, VERSION, check_space, read_blob, save_blob, space_to_dict

APPLE_BEAMS = 720
SCAN_CLIP = 5.0
BEARING_PATH = 0.3  # metres of the global plan whose direction is the local goal
N_IN = APPLE_BEAMS + 1
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0

#: the authors' APPLE library (appl_reference Part B 4.2 and 4: default + the four APPLI sets; order v_max,
#: w_max, vx_samples, vtheta_samples, occdist, pdist, gdist, inflation), by name for `--set library_sets=...`
NAMED_SETS: dict[str, tuple[float, ...]] = {
    "default": (0.50, 1.57, 6, 20, 0.10, 0.75, 1.00, 0.30),
    "curve": (0.26, 2.00, 13, 44, 0.57, 0.76, 0.94, 0.02),
    "open": (1.91, 1.70, 10, 47, 0.08, 0.71, 0.35, 0.23),
    "narrow_entrance": (0.72, 0.73, 19, 59, 0.62, 1.00, 0.32, 0.24),
    "narrow_corridor": (0.22, 0.87, 13, 31, 0.30, 0.36, 0.71, 0.30),
}


def path_bearing(plan_ahead: np.ndarray | None, fallback: float, length: float = BEARING_PATH) -> float:
    """The authors' local-goal bearing: the unit vectors from the robot to the plan points summed until the
    path reaches `length` metres, then atan2 (robot frame). `plan_ahead` is the plan in the robot frame
    (MetaObservation.plan_ahead, points 0.2 m apart); without a plan, `fallback`."""
    if plan_ahead is None or len(plan_ahead) == 0:
        return float(fallback)
    pts = np.asarray(plan_ahead, dtype=np.float64)
    seg = np.hypot(np.diff(np.vstack([[0.0, 0.0], pts])[:, 0]), np.diff(np.vstack([[0.0, 0.0], pts])[:, 1]))
    acc = np.cumsum(seg)
    k = int(np.searchsorted(acc, length)) + 1  # up to and including the first point at >= length
    p = pts[:min(k, len(pts))]
    d = np.hypot(p[:, 0], p[:, 1])
    p, d = p[d > 1e-9], d[d > 1e-9]
    if len(p) == 0:
        return float(fallback)
    v = (p / d[:, None]).sum(axis=0)
    return float(math.atan2(v[1], v[0]))


def apple_features(obs: MetaObservation) -> np.ndarray:
    """The 721-d input x: scan clipped at 5 m, scan/5 - 0.5 (no return = 5 m), and the local-goal bearing."""
    scan = np.asarray(obs.scan, dtype=np.float64)
    if scan.shape[0] != APPLE_BEAMS:
        raise ValueError(f"APPLE reads {APPLE_BEAMS} laser beams, got {scan.shape[0]}; record with the 720-beam "
                         "270-degree laser")
    s = np.clip(np.nan_to_num(scan, nan=SCAN_CLIP, posinf=SCAN_CLIP), 0.0, SCAN_CLIP) / SCAN_CLIP - 0.5
    return np.append(s, path_bearing(obs.plan_ahead, obs.local_goal_angle)).astype(np.float32)


def feedback_net(k: int, hidden: int = 128, n_in: int = N_IN) -> nn.Sequential:
    """F_phi: Linear(721, hidden)-ReLU-Linear(hidden, K); the sigmoid is applied on top (logits out)."""
    return nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, k))


def critic_net(dim: int, hidden: int = 128, n_in: int = N_IN) -> nn.Sequential:
    """F_phi(x, theta): [x, theta normalised to [-1, 1]] -> logit of the predicted feedback."""
    return nn.Sequential(nn.Linear(n_in + dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, 1))


class Actor(nn.Module):
    """A squashed-Gaussian policy over normalised Theta: tanh(mu + sigma * eps), with its log-probability."""

    def __init__(self, dim: int, hidden: int = 128, n_in: int = N_IN):
        super().__init__()
        self.body = nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        self.mu = nn.Linear(hidden, dim)
        self.log_std = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.body(x)
        mu = self.mu(h)
        if deterministic:
            return torch.tanh(mu), torch.zeros(len(x))
        std = self.log_std(h).clamp(LOG_STD_MIN, LOG_STD_MAX).exp()
        u = mu + std * torch.randn_like(mu)
        a = torch.tanh(u)
        logp = torch.distributions.Normal(mu, std).log_prob(u).sum(-1) - torch.log(1 - a.pow(2) + 1e-6).sum(-1)
        return a, logp


class FeedbackPolicy:
    """A deployed (or, with epsilon > 0 / explore, exploring) APPLE policy.

    variant: "discrete" or "continuous". space: Theta. library: (K, P) parameter sets (discrete). net: F_phi
    (discrete) or the actor (continuous). critic: F_phi(x, theta) (continuous). epsilon: probability of a random
    set (discrete). explore: sample the actor instead of taking its mean (continuous). set_names: a name per set.
    """

    def __init__(self, variant: str, space: ParamSpace, net: nn.Module, library: np.ndarray | None = None,
                 critic: nn.Module | None = None, log_alpha: float = 0.0, epsilon: float = 0.0,
                 explore: bool = False, set_names: list[str] | None = None, hidden: int = 128,
                 meta: dict | None = None, name: str | None = None, seed: int = 0):
        if variant not in ("discrete", "continuous"):
            raise ValueError(f"variant must be 'discrete' or 'continuous', got {variant!r}")
        self.variant = variant
        self.space = space
        self.net = net.eval()
        self.critic = None if critic is None else critic.eval()
        self.log_alpha = float(log_alpha)
        self.hidden = hidden
        if variant == "discrete":
            if library is None or len(library) < 2:
                raise ValueError("a discrete APPLE policy needs a library of at least 2 parameter sets")
            self.library = np.array([space.validate(th, "clip") for th in library])
            self.set_names = list(set_names or [f"set{i}" for i in range(len(self.library))])
        else:
            self.library, self.set_names = None, []
        self.epsilon = float(epsilon)
        self.explore = bool(explore)
        self.meta = meta or {}
        self.name = name or f"apple-{variant}"
        self.rng = np.random.default_rng(seed)
        self.last_arm = -1
        self.arms: list[int] = []  # the sets chosen during the current run

    @property
    def library_list(self) -> list[np.ndarray] | None:
        return None if self.library is None else list(self.library)

    def reseed(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        torch.manual_seed(seed)

    def reset(self) -> None:
        self.arms = []
        self.last_arm = -1

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Discrete: the K predicted feedbacks sigmoid(F_phi(x)) for one input or a batch."""
        with torch.no_grad():
            return torch.sigmoid(self.net(torch.as_tensor(np.atleast_2d(x)))).numpy()

    def __call__(self, obs: MetaObservation) -> np.ndarray:
        x = apple_features(obs)
        if self.variant == "discrete":
            if self.epsilon > 0 and self.rng.random() < self.epsilon:
                arm = int(self.rng.integers(len(self.library)))
            else:
                arm = int(np.argmax(self.predict(x)[0]))
            self.last_arm = arm
            self.arms.append(arm)
            return self.library[arm].copy()
        with torch.no_grad():
            a, _ = self.net(torch.as_tensor(x[None]), deterministic=not self.explore)
        return self.space.denormalize(a.numpy()[0].astype(np.float64))

    # ---------------------------------------------------------------------------------------------- files
    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        blob = {"format": FORMAT, "version": VERSION, "kind": "feedback", "variant": self.variant,
                "space": space_to_dict(self.space), "hidden": self.hidden, "net": self.net.state_dict(),
                "library": None if self.library is None else self.library.tolist(), "set_names": self.set_names,
                "critic": None if self.critic is None else self.critic.state_dict(), "log_alpha": self.log_alpha,
                "meta": self.meta}
        return save_blob(blob, path)

    @classmethod
    def load(cls, path: str | Path, space: ParamSpace | None = None) -> FeedbackPolicy:
        blob = read_blob(path, "feedback")
        file_space = check_space(path, blob, space)
        hidden = int(blob.get("hidden", 128))
        critic = None
        if blob["variant"] == "discrete":
            net = feedback_net(len(blob["library"]), hidden)
        else:
            net = Actor(file_space.dim, hidden)
            if blob.get("critic") is not None:
                critic = critic_net(file_space.dim, hidden)
                critic.load_state_dict(blob["critic"])
        net.load_state_dict(blob["net"])
        lib = None if blob["library"] is None else np.array(blob["library"], dtype=np.float64)
        return cls(blob["variant"], file_space, net, lib, critic, blob.get("log_alpha", 0.0),
                   set_names=blob.get("set_names"), hidden=hidden, meta=blob.get("meta"), name=Path(path).stem)
