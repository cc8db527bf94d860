"""APPLI: Adaptive Planner Parameter Learning from Interventions (Wang, Xiao et al., ICRA 2021; seed Sec. 5,
Alg. 3).

Each intervention (Type A: the robot failed; Type B: it was clearly suboptimal) is one context; its short
teleoperated segment is behaviour-cloned into one parameter set (seed Eq. 2). An Evidential Deep Learning
classifier learns which intervention context a scan belongs to; at deployment the confidence rule (Eq. 6,
epsilon_u = 0.8) falls back to the default parameters (context 0) when the classifier is unsure, and the mode
filter (Eq. 4) smooths the choice.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from appl.datasets.interaction import ARRAYS, Segment
from appl.learners.base import LearnerError, check_kinds
from appl.learners.bc import DEFAULT_BC_SPACE, LEGACY_BC_SPACE, CMAConfig, clone_parameters
from appl.learners.context import ScanAugment, seeded, train_classifier, translate_scans
from appl.nav.params import bc_space
from appl.policies.context import APPLI_BEAMS, ConvScanNet, appli_features
from appl.policies.library import ParameterLibraryPolicy
from appl.policies.lineage import LINEAGE_KEY, data_record, make_lineage


@dataclass
class APPLIConfig:
    """APPLI's settings (Wang, Xiao et al., ICRA 2021; seed Sec. 5); the classifier defaults are the authors'
    deployed ones (appl_reference Part B 3.3).

    cma: CMA-ES settings of the per-intervention behaviour cloning.
    epsilon_u: the confidence threshold of Eq. 6.
    classifier_epochs, lr, batch, val_frac: EDL training (Adam).
    confident_share, classifier_max_factor: named deviation: after classifier_epochs, train on (a fifth of them
        at a time, up to classifier_max_factor times as many) while some context has less than confident_share
        of its own samples at confidence >= epsilon_u; 0 = the authors' fixed epochs (docs/deviations.md).
    kl_annealing_epochs: lambda_t = min(1, t / this); 0 = lambda 1 from the start, as the authors ran.
    weight_decay: Adam's L2 (the authors: none).
    augment: the authors' mirror, +-0.05 m noise and +-crop_shift degree crop-shift augmentations.
    crop_shift: degrees of the crop shift.
    translation, translation_views: the authors' translation augmentation: translation_views copies of every
        scan re-projected from a sensor moved by up to +-translation m per axis (0 = off).
    path_check: context 0 also when the global path turns pi/3 or more away within its first metre.
    window: the mode filter's p (Eq. 4).
    h: the behaviour-cloning weights of (v, w).
    bc_space: the parameter box the cloning searches and the library declares (nav.params.BC_SPACE_NAMES).
    use_confidence: False = the seed's ablation without the confidence measure.
    seed: the classifier's initial weights, batches and augmentations.
    observations, observation_share: named deviation: the watched stretches without intervention are
        no-context samples (capped at observation_share times the intervention steps); False = the authors'
        training data (docs/deviations.md).
    """

    cma: CMAConfig = field(default_factory=CMAConfig)
    epsilon_u: float = 0.8
    classifier_epochs: int = 500
    confident_share: float = 0.9
    classifier_max_factor: float = 6.0
    lr: float = 3e-4
    batch: int = 32
    val_frac: float = 0.2
    kl_annealing_epochs: int = 0
    weight_decay: float = 0.0
    augment: bool = True
    crop_shift: float = 10.0
    translation: float = 0.10
    translation_views: int = 4
    path_check: bool = True
    window: int = 3
    h: tuple[float, float] = (1.0, 1.0)
    bc_space: str = DEFAULT_BC_SPACE
    use_confidence: bool = True
    seed: int = 0
    observations: bool = True
    observation_share: float = 1.0

    def settings(self) -> dict:
        """Everything but the CMA-ES budget: what a saved library records, to tell whether it can be reused."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k != "cma"}

    def check(self) -> None:
        """Raise ValueError naming the first setting out of its range (before any learning starts)."""
        bc_space(self.bc_space)
        if self.crop_shift < 0:
            raise ValueError(f"crop_shift must be >= 0 degrees (got {self.crop_shift})")
        if self.translation < 0 or self.translation_views < 0:
            raise ValueError(f"translation ({self.translation}) and translation_views ({self.translation_views}) "
                             "must be >= 0; 0 turns the translation augmentation off")
        if not 0.0 <= self.confident_share <= 1.0:
            raise ValueError(f"confident_share must be in [0, 1] (got {self.confident_share}); 0 trains the fixed "
                             "classifier_epochs")
        if self.classifier_max_factor < 1:
            raise ValueError(f"classifier_max_factor must be >= 1 (got {self.classifier_max_factor}); 1 trains the "
                             "fixed classifier_epochs")
        if self.observation_share < 0:
            raise ValueError(f"observation_share must be >= 0 (got {self.observation_share})")


def thin_observations(observations: list[Segment], n_max: int) -> np.ndarray:
    """At most n_max scans (rows), evenly spaced over all observation steps."""
    if not observations or n_max <= 0:
        return np.zeros((0, 0), dtype=np.float32)
    scans = np.vstack([s.scan for s in observations])
    return scans[np.linspace(0, len(scans) - 1, min(len(scans), n_max)).round().astype(int)]


def bc_key(segments: list[Segment], cma: CMAConfig, h: tuple[float, float], space: str) -> str:
    """A digest of what the cloned parameter sets depend on: the segments (every array and the navigation
    bounds of the replay), the CMA-ES budget and seed, H and the search box. Equal keys give the same sets."""
    digest = hashlib.sha256()
    for seg in segments:
        for name in ARRAYS:
            digest.update(np.ascontiguousarray(getattr(seg, name)).tobytes())
        digest.update(json.dumps(seg.meta.get("nav_bounds")).encode())
    budget = {**cma.budget(), "h": [float(v) for v in h]}
    if space != LEGACY_BC_SPACE:  # keys made before the box was a setting stay valid for their box alone
        budget["space"] = space
    digest.update(json.dumps(budget).encode())
    return digest.hexdigest()


def learn_appli(interventions: list[Segment], cfg: APPLIConfig | None = None, log=print,
                observations: list[Segment] | None = None,
                cloned: dict | None = None) -> tuple[ParameterLibraryPolicy, dict]:
    """Alg. 3. `observations`: watched stretches without intervention, used when cfg.observations is set.
    `cloned`: the "info" of an earlier run whose "bc_key" matches (`bc_key`), together with its "library"
    ({context: theta}); its parameter sets are reused and only the classifier is trained again."""
    cfg = cfg or APPLIConfig()
    if not interventions:
        raise ValueError("APPLI needs at least one intervention segment")
    cfg.check()
    space = bc_space(cfg.bc_space)
    t0 = time.perf_counter()
    key = bc_key(interventions, cfg.cma, cfg.h, cfg.bc_space)
    if cloned is not None and cloned.get("bc_key") == key:
        library = {k: space.validate(np.asarray(cloned["library"][k]), "raise")
                   for k in range(1, len(interventions) + 1)}
        losses = {k: float(cloned["bc_loss"][str(k)] if str(k) in cloned["bc_loss"] else cloned["bc_loss"][k])
                  for k in library}
        bc_seconds = float(cloned.get("bc_seconds", 0.0))
        log(f"APPLI: reusing the {len(library)} cloned parameter sets of an earlier run (same segments and BC)")
    else:
        library, losses = {}, {}
        for k, seg in enumerate(interventions, start=1):
            theta, loss, _ = clone_parameters(seg, space, cfg.cma, cfg.h)
            library[k], losses[k] = theta, loss
            log(f"APPLI: intervention {k} (type {seg.meta.get('type', '?')}, {len(seg)} steps): BC loss {loss:.4f}")
        bc_seconds = time.perf_counter() - t0
    t_classifier = time.perf_counter()
    narrow = min(s.scan.shape[1] for s in interventions)
    if narrow < APPLI_BEAMS:
        raise ValueError(f"APPLI's classifier reads the central {APPLI_BEAMS} beams of the scan; an intervention "
                         f"has only {narrow} beams (record with the 720-beam, 270-degree laser)")
    scans = [s.scan for s in interventions]
    y = np.concatenate([np.full(len(s), k) for k, s in enumerate(interventions)])
    if cfg.observations and observations:
        widths = {s.scan.shape[1] for s in interventions + list(observations)}
        if len(widths) > 1:
            raise ValueError(f"interventions and observations have different scan widths {sorted(widths)}; "
                             "record them with the same laser")
        none = thin_observations(list(observations), int(cfg.observation_share * len(y)))
        if len(none):
            scans.append(none)
            y = np.concatenate([y, np.full(len(none), -1)])
        log(f"APPLI: {len(none)} observed scans as no-context samples")
    net = seeded(cfg.seed, lambda: ConvScanNet(APPLI_BEAMS, len(interventions)))
    if cfg.augment:
        # full-width features; each batch takes a shifted (up to crop_shift degrees), mirrored, noisy centre crop
        x = np.vstack([appli_features(sc, beams=sc.shape[1]) for sc in scans])
        if cfg.translation > 0 and cfg.translation_views > 0:
            raw = np.vstack(scans)
            rng = np.random.default_rng(cfg.seed + 7)
            views = [x] + [appli_features(translate_scans(
                raw, rng.uniform(-cfg.translation, cfg.translation, (len(raw), 2))), beams=raw.shape[1])
                for _ in range(cfg.translation_views)]
            x = np.stack(views, axis=1)  # (n, 1 + views, width)
        per_degree = x.shape[-1] / 270.0  # beams per degree of the full-width scan
        aug = ScanAugment(APPLI_BEAMS, int(round(cfg.crop_shift * per_degree)), mirror=True, noise=0.05 / 5.0)
    else:
        x, aug = np.vstack([appli_features(sc) for sc in scans]), None
    stats = train_classifier(net, x, y, evidential=True, epochs=cfg.classifier_epochs, lr=cfg.lr, batch=cfg.batch,
                             annealing_epochs=cfg.kl_annealing_epochs, weight_decay=cfg.weight_decay,
                             val_frac=cfg.val_frac, augment=aug, seed=cfg.seed,
                             epsilon_u=cfg.epsilon_u, until_confident=cfg.confident_share or None,
                             max_epochs=round(cfg.classifier_max_factor * cfg.classifier_epochs),
                             check_every=max(1, cfg.classifier_epochs // 5))
    # seconds: the whole learning time, the cloning's included when its sets were reused from an earlier run
    classifier_seconds = time.perf_counter() - t_classifier
    if aug is not None:
        stats["augment"] = {"max_shift": aug.max_shift, "views": int(x.shape[1]) if x.ndim == 3 else 1}
    info = {"bc_loss": losses, "classifier": stats, "bc_key": key, "bc_seconds": bc_seconds,
            "classifier_seconds": classifier_seconds, "seconds": bc_seconds + classifier_seconds,
            "config": cfg.settings()}
    eps = cfg.epsilon_u if cfg.use_confidence else 0.0
    policy = ParameterLibraryPolicy("appli", library, net, space, cfg.window, eps, meta=info,
                                    path_check=cfg.path_check and cfg.use_confidence)
    return policy, info


def learn(data: Sequence[Segment], config: APPLIConfig | None = None, *, log=print) -> ParameterLibraryPolicy:
    """The learner contract: intervention segments (and "observation" segments, the watched stretches) -> an
    APPLI library policy with its lineage in meta["lineage"]."""
    check_kinds("appli", data)
    interventions = [s for s in data if s.kind == "intervention"]
    observations = [s for s in data if s.kind == "observation"]
    if not interventions:
        raise LearnerError("APPLI needs at least one intervention segment; the data holds only observations")
    cfg = config or APPLIConfig()
    try:
        cfg.check()
    except ValueError as exc:
        raise LearnerError(f"APPLI settings: {exc}") from None
    policy, info = learn_appli(interventions, cfg, log, observations=observations)
    policy.meta = {**info, LINEAGE_KEY: make_lineage("appli", [data_record(list(data))], config=cfg.settings(),
                                                     seed=cfg.seed)}
    return policy
