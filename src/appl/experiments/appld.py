"""`appl experiment appld`: the seed's APPLD experiment (Sec. 4.2) on a chained course.

A simulated demonstrator drives the course once (the demonstration); APPLD learns a parameter library from it
(CHAMP contexts, BC per context, classifier); a "no context" baseline clones one parameter set on the whole
demonstration. Then, under the physical-course protocol (five trials): the default planner, the no-context set,
APPLD, and the demonstrator itself (five more drives), traversal time mean and std with Welch t-tests, and
where each method spends its time (seconds per course region in every trial, and their mean).

--quick: a two-region course, tiny CMA-ES budgets, two trials (exercises the pipeline for CI).
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from appl.config import ConfigError
from appl.datasets.interaction import Segment
from appl.episode.runner import EpisodeConfig, run_episode
from appl.eval.protocols import Protocol, episode_config, get_protocol
from appl.eval.report import load_run, write_report
from appl.eval.runner import evaluate_or_set_aside, trial_seed
from appl.eval.stats import clean, policy_times, welch
from appl.humans.record import record_drive
from appl.humans.teleop import HumanTraits, SimulatedTeleoperator
from appl.learners.appld import APPLDConfig, learn_appld
from appl.learners.bc import EXPERIMENT_CMA_ITERS, LEGACY_BC_SPACE, CMAConfig, clone_parameters, saved_settings
from appl.meta import run_record, write_json_atomic
from appl.nav.params import bc_space as bc_space_of
from appl.policies.library import ParameterLibraryPolicy
from appl.policies.registry import PolicySpec, build_policy, file_spec, fixed_spec
from appl.world.courses import load_course, make_course, time_in_regions
from appl.world.world import World


@dataclass
class APPLDExperimentConfig:
    """`appl experiment appld` (seed Sec. 4.2); any field can be set with `--set section.field=value`.

    quick: a two-region course, tiny CMA-ES budgets, two trials (CI).
    seed: the course, the demonstrator, the learning and the evaluation.
    trials: trials per method (None = the physical-course protocol's five).
    workers: processes for CMA-ES and the evaluation (None = all cores).
    appld: APPLD's settings (learners.appld.APPLDConfig).
    """

    quick: bool = False
    seed: int = 0
    trials: int | None = None
    workers: int | None = None
    appld: APPLDConfig = field(default_factory=lambda: APPLDConfig(cma=CMAConfig(maxiter=EXPERIMENT_CMA_ITERS)))

    @classmethod
    def preset(cls, quick: bool = False) -> APPLDExperimentConfig:
        if not quick:
            return cls()
        return cls(quick=True, appld=APPLDConfig(cma=CMAConfig(popsize=4, maxiter=2, workers=1),
                                                 classifier_epochs=30))

    def check(self) -> None:
        """Every setting before any work."""
        bc_space_of(self.appld.bc_space)
        if self.appld.cma.maxiter < 1:
            raise ConfigError(f"appld.cma.maxiter {self.appld.cma.maxiter}: give at least 1 CMA-ES generation "
                              f"per context (default {EXPERIMENT_CMA_ITERS})")
        if self.trials is not None and self.trials < 1:
            raise ConfigError(f"trials must be >= 1 (got {self.trials})")
        if self.appld.segmenter not in ("champ", "ruptures"):
            raise ConfigError(f"appld.segmenter {self.appld.segmenter!r}: use champ or ruptures")


def run_appld_experiment(out: Path, cfg: APPLDExperimentConfig | None = None) -> Path:
    """The experiment of the module docstring with the settings `cfg` (default: the full experiment)."""
    cfg = cfg or APPLDExperimentConfig()
    cfg.check()
    quick, seed, workers = cfg.quick, cfg.seed, cfg.workers
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "config.json", run_record(cfg, {"seed": seed}))
    world = make_course(["open", "corridor"], seed=seed) if quick else load_course("appld", seed=seed)
    course_spec = "course:open+corridor" if quick else "course:appld"
    traits = HumanTraits()
    ep = EpisodeConfig(time_limit=200.0)
    demo, outcome = record_drive(world, SimulatedTeleoperator(world, traits, seed).command, seed, ep)
    if outcome != "success":
        raise RuntimeError(f"the simulated demonstrator did not finish the course ({outcome}); check the course")
    cma = dataclasses.replace(cfg.appld.cma, seed=seed, workers=1 if quick else (workers or 0))
    appld_cfg = dataclasses.replace(cfg.appld, cma=cma, seed=seed)
    space = bc_space_of(appld_cfg.bc_space)
    cma_iters = cma.maxiter
    # learned artefacts are reused when the experiment is run again with the same settings (delete them to
    # learn anew); the no-context set depends only on the demonstration and the CMA-ES budget
    policy_path, nc_path = out / "appld.pt", out / "no_context.json"
    info = ParameterLibraryPolicy.load(policy_path).meta if policy_path.exists() else None
    if info is not None and saved_settings(info.get("config")) == appld_cfg.settings():
        print(f"APPLD: reusing {policy_path}")
    else:
        if info is not None:
            print(f"APPLD: {policy_path} was learned with other settings; learning again")
        policy, info = learn_appld(demo, appld_cfg)
        policy.save(policy_path)
    nc = json.loads(nc_path.read_text()) if nc_path.exists() else None
    budget = appld_cfg.settings()["cma"]
    if nc is not None and nc.get("cma", budget) == budget and nc.get("space", LEGACY_BC_SPACE) == space.name:
        theta_all, loss_all = np.array(nc["theta"]), nc["loss"]
    else:
        t0 = time.perf_counter()
        theta_all, loss_all, _ = clone_parameters(demo, space, cma)
        write_json_atomic(nc_path, {"theta": theta_all.tolist(), "loss": loss_all, "cma": budget, "space": space.name,
                                    "seconds": time.perf_counter() - t0})
    protocol = get_protocol("physical-course")
    n_trials = cfg.trials or (2 if quick else protocol.trials)
    protocol = dataclasses.replace(protocol, seed=seed)
    specs = [fixed_spec("default"), fixed_spec("no-context", theta_all, space),
             file_spec("appld", "library", policy_path)]
    run = evaluate_or_set_aside(out / "eval", specs, protocol, worlds_spec=course_spec, trials=n_trials,
                                workers=workers)
    report = write_report(run, baseline="default", gallery=0 if quick else 2)
    # the demonstrator itself, same course, fresh drives
    demo_drives = []  # (segment, outcome) of every drive, for the region breakdown
    for k in range(n_trials):
        seg, oc = record_drive(world, SimulatedTeleoperator(world, traits, seed + 100 + k).command, seed + 100 + k,
                               ep)
        demo_drives.append((seg, oc))
    demo_times = [seg.meta["time"] if oc == "success" else protocol.time_limit for seg, oc in demo_drives]
    times = {"demonstrator": demo_times, **policy_times(load_run(run)[1])}
    regions = region_breakdown(world, specs, protocol, demo_drives, n_trials)
    table = {}
    for name, t in times.items():
        table[name] = {"mean": statistics.mean(t), "std": float(np.std(t, ddof=1)) if len(t) > 1 else 0.0,
                       "times": t}
    # the seed's comparisons: APPLD against each other method (Welch t-test on the trial times)
    tests = {other: dict(zip(("t", "p"), welch(times["appld"], times[other])))
             for other in ("default", "no-context", "demonstrator")}
    result = {"contexts": info["contexts"], "learning_seconds": info["seconds"], "bc_loss_no_context": loss_all,
              "table": table, "appld_vs": tests, "seconds_per_region": regions, "trials": n_trials,
              "cma_iters": cma_iters, "champ": dataclasses.asdict(appld_cfg.champ), "seed": seed,
              "report": str(report)}
    write_json_atomic(out / "appld_experiment.json", clean(result))
    print(f"APPLD: {len(info['contexts'])} contexts, learning took {info['seconds']['total']:.0f} s")
    for name, e in table.items():
        p = tests.get(name, {}).get("p")
        vs = "" if p is None else f"   APPLD vs {name}: p = {p:.3g}"
        print(f"  {name:14s} traversal time {e['mean']:6.1f} +- {e['std']:4.1f} s{vs}")
    kinds = [r["kind"] for r in world.meta["regions"]]
    print("  mean seconds per region over the successful trials (" + " | ".join(kinds) + "):")
    for name, secs in regions.items():
        n_ok = secs["outcomes"].count("success")
        row = " | ".join(f"{s:5.1f}" for s in secs["mean"]) if secs["mean"] is not None else "no successful trial"
        print(f"  {name:14s} {row}   ({n_ok}/{len(secs['outcomes'])} succeeded)")
    print(f"report: {report}")
    return report


def region_breakdown(world: World, specs: list[PolicySpec], protocol: Protocol,
                     demo_drives: list[tuple[Segment, str]], trials: int) -> dict[str, dict]:
    """Where each method spends its time: seconds per course region in every trial (the harness's own trial
    seeds, re-run with their logs) and in every demonstrator drive (`demo_drives`: segments and outcomes).

    Per method: `per_trial` (one list of region seconds per trial, adding up to the trial's duration),
    `outcomes`, and `mean` (per region, over the successful trials)."""
    drives: dict[str, list[tuple[list[float], str]]] = {
        "demonstrator": [(time_in_regions(world, seg.t, seg.pose[:, 0], seg.pose[:, 1]), oc)
                         for seg, oc in demo_drives]}
    for spec in specs:
        drives[spec.name] = []
        for k in range(trials):
            res = run_episode(world, build_policy(spec), trial_seed(protocol.seed, world.name, k),
                              episode_config(protocol))
            lg = res.log
            drives[spec.name].append((time_in_regions(world, lg["t"], lg["x"], lg["y"]), res.outcome))
    out = {}
    for name, runs in drives.items():
        ok = [secs for secs, oc in runs if oc == "success"]
        out[name] = {"per_trial": [secs for secs, _ in runs], "outcomes": [oc for _, oc in runs],
                     "mean": np.mean(ok, axis=0).tolist() if ok else None}
    return out
