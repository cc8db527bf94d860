"""CHAMP: changepoint detection with approximate model parameters (Niekum et al. 2015), ported from its
algorithm description (appl_reference Part B 7): an online Viterbi/MAP particle filter (Fearnhead & Liu 2007)
with model selection, a truncated-Gaussian prior on segment length, BIC model evidence and Stratified Optimal
Resampling (Fearnhead & Clifford 2003). APPLD segments its demonstration with it, so the number of contexts
is found by the data (seed Sec. 4.1.1).

    MAP_t(j, q) = MAP*_j + log p(q) + ME_q(y_{j+1..t}) + log g(t - j)

Model classes (fitters, each returning the BIC evidence LL - (k/2) log n of a segment in O(1) from prefix sums):
  "gauss"       independent Gaussians per dimension, mean and variance (k = 2d)
  "gauss0"      zero-mean Gaussians, variance only (CHAMP's Gauss1D, generalised to d dims; k = d)
Parameters (CHAMP's CPParams): len_mean, len_sigma, min_seg_len, max_particles, resamp_particles.
The `ruptures` library (PELT with a BIC-like penalty) is available as `segment_ruptures` for comparison.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import erfc


@dataclass
class ChampParams:
    len_mean: float = 50.0
    len_sigma: float = 10.0
    min_seg_len: int = 2
    max_particles: int = 100
    resamp_particles: int = 100
    var_floor: float = 1e-4  # variances are floored so a constant stretch has finite evidence
    models: tuple[str, ...] = ("gauss",)
    seed: int = 0


@dataclass
class ChangeSegment:
    start: int  # first index
    end: int  # last index (inclusive)
    model: str
    mean: np.ndarray
    std: np.ndarray


class _Prefix:
    def __init__(self, y: np.ndarray):
        z = np.zeros((1, y.shape[1]))
        self.s1 = np.vstack([z, np.cumsum(y, axis=0)])
        self.s2 = np.vstack([z, np.cumsum(y * y, axis=0)])
        self.d = y.shape[1]

    def stats(self, a: int, b: int) -> tuple[int, np.ndarray, np.ndarray]:
        """n, sum, sum of squares of y[a..b] inclusive."""
        return b - a + 1, self.s1[b + 1] - self.s1[a], self.s2[b + 1] - self.s2[a]


def _evidence(model: str, n: int, s1: np.ndarray, s2: np.ndarray, d: int, floor: float) -> float:
    if model == "gauss":
        mean = s1 / n
        var = np.maximum(s2 / n - mean * mean, floor)
        k = 2 * d
    elif model == "gauss0":
        var = np.maximum(s2 / n, floor)
        k = d
    else:
        raise ValueError(f"unknown CHAMP model {model!r}; known: gauss, gauss0")
    ll = -0.5 * n * float(np.sum(np.log(2 * math.pi * var) + 1.0))
    return ll - 0.5 * k * math.log(n)


def _sor(logw: np.ndarray, n_keep: int, rng: np.random.Generator) -> np.ndarray:
    """Stratified Optimal Resampling: indices of the survivors."""
    w = np.exp(logw - logw.max())
    w /= w.sum()
    if len(w) <= n_keep:
        return np.arange(len(w))
    # alpha such that sum(min(1, w / alpha)) = n_keep: the k largest weights are kept with certainty
    ws = np.sort(w)[::-1]
    tail = np.cumsum(ws[::-1])[::-1]  # tail[k] = sum of ws[k:]
    alpha = None
    for k in range(n_keep):
        a = tail[k] / (n_keep - k)
        if ws[k] < a:
            alpha = a
            break
    if alpha is None:  # the n_keep largest all pass: keep exactly those
        return np.argsort(w)[::-1][:n_keep]
    keep = np.flatnonzero(w >= alpha)
    rest = np.flatnonzero(w < alpha)
    u = rng.uniform(0, alpha)
    acc = 0.0
    chosen = []
    for i in rest:
        acc += w[i]
        if acc >= u:
            chosen.append(i)
            u += alpha
    return np.concatenate([keep, np.array(chosen, dtype=np.int64)]).astype(np.int64)


def champ(y: np.ndarray, params: ChampParams | None = None) -> list[ChangeSegment]:
    """MAP segmentation of y (T, d) into segments of the model classes in `params.models`."""
    p = params or ChampParams()
    y = np.asarray(y, dtype=np.float64)
    if y.ndim == 1:
        y = y[:, None]
    if len(y) < p.min_seg_len:
        raise ValueError(f"need at least min_seg_len = {p.min_seg_len} points, got {len(y)}")
    if not np.all(np.isfinite(y)):
        raise ValueError("the signal holds NaN or inf")
    T, d = y.shape
    pre = _Prefix(y)
    rng = np.random.default_rng(p.seed)
    models = list(p.models)
    log_pq = -math.log(len(models))

    def phi(t: float) -> float:
        return 0.5 * erfc(-(t - p.len_mean) / (p.len_sigma * math.sqrt(2)))

    phi_min = phi(p.min_seg_len - 1)

    def log_g(ell: int) -> float:
        v = phi(ell) - phi(ell - 1)
        return math.log(v) if v > 0 else -1e300

    def log_1mg(ell: int) -> float:
        v = 1.0 - (phi(ell) - phi_min)
        return math.log(v) if v > 0 else -1e300

    # particles: arrays of (j, model index, prev_MAP)
    pj = [-1] * len(models)
    pq = list(range(len(models)))
    pprev = [0.0] * len(models)
    max_map = np.full(T, -np.inf)
    back_j = np.full(T, -2, dtype=np.int64)
    back_q = np.zeros(T, dtype=np.int64)
    for t in range(p.min_seg_len - 1, T):
        if t >= 2 * p.min_seg_len - 1:
            j = t - p.min_seg_len
            if np.isfinite(max_map[j]):
                for qi in range(len(models)):
                    pj.append(j)
                    pq.append(qi)
                    pprev.append(float(max_map[j]))
        n_part = len(pj)
        maps = np.empty(n_part)
        surv = np.empty(n_part)
        for k in range(n_part):
            j = pj[k]
            n, s1, s2 = pre.stats(j + 1, t)
            me = _evidence(models[pq[k]], n, s1, s2, d, p.var_floor)
            base = pprev[k] + log_pq + me
            maps[k] = base + log_g(t - j)
            surv[k] = base + log_1mg(t - j - 1)
        best = int(np.argmax(maps))
        max_map[t] = maps[best]
        back_j[t] = pj[best]
        back_q[t] = pq[best]
        if n_part > p.max_particles:
            ok = np.isfinite(surv)
            idx = np.flatnonzero(ok)
            keep = idx[_sor(surv[idx], p.resamp_particles, rng)]
            pj = [pj[i] for i in keep]
            pq = [pq[i] for i in keep]
            pprev = [pprev[i] for i in keep]
    segs: list[ChangeSegment] = []
    t = T - 1
    while t >= 0:
        j = int(back_j[t])
        a = j + 1
        seg = y[a:t + 1]
        segs.append(ChangeSegment(a, t, models[int(back_q[t])], seg.mean(axis=0), seg.std(axis=0)))
        if j < 0:
            break
        t = j
    return segs[::-1]


def segment_ruptures(y: np.ndarray, min_size: int = 2, penalty: float | None = None) -> list[tuple[int, int]]:
    """The `ruptures` alternative: PELT with a Gaussian (mean/variance) cost and a BIC-like penalty."""
    try:
        import ruptures as rpt
    except ImportError:
        raise RuntimeError("pip install ruptures to use the ruptures segmentation") from None
    y = np.asarray(y, dtype=np.float64).reshape(len(y), -1)
    pen = penalty if penalty is not None else (2 * y.shape[1] + 1) * math.log(len(y))
    bkps = rpt.Pelt(model="normal", min_size=min_size).fit(y).predict(pen=pen)
    starts = [0] + bkps[:-1]
    return [(s, e - 1) for s, e in zip(starts, bkps)]
