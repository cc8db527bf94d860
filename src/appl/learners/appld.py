"""APPLD: Adaptive Planner Parameter Learning from Demonstration (Xiao et al., RA-L 2020; seed Sec. 4, Alg. 2).

  1. segment the demonstration into contexts with CHAMP (the number of contexts is found by the data);
  2. behaviour-clone one parameter set per context (seed Eq. 2: CMA-ES on the open-loop replay loss);
  3. train the context classifier f_phi on the labelled scans;
  together with the mode filter (Eq. 4) these are the APPLD policy pi_D = M(B_phi(x)).

The segmentation signal (the paper does not pin it down; appl_reference Part B 2.3) is, per step, the
demonstrated v and w and two scan summaries (the mean of the ranges capped at 5 m, and the smallest range),
standardised and averaged over `downsample` steps.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from appl.datasets.interaction import Segment, sub_segment
from appl.learners.base import LearnerError
from appl.learners.bc import DEFAULT_BC_SPACE, CMAConfig, clone_parameters
from appl.learners.champ import ChampParams, champ, segment_ruptures
from appl.learners.context import seeded, train_classifier
from appl.nav.params import bc_space
from appl.policies.context import appld_features, appld_mlp
from appl.policies.library import ParameterLibraryPolicy
from appl.policies.lineage import LINEAGE_KEY, data_record, make_lineage


@dataclass
class APPLDConfig:
    """APPLD's settings (Xiao et al., RA-L 2020; seed Sec. 4).

    downsample: controller steps (20 Hz) per segmentation sample.
    champ: CHAMP's segment-length prior, shortest segment (samples) and variance floor of the signal.
    segmenter: "champ" (the paper's) or "ruptures" (PELT; the changepoint extra).
    cma: CMA-ES settings of the behaviour cloning per context.
    classifier_epochs: training epochs of the context classifier.
    window: the mode filter's p (Eq. 4).
    h: the behaviour-cloning weights of (v, w) (Eq. 2's H).
    bc_space: the parameter box CMA-ES searches and the library declares (nav.params.BC_SPACE_NAMES).
    standardize: standardise each beam by the demonstration's mean and std before the MLP (named deviation;
        False = the authors' raw ranges; docs/deviations.md).
    seed: the classifier's initial weights and batch order.
    """

    downsample: int = 10
    champ: ChampParams = field(default_factory=lambda: ChampParams(len_mean=20, len_sigma=15, min_seg_len=4,
                                                                   var_floor=0.1))
    segmenter: str = "champ"
    cma: CMAConfig = field(default_factory=CMAConfig)
    classifier_epochs: int = 100
    window: int = 3
    h: tuple[float, float] = (1.0, 1.0)
    bc_space: str = DEFAULT_BC_SPACE
    standardize: bool = True
    seed: int = 0

    def settings(self) -> dict:
        """Everything that shapes the learned library, in JSON types: what a saved policy records, so that an
        experiment reuses it only when it would learn the same one."""
        d = {**dataclasses.asdict(self), "cma": self.cma.budget()}
        return json.loads(json.dumps(d))


def segmentation_signal(seg: Segment, downsample: int) -> np.ndarray:
    scan = np.minimum(np.nan_to_num(seg.scan.astype(np.float64), posinf=5.0), 5.0)
    feats = np.column_stack([seg.action[:, 0], seg.action[:, 1], scan.mean(axis=1), scan.min(axis=1)])
    n = len(feats) // downsample
    if n < 2:
        raise ValueError(f"the demonstration is too short to segment ({len(feats)} steps)")
    f = feats[: n * downsample].reshape(n, downsample, -1).mean(axis=1)
    return (f - f.mean(axis=0)) / (f.std(axis=0) + 1e-9)


def learn_appld(demo: Segment, cfg: APPLDConfig | None = None, log=print) -> tuple[ParameterLibraryPolicy, dict]:
    cfg = cfg or APPLDConfig()
    space = bc_space(cfg.bc_space)
    t0 = time.perf_counter()
    sig = segmentation_signal(demo, cfg.downsample)
    if cfg.segmenter == "champ":
        spans = [(s.start, s.end) for s in champ(sig, cfg.champ)]
    elif cfg.segmenter == "ruptures":
        spans = segment_ruptures(sig, min_size=cfg.champ.min_seg_len)
    else:
        raise ValueError(f"unknown segmenter {cfg.segmenter!r}; use 'champ' or 'ruptures'")
    bounds = [(a * cfg.downsample, (b + 1) * cfg.downsample) for a, b in spans]
    bounds[-1] = (bounds[-1][0], len(demo))
    t_seg = time.perf_counter() - t0
    log(f"APPLD: {len(bounds)} contexts found by CHAMP ({t_seg:.1f} s)")
    library, losses = {}, {}
    for k, (a, b) in enumerate(bounds, start=1):
        theta, loss, _ = clone_parameters(sub_segment(demo, a, b), space, cfg.cma, cfg.h)
        library[k], losses[k] = theta, loss
        log(f"  context {k}: steps {a}-{b - 1}, BC loss {loss:.4f}, theta {np.round(theta, 2).tolist()}")
    t_bc = time.perf_counter() - t0 - t_seg
    labels = np.zeros(len(demo), dtype=np.int64)
    for k, (a, b) in enumerate(bounds):
        labels[a:b] = k
    x = appld_features(demo.scan)
    net = seeded(cfg.seed, lambda: appld_mlp(x.shape[1], len(bounds), standardize=cfg.standardize))
    if cfg.standardize:
        net[0].fit(x)
    stats = train_classifier(net, x, labels, evidential=False, epochs=cfg.classifier_epochs, seed=cfg.seed)
    t_all = time.perf_counter() - t0
    info = {"contexts": bounds, "bc_loss": losses, "classifier": stats, "config": cfg.settings(), "seconds": {
        "segmentation": t_seg, "cloning": t_bc, "classifier": t_all - t_seg - t_bc, "total": t_all}}
    policy = ParameterLibraryPolicy("appld", library, net, space, cfg.window, meta=info)
    return policy, info


def learn(data: Sequence[Segment], config: APPLDConfig | None = None, *, log=print) -> ParameterLibraryPolicy:
    """The learner contract: one demonstration (a segment of kind "demonstration") -> an APPLD library policy,
    its lineage in meta["lineage"]."""
    demos = [s for s in data if s.kind == "demonstration"]
    if len(demos) != 1:
        kinds = sorted({s.kind for s in data}) or ["none"]
        raise LearnerError(f"APPLD learns from one demonstration; the data holds {len(demos)} (segment kinds: "
                           f"{', '.join(kinds)}); record one with `appl record` or pick one segment")
    cfg = config or APPLDConfig()
    policy, info = learn_appld(demos[0], cfg, log)
    policy.meta = {**info, LINEAGE_KEY: make_lineage("appld", [data_record(demos)], config=cfg.settings(),
                                                     seed=cfg.seed)}
    return policy
