"""Training the context classifiers of parameter libraries (seed Sec. 4.1.3, 5.1.2); their networks and the
deployment rules are in `appl.policies.context`.

* APPLD's classifier f_phi (an MLP on the scan): cross-entropy (appl_reference Part B 2.7).
* APPLI's Evidential Deep Learning classifier (Sensoy et al. 2018; Part B 3.3, 8): loss = the expected
  cross-entropy sum_k y_k (psi(S) - psi(alpha_k)) + lambda_t KL(Dir(alpha~) || Dir(1)), lambda_t =
  min(1, epoch / annealing_epochs).
  As the authors' deployed code (Part B 3.3): Adam 3e-4, 500 epochs, batch 32, an 80/20 split, lambda = 1
  throughout (their lambda = min(1, step / 1) is 1 from the second batch on), and the augmentations random
  mirror (p = 0.5), uniform noise of +-0.05 m on the scan and a random shift of the 640-beam crop by up to +-10
  degrees, and their +-0.10 m translation augmentation (`translate_scans`, a ray re-projection of the scan,
  precomputed as a few translated views per scan).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from appl.policies.context import APPLI_BEAMS, edl_outputs
from appl.robot.laser import LaserConfig


def scan_augment(feats_full: np.ndarray, rng: np.random.Generator, beams: int = APPLI_BEAMS, max_shift: int = 0,
                 mirror: bool = False, noise: float = 0.0) -> np.ndarray:
    """A training batch from full-width APPLI features (`appli_features(scan, beams=scan width)`): the centre
    crop of `beams` shifted by a random U{-max_shift..max_shift} beams per sample (max_shift is reduced to what
    the scan's width leaves on each side), mirrored with p = 0.5, plus
    uniform noise of +-`noise` (feature units, i.e. metres / 5), clipped back to [0, 1]."""
    n, width = feats_full.shape
    if width < beams:
        raise ValueError(f"scan_augment: features have {width} beams, fewer than the {beams}-beam crop")
    a = (width - beams) // 2
    max_shift = min(max_shift, a, width - beams - a)  # a crop never leaves the scan
    shift = rng.integers(-max_shift, max_shift + 1, n) if max_shift > 0 else np.zeros(n, dtype=np.int64)
    idx = a + shift[:, None] + np.arange(beams)[None, :]
    out = np.take_along_axis(feats_full, idx, axis=1)
    if mirror:
        flip = rng.random(n) < 0.5
        out[flip] = out[flip, ::-1]
    if noise > 0:
        out = np.clip(out + rng.uniform(-noise, noise, out.shape), 0.0, 1.0)
    return out.astype(np.float32)


def translate_scans(scans: np.ndarray, shifts: np.ndarray, angle_min: float = LaserConfig.angle_min,
                    angle_max: float = LaserConfig.angle_max) -> np.ndarray:
    """The scans (n, beams) as seen from a sensor moved by shifts (n, 2) metres in its own frame: a ray
    re-projection (the authors' +-0.10 m translation augmentation). Each return is moved into the new frame and
    put in the beam of its new bearing (the nearest return wins a beam); beams no return falls into, such as
    the ones looking into what the old position could not see, are inf (no return), which `appli_features`
    interpolates over as it does for a real scan."""
    scans = np.asarray(scans, dtype=np.float64)
    shifts = np.asarray(shifts, dtype=np.float64).reshape(-1, 2)
    n, beams = scans.shape
    if len(shifts) != n:
        raise ValueError(f"translate_scans: {n} scans but {len(shifts)} shifts")
    ang = np.linspace(angle_min, angle_max, beams)
    inc = (angle_max - angle_min) / max(beams - 1, 1)
    ok = np.isfinite(scans)
    r = np.where(ok, scans, 0.0)
    px = r * np.cos(ang) - shifts[:, :1]
    py = r * np.sin(ang) - shifts[:, 1:]
    new_r = np.hypot(px, py)
    j = np.rint((np.arctan2(py, px) - angle_min) / inc).astype(np.int64)
    keep = ok & (j >= 0) & (j < beams)
    out = np.full(n * beams, np.inf)
    rows = np.broadcast_to(np.arange(n)[:, None], (n, beams))
    np.minimum.at(out, (rows[keep] * beams + j[keep]), new_r[keep])
    return out.reshape(n, beams)


@dataclass
class ScanAugment:
    """`scan_augment` as a training-batch maker for `train_classifier`; `eval_view` is the plain centre crop."""

    beams: int = APPLI_BEAMS
    max_shift: int = 0
    mirror: bool = False
    noise: float = 0.0

    def __call__(self, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if x.ndim == 3:  # (n, views, width): precomputed translated views; each sample takes one at random
            x = x[np.arange(len(x)), rng.integers(0, x.shape[1], len(x))]
        return scan_augment(x, rng, self.beams, self.max_shift, self.mirror, self.noise)

    def eval_view(self, x: np.ndarray) -> np.ndarray:
        if x.ndim == 3:
            x = x[:, 0]  # view 0 is the recorded scan
        a = (x.shape[1] - self.beams) // 2
        return np.ascontiguousarray(x[:, a:a + self.beams], dtype=np.float32)


def seeded(seed: int, make: Callable[[], nn.Module]) -> nn.Module:
    """`make()` with torch seeded by `seed`: reproducible initial weights, the caller's torch RNG left untouched."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return make()


def kl_dirichlet_uniform(alpha: torch.Tensor) -> torch.Tensor:
    """KL(Dir(alpha) || Dir(1)) per row."""
    k = alpha.shape[1]
    s = alpha.sum(dim=1)
    return (torch.lgamma(s) - torch.lgamma(alpha).sum(dim=1) - torch.lgamma(torch.tensor(float(k)))
            + ((alpha - 1) * (torch.digamma(alpha) - torch.digamma(s)[:, None])).sum(dim=1))


def edl_loss(logits: torch.Tensor, y: torch.Tensor, epoch: int, annealing_epochs: int = 10) -> torch.Tensor:
    """Sensoy's Eq. 4 (Bayes risk of the cross-entropy) + annealed KL on the misleading evidence:
    lambda = min(1, epoch / annealing_epochs), or 1 throughout when annealing_epochs <= 0 (APPLI as deployed).

    A label y < 0 means "none of the K contexts" (APPLI's default context 0): its one-hot row is all zeros, so the
    data term vanishes and the KL term pulls all of its evidence to zero, i.e. the classifier learns to be unsure."""
    k = logits.shape[1]
    onehot = nn.functional.one_hot(y.clamp(min=0), k).float() * (y >= 0).float()[:, None]
    alpha = nn.functional.softplus(logits) + 1.0
    s = alpha.sum(dim=1, keepdim=True)
    data = (onehot * (torch.digamma(s) - torch.digamma(alpha))).sum(dim=1)
    alpha_tilde = (alpha - 1) * (1 - onehot) + 1
    lam = 1.0 if annealing_epochs <= 0 else min(1.0, epoch / annealing_epochs)
    return (data + lam * kl_dirichlet_uniform(alpha_tilde)).mean()


def train_classifier(net: nn.Module, x: np.ndarray, y: np.ndarray, evidential: bool, epochs: int = 100,
                     lr: float = 1e-3, batch: int = 64, seed: int = 0, annealing_epochs: int = 10,
                     weight_decay: float = 0.0, val_frac: float = 0.25, augment: ScanAugment | None = None,
                     epsilon_u: float = 0.8, until_confident: float | None = None, max_epochs: int | None = None,
                     check_every: int = 100) -> dict:
    """Train on (x, y); returns {"train_acc", "val_acc", "epochs"} on a (1 - val_frac) / val_frac split.

    Evidential only: y < 0 marks a sample of no context (see `edl_loss`); accuracies count the labelled samples,
    "none_confidence" is the mean confidence on the unlabelled ones (0 = the classifier is unsure there), and
    "confident_share" is, per context, the share of its training samples with confidence >= `epsilon_u`: where
    Eq. 6 would apply that context's parameters on the data that defines it. `until_confident` (a share): after
    `epochs`, keep training `check_every` epochs at a time, up to `max_epochs`, while some context has less than
    that share of its training samples that confident.

    `augment` (a ScanAugment on full-width features), if given, makes each training batch; accuracy is then
    measured on its `eval_view` (the centre crop the deployed policy sees). `seed` draws the split, the batch
    order and the augmentations; the initial weights are the caller's (build `net` under a seed)."""
    if not 0.0 <= val_frac < 1.0:
        raise ValueError(f"val_frac must be in [0, 1), got {val_frac}")
    y = np.asarray(y)
    if not evidential and (y < 0).any():
        raise ValueError("labels < 0 (no context) need the evidential classifier")
    rng = np.random.default_rng(seed)
    idx = rng.permutation(len(x))
    n_val = max(1, int(len(x) * val_frac)) if len(x) >= 8 and val_frac > 0 else 0
    val, tr = idx[:n_val], idx[n_val:]
    x = np.asarray(x, dtype=np.float32)
    xt = torch.as_tensor(x) if augment is None else None
    yt = torch.as_tensor(y, dtype=torch.long)
    if until_confident is not None and not evidential:
        raise ValueError("until_confident needs the evidential classifier (its confidence)")
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    xe = torch.as_tensor(augment.eval_view(x)) if augment is not None else xt
    limit = max(epochs, max_epochs or epochs)
    tr_l, val_l = tr[y[tr] >= 0], val[y[val] >= 0]

    def run_epochs(first: int, last: int) -> None:
        for epoch in range(first, last):
            net.train()
            perm = tr[rng.permutation(len(tr))]
            for i in range(0, len(perm), batch):
                b = perm[i:i + batch]
                xb = torch.as_tensor(augment(x[b], rng)) if augment is not None else xt[b]
                logits = net(xb)
                loss = edl_loss(logits, yt[b], epoch, annealing_epochs) if evidential else \
                    nn.functional.cross_entropy(logits, yt[b])
                opt.zero_grad()
                loss.backward()
                opt.step()
        net.eval()

    def evaluate() -> tuple[torch.Tensor, dict[int, float]]:
        with torch.no_grad():
            logits = net(xe)
        if not evidential:
            return logits, {}
        conf = edl_outputs(logits)["confidence"].numpy()
        return logits, {int(k): float((conf[tr_l][y[tr_l] == k] >= epsilon_u).mean()) for k in np.unique(y[tr_l])}

    run_epochs(0, epochs)
    done = epochs
    logits, share = evaluate()
    # Eq. 6 applies a context only where the classifier reaches epsilon_u: on short interventions the authors'
    # 500 epochs are too few updates for that, even on the segment the context was learned from
    while until_confident is not None and done < limit and share and min(share.values()) < until_confident:
        step = min(check_every, limit - done)
        run_epochs(done, done + step)
        done += step
        logits, share = evaluate()
    pred = logits.argmax(dim=1).numpy()
    stats = {"train_acc": float((pred[tr_l] == y[tr_l]).mean()) if len(tr_l) else float("nan"),
             "val_acc": float((pred[val_l] == y[val_l]).mean()) if len(val_l) else float("nan"), "epochs": done}
    if evidential:
        stats["confident_share"] = {str(k): round(v, 4) for k, v in share.items()}
    if (y < 0).any():
        stats["none_confidence"] = float(edl_outputs(logits)["confidence"][torch.as_tensor(y < 0)].mean())
    return stats
