"""APPLE: Adaptive Planner Parameter Learning from Evaluative Feedback (Wang, Xiao, Warnell, Stone, RA-L 2021;
seed Sec. 6, Eq. 7-9).

From a feedback dataset F = {x_j, theta_j, e_j} (feedback segments, credited to decision steps by
appl.datasets.feedback.credit):
  discrete   F_phi(x) -> K predicted feedbacks over a parameter library; the loss (Eq. 7) is binary cross
             entropy for discrete feedback (e in {0, 1}) or mean squared error for continuous scores, on the arm
             that was taken only, each sample weighted by its credit; deployment = argmax (Eq. 8).
  continuous the critic F_phi(x, theta) fitted the same way (no bootstrapping: gamma = 0, a contextual bandit);
             the actor, a squashed Gaussian over Theta, minimises E[-F_phi(x, theta~) + alpha log pi(theta~|x)]
             (Eq. 9) with SAC's automatic temperature (alpha tuned so the entropy stays near -dim(Theta)).
Stable-Baselines3's SAC does not fit: it learns from an environment it drives (we learn offline from a
recorded dataset or between runs), bootstraps a target with twin critics and target networks (gamma = 0 makes
them pointless) and has no per-sample weights (our credit weights; feedback covers only some steps). The short
loop here is SAC's actor and temperature updates without the bootstrapped critic.

Exploration while collecting (discrete): epsilon-greedy with `epsilon_schedule` (linear from epsilon_start to
epsilon_end over the first epsilon_decay share of the runs, then epsilon_end).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from appl.datasets.feedback import CreditWindow, feedback_table
from appl.datasets.interaction import DatasetError, Segment
from appl.learners.base import LearnerError, check_kinds
from appl.meta import to_jsonable
from appl.nav.params import APPL_SPACE, ParamError, ParamSpace
from appl.policies.feedback import NAMED_SETS, Actor, FeedbackPolicy, apple_features, critic_net, feedback_net
from appl.policies.lineage import LINEAGE_KEY, data_record, make_lineage, parent_record
from appl.policies.observation import meta_observation
from appl.robot.laser import LaserConfig


@dataclass
class APPLEConfig:
    """APPLE's settings (Wang, Xiao, Warnell, Stone, RA-L 2021; seed Sec. 6). The network is the authors'
    deployed one (appl_reference Part B 4.2); what they did not publish (loss, crediting, epsilon) is our choice.

    continuous: learn the continuous policy (Eq. 9) instead of the discrete one (Eq. 7-8).
    library: a policy file holding a parameter library (APPLD/APPLI "library", or an APPLE "feedback" file);
        "data" = the library the feedback data was recorded with (its meta library); None = library_sets.
    library_sets: names of NAMED_SETS (the authors' APPLE library: default, curve, open, narrow_entrance,
        narrow_corridor) when no library file is given.
    credit_earliest, credit_latest: the credit window [t_e - earliest, t_e - latest] of a signal (seconds).
    epochs: passes over the feedback table per learning call (Adam).
    lr: Adam's learning rate of F_phi.
    batch: minibatch size.
    hidden: hidden units of F_phi (the authors: 128) and of the continuous actor and critic.
    weight_decay: Adam's L2 on F_phi.
    actor_steps: continuous: actor and temperature updates per learning call.
    actor_lr: continuous: Adam's learning rate of the actor and of log alpha.
    init_alpha: continuous: the starting temperature.
    target_entropy: continuous: SAC's target entropy; None = -dim(Theta) (SB3's "auto").
    epsilon_start, epsilon_end, epsilon_decay: discrete exploration schedule over the collection runs.
    explore_noise: continuous collection samples the actor (True) or takes its mean (False).
    seed: initial weights and minibatches.
    checkpoint_every: epochs between checkpoints of a resumable learning run.
    """

    continuous: bool = False
    library: str | None = None
    library_sets: tuple[str, ...] = ("default", "curve", "open", "narrow_entrance", "narrow_corridor")
    credit_earliest: float = 3.5
    credit_latest: float = 0.5
    epochs: int = 60
    lr: float = 1e-3
    batch: int = 64
    hidden: int = 128
    weight_decay: float = 0.0
    actor_steps: int = 300
    actor_lr: float = 3e-4
    init_alpha: float = 0.1
    target_entropy: float | None = None
    epsilon_start: float = 1.0
    epsilon_end: float = 0.05
    epsilon_decay: float = 0.6
    explore_noise: bool = True
    seed: int = 0
    checkpoint_every: int = 20

    def window(self) -> CreditWindow:
        return CreditWindow(self.credit_earliest, self.credit_latest)

    def check(self) -> None:
        """Raise ValueError naming the first setting out of its range."""
        self.window().check()
        for name in ("epochs", "batch", "hidden", "actor_steps", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1 (got {getattr(self, name)})")
        if not (0 <= self.epsilon_end <= self.epsilon_start <= 1):
            raise ValueError(f"need 0 <= epsilon_end ({self.epsilon_end}) <= epsilon_start ({self.epsilon_start}) "
                             "<= 1")
        if not 0 < self.epsilon_decay <= 1:
            raise ValueError(f"epsilon_decay is the share of runs epsilon decays over, in (0, 1] "
                             f"(got {self.epsilon_decay})")
        if self.lr <= 0 or self.actor_lr <= 0 or self.init_alpha <= 0:
            raise ValueError("lr, actor_lr and init_alpha must be positive")
        unknown = [n for n in self.library_sets if n not in NAMED_SETS]
        if unknown:
            raise ValueError(f"unknown parameter sets {unknown}; named sets: {', '.join(NAMED_SETS)}")

    def epsilon(self, run: int, runs: int) -> float:
        """epsilon of collection run `run` (0-based) of `runs`: linear decay, then constant."""
        decay_runs = max(1.0, self.epsilon_decay * runs)
        frac = min(1.0, run / decay_runs)
        return float(self.epsilon_start + frac * (self.epsilon_end - self.epsilon_start))


# ------------------------------------------------------------------------------------------------ the library
def load_library(cfg: APPLEConfig, space: ParamSpace | None = None, data: Sequence[Segment] = ()
                 ) -> tuple[np.ndarray, list[str], ParamSpace, dict | None]:
    """(K x P sets, names, Theta, parent record) from cfg.library (a policy file, or "data": the library the
    feedback segments `data` were recorded with) or cfg.library_sets."""
    if cfg.library is None:
        sp = space or APPL_SPACE
        if sp.dim != 8:
            raise LearnerError(f"the named sets are 8-parameter APPL sets; this Theta has {sp.dim}: give a library "
                               "file (--library)")
        lib = np.array([sp.validate(NAMED_SETS[n], "clip") for n in cfg.library_sets])
        names, parent = list(cfg.library_sets), None
    elif cfg.library == "data":
        recorded = [s.meta.get("library") for s in data]
        if not recorded or any(r is None for r in recorded):
            raise LearnerError("library 'data': every feedback segment must carry the library it was recorded with "
                               "(meta library); give a library file instead")
        lib = np.asarray(recorded[-1], dtype=float)
        if any(np.shape(r) != lib.shape or not np.allclose(r, lib, atol=1e-6) for r in recorded):
            raise LearnerError("library 'data': the feedback segments were recorded with different libraries; "
                               "learn from the segments of one library")
        names = list(data[-1].meta.get("set_names") or [f"set{i}" for i in range(len(lib))])
        sp = space or _data_space(data)
        if lib.ndim != 2 or lib.shape[1] != sp.dim:
            raise LearnerError(f"library 'data': the recorded library has shape {lib.shape}, Theta has {sp.dim} "
                               "parameters")
        parent = None
    else:
        from appl.policies.files import load_policy

        path = Path(cfg.library)
        try:
            pol = load_policy(path)
        except ParamError as exc:
            raise LearnerError(f"library: {exc}") from None
        sp = pol.space
        raw = getattr(pol, "library_list", None)
        if raw is None:
            raise LearnerError(f"{path} holds a {type(pol).__name__} with no parameter library; give an APPLD, "
                               "APPLI or discrete APPLE policy file")
        lib = np.asarray(raw)
        names = list(getattr(pol, "set_names", [])) or [f"set{i}" for i in range(len(lib))]
        parent = parent_record(path)
    if space is not None and space.params != sp.params:
        raise LearnerError(f"the library's Theta {list(sp.names)} differs from the policy's {list(space.names)}; "
                           "use a library made for the same parameter space")
    distinct = len({tuple(np.round(th, 6)) for th in lib})
    if distinct < 2:
        raise LearnerError(f"the library holds {distinct} distinct parameter set(s); APPLE chooses among at least 2")
    return lib, names, sp, parent


# ------------------------------------------------------------------------------------------------ the data
def segment_features(seg: Segment, angles: np.ndarray | None = None) -> np.ndarray:
    """x_j for every decision step of a feedback segment (apple_features of its meta-observation)."""
    angles = LaserConfig().angles if angles is None else angles
    out = np.empty((len(seg), 721), dtype=np.float32)
    for i in range(len(seg)):
        plan = seg.plan(i)
        obs = meta_observation(seg.t[i], seg.scan[i], angles, seg.pose[i], seg.vel[i], seg.goal[i],
                               plan if len(plan) > 1 else None, seg.theta[i])
        out[i] = apple_features(obs)
    return out


def check_data(data: Sequence[Segment], cfg: APPLEConfig, lib: np.ndarray | None, space: ParamSpace) -> None:
    """One-line errors for data APPLE cannot learn from (before any learning)."""
    check_kinds("apple", data)
    for i, s in enumerate(data):
        names = s.meta.get("space")
        if names is not None and list(names) != list(space.names):
            raise LearnerError(f"feedback segment {i} was recorded with Theta {names}, the library's is "
                               f"{list(space.names)}; use the library the data was collected with")
        if s.theta.shape[1] != space.dim:
            raise LearnerError(f"feedback segment {i} has {s.theta.shape[1]} parameters per step, Theta has "
                               f"{space.dim}")
        if s.scan.shape[1] != 720:
            raise LearnerError(f"feedback segment {i} has {s.scan.shape[1]} beams; APPLE reads 720")
        if not cfg.continuous:
            if np.any(s.arm < 0):
                raise LearnerError(f"feedback segment {i} has steps not taken from a library (arm -1); the discrete "
                                   "policy learns from library choices (use --continuous)")
            rec = s.meta.get("library")
            if rec is None or len(rec) != len(lib) or not np.allclose(np.asarray(rec, dtype=float), lib, atol=1e-6):
                got = "none" if rec is None else f"{len(rec)} sets"
                raise LearnerError(f"feedback segment {i} was collected with another library ({got}; this library "
                                   f"has {len(lib)} sets); give the library the data was collected with")
    if cfg.continuous:
        theta = np.vstack([s.theta for s in data])
        if np.all(np.ptp(theta, axis=0) < 1e-9):
            raise LearnerError("the parameter set never changed in the feedback data, so the critic cannot compare "
                               "sets; collect with an exploring policy, or learn the discrete policy over a library")
    try:
        feedback_table(list(data), cfg.window())
    except DatasetError as exc:
        raise LearnerError(str(exc)) from None


def data_key(data: Sequence[Segment], cfg: APPLEConfig) -> str:
    digest = hashlib.sha256()
    for s in data:
        for a in (s.t, s.scan, s.theta, s.arm, s.feedback_t, s.feedback_value):
            digest.update(np.ascontiguousarray(a).tobytes())
    digest.update(json.dumps(to_jsonable(dataclasses.asdict(cfg)), sort_keys=True).encode())
    return digest.hexdigest()


# ------------------------------------------------------------------------------------------------ learning
def _loss(pred_logit: torch.Tensor, e: torch.Tensor, w: torch.Tensor, ftype: str) -> torch.Tensor:
    if ftype == "discrete":
        per = F.binary_cross_entropy_with_logits(pred_logit, e, reduction="none")
    else:
        per = (torch.sigmoid(pred_logit) - e) ** 2
    return (per * w).sum() / w.sum().clamp_min(1e-9)


def learn(data: Sequence[Segment], config: APPLEConfig | None = None, *, log: Callable[[str], None] = print,
          init: FeedbackPolicy | None = None, checkpoint: str | Path | None = None) -> FeedbackPolicy:
    """The learner contract: feedback segments -> a FeedbackPolicy (lineage in meta["lineage"]).

    init: a policy to continue from (online learning between runs: its weights are the start).
    checkpoint: a file to save progress to every `checkpoint_every` epochs; a run with the same data and settings
    resumes from it (it is deleted when learning ends).
    """
    cfg = config or APPLEConfig()
    try:
        cfg.check()
    except ValueError as exc:
        raise LearnerError(f"APPLE settings: {exc}") from None
    data = list(data)
    if cfg.continuous:
        lib, names, parent = None, [], None
        space = init.space if init is not None else _data_space(data)
    else:
        lib, names, space, parent = load_library(cfg, init.space if init is not None else None, data)
    check_data(data, cfg, lib, space)
    if init is not None and init.variant != ("continuous" if cfg.continuous else "discrete"):
        raise LearnerError(f"cannot continue a {init.variant} policy as a "
                           f"{'continuous' if cfg.continuous else 'discrete'} one")
    if init is not None and not cfg.continuous and (len(init.library) != len(lib) or
                                                    not np.allclose(init.library, lib)):
        raise LearnerError("the policy to continue from has another library than the one given")
    t0 = time.perf_counter()
    table = feedback_table(data, cfg.window())
    feats = [segment_features(s) for s in data]
    x = torch.as_tensor(np.stack([feats[s][r] for s, r in zip(table.seg, table.row)]))
    e = torch.as_tensor(table.e, dtype=torch.float32)
    w = torch.as_tensor(table.weight, dtype=torch.float32)
    arm = torch.as_tensor(np.array([data[s].arm[r] for s, r in zip(table.seg, table.row)], dtype=np.int64))
    theta = np.array([data[s].theta[r] for s, r in zip(table.seg, table.row)])
    th = torch.as_tensor(np.clip(space.normalize(theta), -1, 1), dtype=torch.float32)
    gen = torch.Generator().manual_seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    dim = space.dim
    if cfg.continuous:
        actor = init.net if init is not None else Actor(dim, cfg.hidden)
        net = init.critic if init is not None and init.critic is not None else critic_net(dim, cfg.hidden)
        log_alpha = torch.tensor(float(init.log_alpha if init is not None else np.log(cfg.init_alpha)),
                                 requires_grad=True)
    else:
        net = init.net if init is not None else feedback_net(len(lib), cfg.hidden)
        actor, log_alpha = None, None
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    key = data_key(data, cfg)
    start = 0
    ckpt = None if checkpoint is None else Path(checkpoint)
    if ckpt is not None and ckpt.exists():
        state = torch.load(ckpt, map_location="cpu", weights_only=False)
        if state.get("key") == key:
            net.load_state_dict(state["net"])
            opt.load_state_dict(state["opt"])
            start = int(state["epoch"])
            log(f"APPLE: resuming from {ckpt} at epoch {start}")
    net.train()
    n = len(e)
    history = []
    for epoch in range(start, cfg.epochs):
        perm = torch.randperm(n, generator=gen)
        total = 0.0
        for i in range(0, n, cfg.batch):
            b = perm[i:i + cfg.batch]
            if cfg.continuous:
                logit = net(torch.cat([x[b], th[b]], dim=1))[:, 0]
            else:
                logit = net(x[b]).gather(1, arm[b, None])[:, 0]
            loss = _loss(logit, e[b], w[b], table.feedback_type)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(b)
        history.append(total / n)
        if ckpt is not None and (epoch + 1) % cfg.checkpoint_every == 0 and epoch + 1 < cfg.epochs:
            from appl.policies.files import save_blob

            save_blob({"key": key, "epoch": epoch + 1, "net": net.state_dict(), "opt": opt.state_dict()}, ckpt)
    net.eval()
    info: dict = {"samples": n, "signals": table.signals, "feedback_type": table.feedback_type,
                  "segments": len(data), "decision_steps": int(sum(len(s) for s in data)),
                  "loss_first": history[0] if history else None, "loss_last": history[-1] if history else None,
                  "mean_feedback": float(table.e.mean())}
    if cfg.continuous:
        info.update(_fit_actor(actor, net, log_alpha, np.vstack(feats), cfg, dim, gen))
    info["seconds"] = time.perf_counter() - t0
    if ckpt is not None and ckpt.exists():
        ckpt.unlink()
    lineage = make_lineage("apple", [data_record(data)], [parent] if parent else [], dataclasses.asdict(cfg),
                           cfg.seed)
    meta = {**info, "config": to_jsonable(dataclasses.asdict(cfg)), LINEAGE_KEY: lineage}
    if cfg.continuous:
        return FeedbackPolicy("continuous", space, actor, critic=net, log_alpha=float(log_alpha.detach()),
                              hidden=cfg.hidden, meta=meta)
    return FeedbackPolicy("discrete", space, net, lib, set_names=names, hidden=cfg.hidden, meta=meta)


def _data_space(data: Sequence[Segment]) -> ParamSpace:
    from appl.nav.params import SPACES

    names = data[0].meta.get("space") if data else None
    for sp in SPACES.values():
        if names is not None and list(sp.names) == list(names):
            return sp
    if names is None or list(names) == list(APPL_SPACE.names):
        return APPL_SPACE
    raise LearnerError(f"the data's Theta {names} is not a known parameter space; continue from a policy of it")


def _fit_actor(actor: Actor, critic: torch.nn.Module, log_alpha: torch.Tensor, states: np.ndarray,
               cfg: APPLEConfig, dim: int, gen: torch.Generator) -> dict:
    """Eq. 9 with SAC's temperature: min_psi E[alpha log pi - sigmoid(F(x, theta~))], alpha to target entropy."""
    target = -float(dim) if cfg.target_entropy is None else cfg.target_entropy
    opt_a = torch.optim.Adam(actor.parameters(), lr=cfg.actor_lr)
    opt_t = torch.optim.Adam([log_alpha], lr=cfg.actor_lr)
    xs = torch.as_tensor(states)
    for p in critic.parameters():
        p.requires_grad_(False)
    actor.train()
    f_mean = logp_mean = 0.0
    for _ in range(cfg.actor_steps):
        b = torch.randint(0, len(xs), (min(cfg.batch, len(xs)),), generator=gen)
        a, logp = actor(xs[b])
        f = torch.sigmoid(critic(torch.cat([xs[b], a], dim=1))[:, 0])
        alpha = log_alpha.exp().detach()
        loss = (alpha * logp - f).mean()
        opt_a.zero_grad()
        loss.backward()
        opt_a.step()
        t_loss = -(log_alpha * (logp.detach() + target)).mean()
        opt_t.zero_grad()
        t_loss.backward()
        opt_t.step()
        f_mean, logp_mean = f.mean().item(), logp.mean().item()
    for p in critic.parameters():
        p.requires_grad_(True)
    actor.eval()
    return {"actor_predicted_feedback": f_mean, "actor_entropy": -logp_mean, "alpha": float(log_alpha.detach().exp()),
            "target_entropy": target}


# ------------------------------------------------------------------------------------------------ offline
def learn_apple_from_dataset(data_dir: str | Path, out: str | Path, library: str | Path | None = None,
                             continuous: bool = False, config: APPLEConfig | None = None,
                             log: Callable[[str], None] = print) -> Path:
    """`appl learn apple --data DIR --library FILE --out FILE [--continuous]`: learn from a recorded feedback
    dataset and save the policy. Bad data or settings raise LearnerError before any learning; an interrupted run
    resumes from OUT.ckpt."""
    from appl.datasets.interaction import InteractionDataset

    torch.set_num_threads(1)  # small networks: more threads only wait on each other on a shared machine
    cfg = dataclasses.replace(config or APPLEConfig(), continuous=continuous,
                              library=None if library is None else str(library))
    try:
        cfg.check()
    except ValueError as exc:
        raise LearnerError(f"APPLE settings: {exc}") from None
    if cfg.library is not None and not Path(cfg.library).is_file():
        raise LearnerError(f"--library {cfg.library}: file not found; give an APPLD/APPLI/APPLE policy file")
    try:
        ds = InteractionDataset(data_dir)
        segs = ds.segments("feedback")
    except DatasetError as exc:
        raise LearnerError(str(exc)) from None
    if not segs:
        kinds = sorted({e["kind"] for e in ds.index["segments"]}) or ["nothing"]
        raise LearnerError(f"{data_dir} holds no feedback segments ({', '.join(kinds)}); APPLE learns from "
                           "evaluative feedback")
    if cfg.library is None and not continuous:
        rec = segs[0].meta.get("library")
        if rec is None:
            raise LearnerError("the data records no library; give --library FILE")
        names = [n for n, th in NAMED_SETS.items() for r in rec if np.allclose(th, r, atol=1e-6)]
        if len(names) == len(rec):
            cfg = dataclasses.replace(cfg, library_sets=tuple(names))
        else:
            raise LearnerError("the data's library is not the named sets; give the library file with --library")
    out = Path(out)
    policy = learn(segs, cfg, log=log, checkpoint=out.with_name(out.name + ".ckpt"))
    policy.meta[LINEAGE_KEY]["data"][0]["path"] = str(Path(data_dir).resolve())
    policy.save(out)
    log(f"APPLE ({'continuous' if continuous else 'discrete'}): {policy.meta['signals']} signals, "
        f"{policy.meta['samples']} credited samples, {policy.meta['seconds']:.1f} s -> {out}")
    return out
