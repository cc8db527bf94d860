"""APPLI: Adaptive Planner Parameter Learning from Interventions (Wang, Xiao et al., ICRA 2021; seed Sec. 5,
Alg. 3).

Each intervention (Type A: the robot failed; Type B: it was clearly suboptimal) is one context; its short
teleoperated segment is behaviour-cloned into one parameter set (seed Eq. 2). An Evidential Deep Learning
classifier learns which intervention context a scan belongs to; at deployment the confidence rule (Eq. 6,
epsilon_u = 0.8) falls back to the default parameters (context 0) when the classifier is unsure, and the mode
filter (Eq. 4) smooths the choice.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from appl.datasets.interaction import Segment
from appl.learners.bc import CMAConfig, clone_parameters
from appl.learners.context import ConvScanNet, appli_features, train_classifier
from appl.nav.params import APPL_SPACE, ParamSpace
from appl.policies.library import ParameterLibraryPolicy


@dataclass
class APPLIConfig:
    cma: CMAConfig = field(default_factory=CMAConfig)
    epsilon_u: float = 0.8
    classifier_epochs: int = 60
    lr: float = 3e-4
    weight_decay: float = 0.005
    window: int = 3
    h: tuple[float, float] = (1.0, 1.0)
    use_confidence: bool = True  # False = the seed's ablation "without the confidence measure"


def learn_appli(interventions: list[Segment], cfg: APPLIConfig | None = None, space: ParamSpace = APPL_SPACE,
                log=print) -> tuple[ParameterLibraryPolicy, dict]:
    cfg = cfg or APPLIConfig()
    if not interventions:
        raise ValueError("APPLI needs at least one intervention segment")
    t0 = time.perf_counter()
    library, losses = {}, {}
    for k, seg in enumerate(interventions, start=1):
        theta, loss, _ = clone_parameters(seg, space, cfg.cma, cfg.h)
        library[k], losses[k] = theta, loss
        log(f"APPLI: intervention {k} (type {seg.meta.get('type', '?')}, {len(seg)} steps): BC loss {loss:.4f}")
    x = np.vstack([appli_features(s.scan) for s in interventions])
    y = np.concatenate([np.full(len(s), k) for k, s in enumerate(interventions)])
    net = ConvScanNet(x.shape[1], len(interventions))
    stats = train_classifier(net, x, y, evidential=True, epochs=cfg.classifier_epochs, lr=cfg.lr, batch=32,
                             weight_decay=cfg.weight_decay)
    info = {"bc_loss": losses, "classifier": stats, "seconds": time.perf_counter() - t0}
    eps = cfg.epsilon_u if cfg.use_confidence else 0.0
    return ParameterLibraryPolicy("appli", library, net, space, cfg.window, eps, meta=info), info
