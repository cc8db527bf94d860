"""The cycle of learning (seed Sec. 8, Alg. 4): APPLR1 -> deployments with people -> APPLR2.

Deployments (Alg. 4 lines 6-16). Pi starts as {pi_R} (APPLR1, the shipped src/appl/data/applr.pt unless
`applr1` names another file). In each environment of `envs` (the seed's Env. 1-4 as hand-built courses:
course:env1 open space, course:env2 narrow gap, course:env3 narrow corridor with an extra-narrow part,
course:env4 obstacle field) the latest policy of Pi is deployed and watched by a simulated user for
`judge_trials` trials.

The satisfaction rule (stated, the same for every user and environment): the user is satisfied when every watched
trial reaches the goal and none of the intervention triggers of appl.humans.intervener fires: no near-collision
(real footprint clearance < rules.collision_margin), no stuck robot (< rules.stuck_progress m of progress in
rules.stuck_seconds), no recovery behaviour, not slower than rules.slow_ratio of the speed the person would drive
there for rules.slow_seconds, no jerky motion (rules.jerk_flips sign changes of the angular command in 2 s).

When unsatisfied the user gives the interaction of their modality (`modalities`, one per environment):
"demonstration" -> a full teleoperated drive (appl.humans.teleop) -> APPLD; "interventions" -> the
interventions and watched stretches of the judged trials themselves (appl.humans.intervener) -> APPLI;
"feedback" -> APPLE (when a learner "apple" is registered in appl.learners.base.LEARNERS). The learner runs
through the learner contract with the deployed policy as --base, the learned policy is evaluated against it
(`eval_trials`, recorded in its lineage), deployed from then on and added to Pi (Alg. 4 lines 12-14). Every
learner of the cycle learns in one Theta: APPLR's 8-parameter box `appl8` (bc_space), so every policy of Pi is
an action of pi_R's meta-environment.

Simulated training (Alg. 4 lines 18-27): every pi in Pi minus pi_R is compared with pi_R on the training worlds
(`train_worlds`, the BARN training set; generated worlds when BARN is absent) under the applr-paper protocol
(`compare_trials`); where pi's mean trial time is lower, pi explores (appl.learners.applr2) and TD3 updates pi_R
into APPLR2, which is added to Pi.

Folder: config.json (the cycle's config; a folder of another configuration is refused), Pi/ (the policy files,
linked by lineage), stages/NN-*/ (each stage's data, judgement, evaluation and done.json, kept), cycle.json (the
stage list with times). A killed cycle resumes at the first stage without done.json; inside a stage the
evaluations resume from their rows and APPLR2 from its checkpoint.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from appl.config import differences
from appl.datasets.interaction import InteractionDataset, Segment
from appl.episode.runner import EpisodeConfig
from appl.errors import ApplError
from appl.eval.against_base import evaluate_against_base, policy_file_spec, record_evaluation
from appl.humans.evaluator import EvaluatorTraits
from appl.humans.intervener import InterventionRules, SimulatedIntervener
from appl.humans.record import record_drive
from appl.humans.teleop import SimulatedTeleoperator
from appl.learners.appld import APPLDConfig
from appl.learners.apple import APPLEConfig
from appl.learners.appli import APPLIConfig
from appl.learners.applr2 import APPLR2Config
from appl.learners.bc import CMAConfig
from appl.meta import run_record, to_jsonable, write_bytes_atomic, write_json_atomic
from appl.policies.files import load_policy
from appl.policies.lineage import LINEAGE_KEY, make_lineage, parent_record

SHIPPED_APPLR = Path(__file__).resolve().parents[1] / "data" / "applr.pt"
MODALITY_LEARNER = {"demonstration": "appld", "interventions": "appli", "feedback": "apple"}
CYCLE_THETA = "appl8"


class CycleError(ApplError):
    """The cycle folder or settings cannot be used. The message names the problem and the fix."""


@dataclass
class CycleConfig:
    """The cycle of learning (seed Sec. 8, Alg. 4).

    envs: the deployment environments (world specs), in order.
    modalities: each environment's user's interaction: demonstration, interventions or feedback.
    judge_trials: trials the user watches before judging a deployment.
    eval_trials: trials of a learned policy and its base on the environment (recorded in the lineage).
    time_limit: seconds per trial on a course (the physical-course protocol: 200).
    rules: the satisfaction rule (the intervention triggers) and the interventions of the interventions user.
    user_seed: seed of the simulated users (user k gets user_seed + k).
    appld, appli: the learners' configs (bc_space appl8: one Theta for the whole cycle).
    apple: APPLE's config (discrete APPLE over the deployed policy's parameter library: the seed's "APPLE
        improves the context predictor of APPLI").
    evaluator: the feedback user's traits (appl.humans.evaluator).
    apple_runs, apple_round_size, apple_budget: the feedback user's watched runs, runs per policy update and the
        wall-clock budget (s) of the online learning (appl.experiments.apple.train_online).
    applr1: the pi_R policy file ("" = the shipped src/appl/data/applr.pt).
    train_worlds: the simulation environments E (default the BARN training worlds; gen:50@applr without BARN).
    compare_trials: trials per training world of the comparison of each pi with pi_R.
    applr2: APPLR2's TD3 settings and budget.
    seed: seed of the evaluations.
    """

    envs: tuple[str, ...] = ("course:env1", "course:env2", "course:env3", "course:env4")
    modalities: tuple[str, ...] = ("demonstration", "demonstration", "interventions", "feedback")
    judge_trials: int = 2
    eval_trials: int = 3
    time_limit: float = 200.0
    rules: InterventionRules = field(default_factory=InterventionRules)
    user_seed: int = 0
    appld: APPLDConfig = field(default_factory=lambda: APPLDConfig(bc_space=CYCLE_THETA, cma=CMAConfig(maxiter=40)))
    appli: APPLIConfig = field(default_factory=lambda: APPLIConfig(bc_space=CYCLE_THETA, cma=CMAConfig(maxiter=40)))
    apple: APPLEConfig = field(default_factory=APPLEConfig)
    evaluator: EvaluatorTraits = field(default_factory=EvaluatorTraits)
    apple_runs: int = 8
    apple_round_size: int = 2
    apple_budget: float = 900.0
    applr1: str = ""
    train_worlds: str = "barn:train@applr"
    compare_trials: int = 2
    applr2: APPLR2Config = field(default_factory=APPLR2Config)
    seed: int = 0

    def check(self) -> None:
        if len(self.envs) != len(self.modalities) or not self.envs:
            raise CycleError(f"give one modality per environment ({len(self.envs)} envs, {len(self.modalities)} "
                             "modalities)")
        bad = [m for m in self.modalities if m not in MODALITY_LEARNER]
        if bad:
            raise CycleError(f"unknown modality {bad[0]!r}; use {', '.join(MODALITY_LEARNER)}")
        for name in ("judge_trials", "eval_trials", "compare_trials", "apple_runs", "apple_round_size"):
            if getattr(self, name) < 1:
                raise CycleError(f"{name} must be >= 1 (got {getattr(self, name)})")
        if self.appld.bc_space != CYCLE_THETA or self.appli.bc_space != CYCLE_THETA:
            raise CycleError(f"every learner of the cycle learns in Theta {CYCLE_THETA!r} (pi_R's space); "
                             "leave appld.bc_space and appli.bc_space at appl8")


def quick_config(seed: int = 0) -> CycleConfig:
    """Single-region courses, tiny CMA-ES and classifier budgets, one judged trial, two generated worlds and a
    few dozen TD3 steps: exercises every stage (CI); it does not reproduce any number."""
    cma = CMAConfig(popsize=4, maxiter=2, workers=1, seed=seed)
    return CycleConfig(
        envs=("course:open+open", "course:corridor+gap", "course:corridor+squeeze", "course:corridor+field"),
        judge_trials=1, eval_trials=1,
        time_limit=100.0, rules=InterventionRules(max_interventions=2),
        appld=APPLDConfig(bc_space=CYCLE_THETA, cma=cma, classifier_epochs=10),
        appli=APPLIConfig(bc_space=CYCLE_THETA, cma=cma, classifier_epochs=10, lr=1e-3, confident_share=0.0,
                          translation_views=0),
        apple=APPLEConfig(epochs=10), apple_runs=2, apple_round_size=2, apple_budget=120.0,
        train_worlds="gen:0-1@applr", compare_trials=1,
        applr2=APPLR2Config(total_steps=30, learning_starts=15, critic_warmup=10, batch_size=16, checkpoint_every=10,
                            seed=seed),
        seed=seed)


# ---------------------------------------------------------------------------------------------- folder
def _stage_done(folder: Path) -> dict | None:
    path = folder / "done.json"
    return json.loads(path.read_text()) if path.exists() else None


def _finish(folder: Path, record: dict, t0: float) -> dict:
    record = {**record, "seconds": time.perf_counter() - t0}
    write_json_atomic(folder / "done.json", record)
    return record


def open_cycle(out: Path, cfg: CycleConfig) -> None:
    """Create the cycle folder or check that it holds this configuration (one-line error otherwise)."""
    path = out / "config.json"
    new = json.loads(json.dumps(to_jsonable(cfg)))
    if path.exists():
        try:
            saved = json.loads(path.read_text())["cycle"]
        except (json.JSONDecodeError, KeyError):
            raise CycleError(f"{path} is not a cycle configuration; give another --out") from None
        diff = differences(saved, new, defaults=CycleConfig())
        if diff:
            raise CycleError(f"{out} holds a cycle of another configuration ({', '.join(diff[:6])}"
                             f"{' ...' if len(diff) > 6 else ''}); give another --out or the same settings")
        return
    if out.exists() and any(out.iterdir()):
        raise CycleError(f"{out} exists and is not a cycle folder (no config.json); give another --out")
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, {"cycle": new, **run_record(new, {"seed": cfg.seed, "user_seed": cfg.user_seed})})


def _save_data(folder: Path, segments: list[Segment]) -> Path:
    if folder.exists():
        shutil.rmtree(folder)  # an interrupted stage records its data again
    ds = InteractionDataset(folder, laser={"beams": int(segments[0].scan.shape[1])}, create=True)
    for s in segments:
        ds.append(s)
    return folder


# ---------------------------------------------------------------------------------------------- deployments
def judge(world, policy, cfg: CycleConfig, user: int) -> tuple[bool, list[dict], list[Segment], list[Segment]]:
    """The user watches `policy` for judge_trials trials: (satisfied, per-trial record, interventions,
    observations). The interventions are what an interventions user gives (Alg. 4 line 11)."""
    ep = EpisodeConfig(time_limit=cfg.time_limit)
    trials, interventions, observations = [], [], []
    for k in range(cfg.judge_trials):
        person = SimulatedIntervener(world, rules=cfg.rules, seed=cfg.user_seed + 100 * user + k)
        observed: list[Segment] = []
        segs, res = person.watch(policy, seed=cfg.seed * 1000 + k, config=ep, observed=observed)
        interventions += segs
        observations += observed
        trials.append({"trial": k, "outcome": res.outcome, "time": float(res.time),
                       "triggers": [{"type": s.meta["type"], "onset": float(s.meta.get("onset", 0.0)),
                                     "trigger_state": s.meta.get("trigger_state")} for s in segs]})
    satisfied = all(t["outcome"] == "success" and not t["triggers"] for t in trials)
    return satisfied, trials, interventions, observations


def _interaction(modality: str, world, spec: str, cfg: CycleConfig, user: int, interventions, observations
                 ) -> list[Segment]:
    if modality == "demonstration":
        seg, outcome = record_drive(world, SimulatedTeleoperator(world, seed=cfg.user_seed + 100 * user).command,
                                    cfg.seed, EpisodeConfig(time_limit=cfg.time_limit))
        if outcome != "success":
            raise CycleError(f"the simulated demonstrator did not finish {spec} ({outcome})")
        segs = [seg]
    elif modality == "interventions":
        segs = list(interventions) + list(observations)
    else:
        raise CycleError("feedback is learned online (appl.experiments.apple.train_online), not from one recording")
    for s in segs:
        s.meta["world_spec"] = spec
    return segs


def _learner_config(method: str, cfg: CycleConfig):
    return {"appld": cfg.appld, "appli": cfg.appli}[method]


def _feedback_stage(folder: Path, k: int, cfg: CycleConfig, deployed: Path, world, workers,
                    log: Callable[[str], None]):
    """The feedback user (Alg. 4 line 11, evaluative feedback): online discrete APPLE over the deployed policy's
    parameter library, the simulated evaluator watching; returns (policy, data folder)."""
    from appl.experiments.apple import train_online
    from appl.policies.feedback import FeedbackPolicy
    from appl.policies.files import read_blob

    has_library = read_blob(deployed).get("kind") in ("library", "feedback")
    if not has_library:
        log(f"  {deployed.stem} has no parameter library: APPLE chooses among the authors' named sets")
    acfg = dataclasses.replace(cfg.apple, library=str(deployed.resolve()) if has_library else None, seed=cfg.seed,
                               continuous=False)
    traits = dataclasses.replace(cfg.evaluator, feedback="discrete")
    state = train_online(folder / "apple", world, acfg, traits, cfg.apple_runs, cfg.apple_round_size,
                         workers or 2, cfg.apple_budget, cfg.time_limit, seed=cfg.seed + k,
                         log=lambda m: log(f"  {m}"))
    policy = FeedbackPolicy.load(folder / "apple" / "policy.pt")
    policy.meta["online"] = {**policy.meta.get("online", {}), "runs": state["runs"], "signals": state["signals"],
                             "stopped": state.get("stopped")}
    return policy, folder / "apple" / "feedback.appldata"


def deploy_stage(out: Path, k: int, cfg: CycleConfig, deployed: Path, world, log: Callable[[str], None],
                 workers: int | None = None) -> dict:
    """Alg. 4 lines 9-15 in environment k (0-based): judge, interact, learn, deploy, add to Pi."""
    from appl.learners.base import LEARNERS, get_learner

    spec, modality = cfg.envs[k], cfg.modalities[k]
    folder = out / "stages" / f"{k + 1:02d}-env{k + 1}"
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    policy = load_policy(deployed)
    policy.name = deployed.stem
    satisfied, trials, interventions, observations = judge(world, policy, cfg, k)
    write_json_atomic(folder / "judgement.json", {"env": spec, "deployed": deployed.name, "satisfied": satisfied,
                                                  "trials": trials})
    log(f"env {k + 1} ({spec}): {deployed.stem} deployed, {len(trials)} watched trials: "
        + "; ".join(f"{t['outcome']} {t['time']:.1f} s, {len(t['triggers'])} triggers "
                    f"({''.join(x['type'] for x in t['triggers'])})" for t in trials)
        + f" -> user {k} {'satisfied' if satisfied else 'unsatisfied'}")
    record = {"env": spec, "modality": modality, "deployed_before": deployed.name, "satisfied": satisfied,
              "judged": trials}
    if satisfied:
        return _finish(folder, {**record, "deployed_after": deployed.name, "learned": None}, t0)
    method = MODALITY_LEARNER[modality]
    if method not in LEARNERS:
        log(f"env {k + 1}: the user gives {modality}, but learner {method!r} is not available in this appl; "
            "nothing learned")
        return _finish(folder, {**record, "deployed_after": deployed.name, "learned": None,
                                "missing_learner": method}, t0)
    t_learn = time.perf_counter()
    if method == "apple":
        log(f"env {k + 1}: feedback: the user watches up to {cfg.apple_runs} runs -> APPLE (online)")
        learned, data = _feedback_stage(folder, k, cfg, deployed, world, workers, log)
    else:
        segments = _interaction(modality, world, spec, cfg, k, interventions, observations)
        data = _save_data(folder / "data.appldata", segments)
        log(f"env {k + 1}: {modality}: {len(segments)} segments ({sum(len(s) for s in segments)} steps) -> "
            f"{method.upper()}")
        t_learn = time.perf_counter()
        learned = get_learner(method)(segments, _learner_config(method, cfg), log=lambda m: log(f"  {m}"))
    learn_seconds = time.perf_counter() - t_learn
    lineage = learned.meta[LINEAGE_KEY]
    for d in lineage["data"]:
        d["path"] = str(data.resolve())
    lineage["parents"] = [parent_record(deployed)]
    lineage["cycle"] = {"env": spec, "user": k, "modality": modality}
    path = out / "Pi" / f"{method}-env{k + 1}.pt"
    learned.save(path)
    ev = evaluate_against_base(path, spec, folder / "eval", base_path=deployed, trials=cfg.eval_trials,
                               seed=cfg.seed, progress=False)
    record_evaluation(path, ev)
    log(f"env {k + 1}: {path.stem} {ev['mean_time']:.1f} s ({ev['success']}/{cfg.eval_trials}) vs "
        f"{deployed.stem} {ev['baseline_mean_time']:.1f} s ({ev['baseline_success']}/{cfg.eval_trials}); deployed")
    return _finish(folder, {**record, "deployed_after": path.name, "learned": path.name, "data": str(data),
                            "learn_seconds": learn_seconds, "evaluation": ev}, t0)


# ---------------------------------------------------------------------------------------------- APPLR2
def compare_stage(folder: Path, pi_r: Path, others: list[Path], cfg: CycleConfig, barn_root, workers,
                  log: Callable[[str], None]) -> dict:
    """Alg. 4 line 21: the training worlds where each pi beats pi_R (lower mean trial time, applr-paper)."""
    from appl.eval.protocols import get_protocol, trial_time
    from appl.eval.report import load_run
    from appl.eval.runner import evaluate_or_set_aside

    proto = dataclasses.replace(get_protocol("applr-paper"), seed=cfg.seed)
    specs = [policy_file_spec("pi_R", pi_r)] + [policy_file_spec(p.stem, p) for p in others]
    run = evaluate_or_set_aside(folder / "compare", specs, proto, worlds_spec=cfg.train_worlds,
                                trials=cfg.compare_trials, workers=workers, barn_root=barn_root)
    _, rows, _ = load_run(run)
    times: dict[tuple[str, str], list[float]] = {}
    for r in rows:
        times.setdefault((r["policy"], r["world"]), []).append(trial_time(r, proto))
    worlds = sorted({w for _, w in times}, key=lambda w: [r["world_index"] for r in rows if r["world"] == w][0])
    beats = {}
    for p in others:
        beats[p.stem] = [w for w in worlds if (p.stem, w) in times and ("pi_R", w) in times
                         and np.mean(times[(p.stem, w)]) < np.mean(times[("pi_R", w)])]
        log(f"APPLR2: {p.stem} beats pi_R in {len(beats[p.stem])} of {len(worlds)} training worlds")
    mean = {p: float(np.mean([v for (q, _), vs in times.items() if q == p for v in vs])) for p, _ in times}
    result = {"worlds": worlds, "beats": beats, "mean_time": mean, "run": str(run), "trials": cfg.compare_trials}
    write_json_atomic(folder / "compare.json", result)
    return result


def applr2_stage(out: Path, cfg: CycleConfig, pi_set: list[Path], barn_root, workers,
                 log: Callable[[str], None]) -> dict:
    from appl.learners.applr2 import train_applr2
    from appl.world.registry import resolve_worlds

    folder = out / "stages" / f"{len(cfg.envs) + 1:02d}-applr2"
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    pi_r, others = pi_set[0], pi_set[1:]
    if not others:
        log("APPLR2: Pi holds only pi_R (every user was satisfied or no learner ran): pi_R is not updated")
        return _finish(folder, {"applr2": None, "reason": "no human-taught policy"}, t0)
    cmp_path = folder / "compare.json"
    cmp = json.loads(cmp_path.read_text()) if cmp_path.exists() else compare_stage(
        folder, pi_r, others, cfg, barn_root, workers, log)
    t_compare = time.perf_counter() - t0
    by_name = {w.name: w for w in resolve_worlds(cfg.train_worlds, barn_root=barn_root)}
    explorers = [(p.stem, p, [by_name[w] for w in cmp["beats"][p.stem]]) for p in others if cmp["beats"][p.stem]]
    if not explorers:
        log("APPLR2: no training world where a human-taught policy beats pi_R: pi_R is not updated")
        return _finish(folder, {"applr2": None, "reason": "no world where a human-taught policy beats pi_R",
                                "compare_seconds": t_compare}, t0)
    t1 = time.perf_counter()
    policy_path = train_applr2(pi_r, explorers, cfg.applr2, folder / "td3", log=log)
    from appl.policies.neural import NeuralPolicy

    pol = NeuralPolicy.load(policy_path)
    pol.meta[LINEAGE_KEY] = make_lineage(
        "applr2", [{"kind": "exploration", "worlds": sorted({w.name for _, _, ws in explorers for w in ws}),
                    "pairs": [[n, w.name] for n, _, ws in explorers for w in ws], "steps": cfg.applr2.total_steps}],
        parents=[parent_record(pi_r)] + [parent_record(p) for _, p, _ in explorers], config=cfg.applr2,
        seed=cfg.applr2.seed)
    dest = out / "Pi" / "applr2.pt"
    pol.save(dest)
    return _finish(folder, {"applr2": dest.name, "explorers": {n: len(ws) for n, _, ws in explorers},
                            "compare_seconds": t_compare, "td3_seconds": time.perf_counter() - t1,
                            "train_state": json.loads((folder / "td3" / "state.json").read_text())}, t0)


# ---------------------------------------------------------------------------------------------- the cycle
def resolve_train_worlds(spec: str, barn_root) -> str:
    """`spec`, or generated worlds with the APPLR start/goal when it names BARN and the dataset is absent."""
    from appl.world.barn import find_barn_root
    from appl.world.world import WorldError

    if spec.startswith("barn:"):
        try:
            find_barn_root(barn_root)
        except WorldError:
            return "gen:0-49@applr"
    return spec


def run_cycle(out: str | Path, cfg: CycleConfig | None = None, barn_root=None, workers: int | None = None,
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run (or resume) the cycle of learning in `out` (see the module docstring). Returns the cycle record."""
    from appl.world.registry import resolve_worlds

    cfg = cfg or CycleConfig()
    cfg.check()
    train = resolve_train_worlds(cfg.train_worlds, barn_root)
    if train != cfg.train_worlds:
        log(f"the BARN dataset was not found: the simulated training uses {train} instead of {cfg.train_worlds}")
        cfg = dataclasses.replace(cfg, train_worlds=train)
    out = Path(out)
    worlds = []
    for spec in cfg.envs:  # every world and the training set are checked before any work
        ws = resolve_worlds(spec, barn_root=barn_root)
        if len(ws) != 1:
            raise CycleError(f"deployment environment {spec!r} gives {len(ws)} worlds; give one world each")
        worlds.append(ws[0])
    resolve_worlds(cfg.train_worlds, barn_root=barn_root)
    applr1 = Path(cfg.applr1) if cfg.applr1 else SHIPPED_APPLR
    if not applr1.is_file():
        raise CycleError(f"APPLR1 policy {applr1} not found; give an existing file (applr1=...)")
    pi_r = load_policy(applr1)
    if pi_r.space.name != CYCLE_THETA:
        raise CycleError(f"APPLR1 {applr1} acts in Theta {pi_r.space.name!r}; the cycle's Theta is {CYCLE_THETA}")
    open_cycle(out, cfg)
    from appl.eval.protocols import EvalError
    from appl.eval.runner import _Lock

    lock = _Lock(out)
    try:
        lock.__enter__()
    except EvalError as exc:
        raise CycleError(str(exc).replace("another evaluation", "another cycle run")) from None
    try:
        return _run_stages(out, cfg, worlds, applr1, barn_root, workers, log)
    finally:
        lock.__exit__(None, None, None)


def _run_stages(out: Path, cfg: CycleConfig, worlds: list, applr1: Path, barn_root, workers,
                log: Callable[[str], None]) -> dict[str, Any]:
    t_start = time.perf_counter()
    stages: list[dict] = []

    # stage 0: pi_R trained in E (Alg. 4 line 3): the shipped APPLR1 (or the given file), copied into Pi
    folder = out / "stages" / "00-applr1"
    done = _stage_done(folder)
    if done is None:
        t0 = time.perf_counter()
        folder.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(out / "Pi" / "applr1.pt", applr1.read_bytes())
        done = _finish(folder, {"applr1": "applr1.pt", "source": str(applr1)}, t0)
    stages.append({"stage": "00-applr1", **done})
    pi_set = [out / "Pi" / "applr1.pt"]
    deployed = pi_set[0]
    for k, world in enumerate(worlds):
        done = _stage_done(out / "stages" / f"{k + 1:02d}-env{k + 1}")
        if done is None:
            done = deploy_stage(out, k, cfg, deployed, world, log, workers)
        else:
            log(f"env {k + 1}: done before ({'satisfied' if done['satisfied'] else 'learned ' + str(done['learned'])})")
        stages.append({"stage": f"{k + 1:02d}-env{k + 1}", **done})
        deployed = out / "Pi" / done["deployed_after"]
        if done.get("learned"):
            pi_set.append(out / "Pi" / done["learned"])
    name = f"{len(cfg.envs) + 1:02d}-applr2"
    done = _stage_done(out / "stages" / name)
    if done is None:
        done = applr2_stage(out, cfg, pi_set, barn_root, workers, log)
    stages.append({"stage": name, **done})
    record = {"out": str(out), "Pi": [p.name for p in pi_set] + ([done["applr2"]] if done.get("applr2") else []),
              "stages": [{"stage": s["stage"], "seconds": s["seconds"]} for s in stages], "detail": stages,
              "seconds_this_run": time.perf_counter() - t_start}
    write_json_atomic(out / "cycle.json", record)
    return record


# ---------------------------------------------------------------------------------------------- the experiment
#: the seed's Table "Cycle-of-Learning Performance in Env. 1-4" (mean, std in s) and its p-value table
SEED_TABLE = {
    1: {"DWA": (9.8, 0.5), "APPLR1": (4.4, 0.3)},
    2: {"DWA": (30.2, 1.4), "APPLR1": (18.6, 3.6), "APPLD": (12.5, 0.4)},
    3: {"DWA": (56.9, 2.5), "APPLR1": (57.5, 5.8), "APPLD": (38.1, 2.3), "APPLI": (37.0, 2.0)},
    4: {"DWA": (109.2, 6.5), "APPLR1": (103.4, 12.8), "APPLD": (90.6, 6.0), "APPLI": (88.8, 2.9),
        "APPLE": (76.4, 3.5), "APPLR2": (81.6, 5.6)},
}
SEED_P = {1: ("APPLR1", "DWA", 4.5e-8), 2: ("APPLD", "APPLR1", 5.5e-3), 3: ("APPLI", "APPLD", 0.45),
          4: ("APPLE", "APPLI", 2.9e-4)}
SEED_BARN = {"APPLR1": 24.7, "APPLR2": 24.0}
COLUMNS = ("DWA", "APPLR1", "APPLD", "APPLI", "APPLE", "APPLR2")


@dataclass
class CycleExperimentConfig:
    """`appl experiment cycle` (seed Sec. 8: Tables "Cycle-of-Learning Performance" and "P-Values", APPLR2 vs
    APPLR1 on BARN).

    cycle: the cycle of learning (CycleConfig).
    table_trials: trials per method and environment (seed: 5), physical-course protocol.
    barn_worlds: the worlds of APPLR2 vs APPLR1 (seed: all 300 BARN worlds), applr-paper protocol.
    barn_trials: trials per BARN world (the applr-paper protocol's 40 are out of reach on 2 cores).
    """

    cycle: CycleConfig = field(default_factory=CycleConfig)
    table_trials: int = 5
    barn_worlds: str = "barn:all"
    barn_trials: int = 4


def quick_experiment_config(seed: int = 0) -> CycleExperimentConfig:
    return CycleExperimentConfig(cycle=quick_config(seed), table_trials=2, barn_worlds="barn:0,8", barn_trials=2)


def _method_files(cycle_dir: Path, record: dict) -> dict[str, Path]:
    """Table column -> policy file; a learner used in two environments gives its latest policy."""
    files = {"APPLR1": cycle_dir / "Pi" / "applr1.pt"}
    for s in record["detail"]:
        if s.get("learned"):
            files[s["learned"].split("-")[0].upper()] = cycle_dir / "Pi" / s["learned"]
        if s.get("applr2"):
            files["APPLR2"] = cycle_dir / "Pi" / s["applr2"]
    return files


def cycle_table(out: Path, cfg: CycleExperimentConfig, record: dict, workers=None) -> dict:
    """Each environment with DWA, APPLR1 and the methods learned up to it (APPLR2 in the last), as the seed."""
    from appl.eval.protocols import get_protocol
    from appl.eval.report import load_run
    from appl.eval.runner import evaluate_or_set_aside
    from appl.eval.stats import policy_times, welch
    from appl.policies.registry import fixed_spec

    cycle_dir = Path(record["out"])
    proto = dataclasses.replace(get_protocol("physical-course"), seed=cfg.cycle.seed,
                                time_limit=cfg.cycle.time_limit)
    table = {}
    learned_by_env = {}
    for s in record["detail"]:
        if s["stage"].endswith(tuple(f"-env{k + 1}" for k in range(len(cfg.cycle.envs)))) and s.get("learned"):
            learned_by_env[int(s["stage"].split("-env")[1])] = s["learned"].split("-")[0].upper()
    files = _method_files(cycle_dir, record)
    for k, spec in enumerate(cfg.cycle.envs, start=1):
        methods = ["DWA", "APPLR1"] + [m for e, m in sorted(learned_by_env.items()) if e <= k]
        if k == len(cfg.cycle.envs) and "APPLR2" in files:
            methods.append("APPLR2")
        methods = list(dict.fromkeys(methods))
        specs = [fixed_spec("DWA") if m == "DWA" else policy_file_spec(m, files[m]) for m in methods]
        t0 = time.perf_counter()
        run = evaluate_or_set_aside(out / "table" / f"env{k}", specs, proto, worlds_spec=spec,
                                    trials=cfg.table_trials, workers=workers)
        _, rows, _ = load_run(run)
        times = policy_times(rows)
        cells = {m: {"mean": float(np.mean(times[m])), "std": float(np.std(times[m], ddof=1)) if len(times[m]) > 1
                     else 0.0, "success": sum(r["outcome"] == "success" for r in rows if r["policy"] == m),
                     "trials": len(times[m])} for m in methods}
        best = sorted(methods, key=lambda m: cells[m]["mean"])[:2]
        _, p = welch(times[best[0]], times[best[1]]) if len(best) == 2 else (None, None)
        taught = learned_by_env.get(k)
        table[k] = {"env": spec, "cells": cells, "best": best, "p": None if p is None or np.isnan(p) else p,
                    "taught_here": taught, "taught_is_best": taught is not None and best[0] == taught,
                    "seconds": time.perf_counter() - t0, "run": str(run)}
    return table


def barn_comparison(out: Path, cfg: CycleExperimentConfig, record: dict, barn_root=None, workers=None) -> dict:
    """APPLR2 vs APPLR1 on BARN (applr-paper): mean times overall, in the worlds where a human-taught policy beat
    APPLR1 in the comparison, elsewhere, and per-world Welch tests."""
    from appl.eval.protocols import get_protocol, trial_time
    from appl.eval.report import load_run
    from appl.eval.runner import evaluate_or_set_aside
    from appl.eval.stats import welch

    files = _method_files(Path(record["out"]), record)
    if "APPLR2" not in files:
        return {"skipped": "no APPLR2 (pi_R was not updated)"}
    proto = dataclasses.replace(get_protocol("applr-paper"), seed=cfg.cycle.seed)
    t0 = time.perf_counter()
    specs = [policy_file_spec("APPLR1", files["APPLR1"]), policy_file_spec("APPLR2", files["APPLR2"])]
    run = evaluate_or_set_aside(out / "barn", specs, proto, worlds_spec=cfg.barn_worlds, trials=cfg.barn_trials,
                                workers=workers, barn_root=barn_root)
    _, rows, _ = load_run(run)
    per: dict[str, dict[str, list[float]]] = {}
    for r in rows:
        per.setdefault(r["world"], {}).setdefault(r["policy"], []).append(trial_time(r, proto))
    stage = next((s for s in record["detail"] if s["stage"].endswith("applr2")), {})
    cmp_path = Path(record["out"]) / "stages" / stage.get("stage", "") / "compare.json"
    beaten = set()
    if cmp_path.is_file():
        for ws in json.loads(cmp_path.read_text())["beats"].values():
            beaten |= set(ws)

    def group(names) -> dict:
        names = [w for w in names if len(per[w]) == 2]
        a = [v for w in names for v in per[w]["APPLR1"]]
        b = [v for w in names for v in per[w]["APPLR2"]]
        worse = better = 0
        for w in names:
            t, p = welch(per[w]["APPLR2"], per[w]["APPLR1"])
            if not np.isnan(p) and p < 0.05:
                worse += t > 0
                better += t < 0
        return {"worlds": len(names), "APPLR1": float(np.mean(a)) if a else None,
                "APPLR2": float(np.mean(b)) if b else None, "APPLR2_significantly_worse": int(worse),
                "APPLR2_significantly_better": int(better)}

    worlds = sorted(per)
    return {"worlds_spec": cfg.barn_worlds, "trials": cfg.barn_trials, "all": group(worlds),
            "where_taught_beat_applr1": group([w for w in worlds if w in beaten]),
            "elsewhere": group([w for w in worlds if w not in beaten]), "seconds": time.perf_counter() - t0,
            "run": str(run)}


def _fmt(x, nd=1) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def _fmt_p(p) -> str:
    return "-" if p is None else f"{p:.2g}"


def write_cycle_report(out: Path, cfg: CycleExperimentConfig, record: dict, table: dict, barn: dict,
                       times: dict) -> Path:
    from appl.policies.history import render_tree

    lines = ["# Cycle of learning (seed Sec. 8, Alg. 4)", "",
             f"Config: `{out / 'cycle_experiment.json'}` (and `{record['out']}/config.json`).", "",
             "## Deployments (Alg. 4 lines 6-16)", "",
             "Satisfaction rule: every watched trial reaches the goal and no intervention trigger fires (near-"
             "collision, stuck, recovery, slower than "
             f"{cfg.cycle.rules.slow_ratio} of the person's speed for {cfg.cycle.rules.slow_seconds} s, jerky).", "",
             "| env | deployed | watched trials | user | modality | learned | learned vs deployed (eval) |",
             "|---|---|---|---|---|---|---|"]
    for s in record["detail"]:
        if "judged" not in s:
            continue
        judged = "; ".join(f"{t['outcome']} {t['time']:.1f} s " + ("".join(x["type"] for x in t["triggers"]) or "-")
                           for t in s["judged"])
        ev = s.get("evaluation")
        evs = (f"{ev['mean_time']:.1f} s vs {ev['baseline_mean_time']:.1f} s ({ev['trials']} trials)" if ev else
               ("learner " + s["missing_learner"] + " not available" if s.get("missing_learner") else "-"))
        lines.append(f"| {s['env']} | {s['deployed_before']} | {judged} | "
                     f"{'satisfied' if s['satisfied'] else 'unsatisfied'} | {s['modality']} | "
                     f"{s.get('learned') or '-'} | {evs} |")
    lines += ["", f"## Table: traversal time (s), {cfg.table_trials} trials, physical-course protocol "
              "(ours / seed)", "", "| env | " + " | ".join(COLUMNS) + " |", "|---" * (len(COLUMNS) + 1) + "|"]
    for k, row in table.items():
        cells = []
        for m in COLUMNS:
            c = row["cells"].get(m)
            seed = SEED_TABLE.get(k, {}).get(m)
            ours = "" if c is None else (f"**{c['mean']:.1f}±{c['std']:.1f}**" if m == row["best"][0] else
                                         f"{c['mean']:.1f}±{c['std']:.1f}") + f" ({c['success']}/{c['trials']})"
            cells.append(f"{ours or '-'} / {seed[0]}±{seed[1]}" if seed else (ours or "-"))
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    lines += ["", "## Welch t-test of the best two per environment (ours / seed)", "",
              "| env | best two (ours) | p (ours) | taught here is best | seed's pair | seed's p |",
              "|---|---|---|---|---|---|"]
    for k, row in table.items():
        sp = SEED_P.get(k)
        p = _fmt_p(row["p"])
        taught = "-" if not row["taught_here"] else f"{row['taught_here']}: {'yes' if row['taught_is_best'] else 'no'}"
        lines.append(f"| {k} | {' vs '.join(row['best'])} | {p}"
                     f" | {taught} | "
                     f"{sp[0] + ' vs ' + sp[1] if sp else '-'} | {sp[2] if sp else '-'} |")
    lines += ["", "## APPLR2 vs APPLR1 on BARN (applr-paper protocol)", ""]
    if "skipped" in barn:
        lines.append(f"Not run: {barn['skipped']}.")
    else:
        lines += [f"Worlds {barn['worlds_spec']}, {barn['trials']} trials per world and policy; seed: APPLR1 "
                  f"{SEED_BARN['APPLR1']} s, APPLR2 {SEED_BARN['APPLR2']} s (all 300 worlds).", "",
                  "| worlds | n | APPLR1 (s) | APPLR2 (s) | APPLR2 significantly worse | significantly better |",
                  "|---|---|---|---|---|---|"]
        for key, label in (("all", "all"), ("where_taught_beat_applr1", "where a human-taught policy beat APPLR1"),
                           ("elsewhere", "elsewhere")):
            g = barn[key]
            lines.append(f"| {label} | {g['worlds']} | {_fmt(g['APPLR1'], 2)} | {_fmt(g['APPLR2'], 2)} | "
                         f"{g['APPLR2_significantly_worse']} | {g['APPLR2_significantly_better']} |")
    lines += ["", "## Policy history (the set Pi, `appl policies list " + f"{record['out']}/Pi`)", "", "```",
              render_tree(Path(record["out"]) / "Pi"), "```", "", "## Time per stage", "",
              "| stage | seconds |", "|---|---|"]
    for s in record["stages"]:
        lines.append(f"| cycle {s['stage']} | {s['seconds']:.0f} |")
    for name, sec in times.items():
        lines.append(f"| {name} | {sec:.0f} |")
    path = out / "cycle_report.md"
    from appl.meta import write_text_atomic

    write_text_atomic(path, "\n".join(lines) + "\n")
    return path


def run_cycle_experiment(out: str | Path, cfg: CycleExperimentConfig | None = None, barn_root=None,
                         workers: int | None = None, log: Callable[[str], None] = print) -> Path:
    """`appl experiment cycle`: the cycle (out/cycle, resumed), the seed's cycle table with the t-tests
    (out/table/envK), APPLR2 vs APPLR1 on BARN (out/barn), and the report out/cycle_report.md."""
    from appl.eval.stats import clean

    cfg = cfg or CycleExperimentConfig()
    out = Path(out)
    if cfg.table_trials < 2:
        raise CycleError(f"table_trials must be >= 2 for the t-tests (got {cfg.table_trials})")
    t0 = time.perf_counter()
    barn_spec = resolve_train_worlds(cfg.barn_worlds, barn_root)
    if barn_spec != cfg.barn_worlds:
        log(f"the BARN dataset was not found: APPLR2 vs APPLR1 runs on {barn_spec}")
        cfg = dataclasses.replace(cfg, barn_worlds=barn_spec)
    from appl.world.registry import resolve_worlds

    resolve_worlds(cfg.barn_worlds.split("@")[0] + "@applr", barn_root=barn_root)
    record = run_cycle(out / "cycle", cfg.cycle, barn_root=barn_root, workers=workers, log=log)
    t_cycle = time.perf_counter() - t0
    table = cycle_table(out, cfg, record, workers)
    t_table = time.perf_counter() - t0 - t_cycle
    barn = barn_comparison(out, cfg, record, barn_root, workers)
    times = {"this run: cycle (resumed stages count 0)": t_cycle, "table": t_table,
             "barn": time.perf_counter() - t0 - t_cycle - t_table, "total this run": time.perf_counter() - t0}
    write_json_atomic(out / "cycle_experiment.json", clean({"config": to_jsonable(cfg), "cycle": record,
                                                             "table": table, "barn": barn, "seconds": times,
                                                             **run_record(None, {"seed": cfg.cycle.seed})}))
    report = write_cycle_report(out, cfg, record, table, barn, times)
    for k, row in table.items():
        log(f"env {k}: " + ", ".join(f"{m} {c['mean']:.1f}±{c['std']:.1f}" for m, c in row["cells"].items())
            + f"; best two {' vs '.join(row['best'])}, p {_fmt_p(row['p'])}")
    if "all" in barn:
        log(f"BARN {barn['worlds_spec']}: APPLR1 {_fmt(barn['all']['APPLR1'], 2)} s, APPLR2 "
            f"{_fmt(barn['all']['APPLR2'], 2)} s")
    log(f"report: {report}")
    return report
