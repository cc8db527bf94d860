"""Context prediction for parameter libraries at deployment (seed Sec. 3.4, 4.1.3, 5.1.2).

* APPLD's classifier f_phi: an MLP on the scan (718 beams: the first and last dropped, clamped to [0.1, 30] m),
  one hidden layer of 10 units (appl_reference Part B 2.7).
* APPLI's Evidential Deep Learning classifier (Sensoy et al. 2018; Part B 3.3, 8): Conv1D(32, kernel 40,
  stride 5) on the central 640 beams (inf interpolated, clipped to 5 m, /5), evidence = softplus(logits),
  alpha = e + 1, S = sum alpha, belief uncertainty u = K / S, confidence = 1 - u.
* The confidence rule (seed Eq. 6): context c if confidence >= epsilon_u (0.8), else the default context 0;
  as deployed by the authors, also context 0 when the global path's mean bearing over its first metre (five
  points 0.2 m apart) is pi/3 or more off the robot's heading (`path_bearing_ok`).
* The mode filter (seed Eq. 4): the most frequent context over the last p predictions.

Training (losses, augmentation, the training loop) is in `appl.learners.context`.
"""

from __future__ import annotations

from collections import Counter, deque

import numpy as np
import torch
from torch import nn

APPLI_BEAMS = 640  # the central beams APPLI's classifier reads (the authors' crop of the 720-beam scan)


def appld_features(scan: np.ndarray) -> np.ndarray:
    """APPLD classifier input: drop the first and last beams, clamp to [0.1, 30] m (no return = 30)."""
    s = np.nan_to_num(np.asarray(scan, dtype=np.float64), posinf=30.0)
    return np.clip(s[..., 1:-1], 0.1, 30.0).astype(np.float32)


def appli_features(scan: np.ndarray, beams: int = APPLI_BEAMS, clip: float = 5.0) -> np.ndarray:
    """APPLI classifier input: inf runs interpolated (runs at the ends -> 0.05), clipped to 5 m, /5, centre crop."""
    s = np.array(scan, dtype=np.float64, ndmin=2)
    out = np.empty_like(s)
    for i, row in enumerate(s):
        ok = np.isfinite(row)
        if ok.any():
            idx = np.arange(len(row))
            r = np.interp(idx, idx[ok], row[ok])
            r[: np.argmax(ok)] = 0.05
            r[len(row) - np.argmax(ok[::-1]):] = 0.05
        else:
            r = np.full(len(row), clip)
        out[i] = r
    n = s.shape[1]
    a = (n - beams) // 2
    feats = np.clip(out[:, a:a + beams], 0.0, clip) / clip
    return feats.astype(np.float32) if np.ndim(scan) > 1 else feats[0].astype(np.float32)


def path_bearing_ok(plan_ahead: np.ndarray | None, k: int = 5, limit: float = np.pi / 3) -> bool:
    """The authors' validity test: the mean bearing of the first k points of the robot-frame global path
    (resampled 0.2 m apart) lies within +-limit. No path known: the test cannot apply and passes."""
    if plan_ahead is None or len(plan_ahead) == 0:
        return True
    pts = np.asarray(plan_ahead)[:k]
    # the arithmetic mean of the bearings, as written in the reference; it wraps for a path straight behind
    # (bearings near +-pi average to about 0), a case the robot meets only when it faces away from its plan
    return bool(abs(float(np.mean(np.arctan2(pts[:, 1], pts[:, 0])))) < limit)


class Standardize(nn.Module):
    """A fixed per-beam (x - mean) / scale, fitted on the training scans and saved with the network."""

    def __init__(self, n_in: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(n_in))
        self.register_buffer("scale", torch.ones(n_in))

    def fit(self, x: np.ndarray) -> Standardize:
        x = np.asarray(x, dtype=np.float32)
        # a beam that never changes in the data (e.g. always no return) keeps scale 1 instead of dividing by 0
        std = x.std(axis=0)
        self.mean.copy_(torch.as_tensor(x.mean(axis=0)))
        self.scale.copy_(torch.as_tensor(np.where(std > 1e-3, std, 1.0)))
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.scale


def appld_mlp(n_in: int, k: int, hidden: int = 10, standardize: bool = False) -> nn.Sequential:
    """The authors' MLP (Linear(n_in, 10), ReLU, Linear(10, k)); `standardize` puts a `Standardize` in front."""
    layers = [nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, k)]
    return nn.Sequential(*([Standardize(n_in)] if standardize else []), *layers)


class ConvScanNet(nn.Module):
    """APPLI's scan network: Conv1D(32, 40, stride 5) + ReLU + flatten + linear."""

    def __init__(self, beams: int, k: int):
        super().__init__()
        self.conv = nn.Conv1d(1, 32, kernel_size=40, stride=5)
        n = (beams - 40) // 5 + 1
        self.head = nn.Linear(32 * n, k)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(torch.relu(self.conv(x[:, None, :])).flatten(1))


def edl_outputs(logits: torch.Tensor) -> dict[str, torch.Tensor]:
    evidence = nn.functional.softplus(logits)
    alpha = evidence + 1.0
    s = alpha.sum(dim=1, keepdim=True)
    k = logits.shape[1]
    u = k / s
    return {"evidence": evidence, "alpha": alpha, "prob": alpha / s, "uncertainty": u[:, 0],
            "confidence": 1.0 - u[:, 0]}


def confident_context(logits: torch.Tensor, epsilon_u: float = 0.8, offset: int = 1) -> np.ndarray:
    """Seed Eq. 6: the predicted context (numbered from `offset`) where confidence >= epsilon_u, else 0."""
    out = edl_outputs(logits)
    pred = out["alpha"].argmax(dim=1).numpy() + offset
    return np.where(out["confidence"].detach().numpy() >= epsilon_u, pred, 0)


class ModeFilter:
    """Seed Eq. 4: the most frequent context over the last p predictions (ties: the most recent of them)."""

    def __init__(self, p: int):
        if p < 1:
            raise ValueError("the mode filter window p must be >= 1")
        self.window: deque[int] = deque(maxlen=p)

    def reset(self) -> None:
        self.window.clear()

    def __call__(self, c: int) -> int:
        self.window.append(int(c))
        counts = Counter(self.window)
        top = max(counts.values())
        for ctx in reversed(self.window):
            if counts[ctx] == top:
                return ctx
        return int(c)
