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
from pathlib import Path

import numpy as np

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
from appl.meta import write_json_atomic
from appl.nav.params import bc_space as bc_space_of
from appl.policies.library import ParameterLibraryPolicy
from appl.policies.registry import PolicySpec, build_policy, file_spec, fixed_spec
from appl.world.courses import load_course, make_course, time_in_regions
from appl.world.world import World


def run_appld_experiment(out: Path, quick: bool = False, seed: int = 0, workers: int | None = None,
                         trials: int | None = None, cma_iters: int | None = None,
                         min_seg_len: int | None = None, bc_space: str | None = None) -> Path:
    """`min_seg_len`: CHAMP's shortest segment in segmentation samples (None = APPLDConfig's).
    `bc_space`: APPLDConfig.bc_space, the box behaviour cloning searches (None = its default, the authors').
    `cma_iters`: CMA-ES generations per context (None = bc.EXPERIMENT_CMA_ITERS)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cma_iters = EXPERIMENT_CMA_ITERS if cma_iters is None else cma_iters
    world = make_course(["open", "corridor"], seed=seed) if quick else load_course("appld", seed=seed)
    course_spec = "course:open+corridor" if quick else "course:appld"
    traits = HumanTraits()
    cfg = EpisodeConfig(time_limit=200.0)
    demo, outcome = record_drive(world, SimulatedTeleoperator(world, traits, seed).command, seed, cfg)
    if outcome != "success":
        raise RuntimeError(f"the simulated demonstrator did not finish the course ({outcome}); check the course")
    cma = CMAConfig(popsize=4, maxiter=2, workers=1, seed=seed) if quick else \
        CMAConfig(maxiter=cma_iters, workers=workers or 0, seed=seed)
    appld_cfg = APPLDConfig(cma=cma, classifier_epochs=30 if quick else 100, seed=seed)
    if bc_space is not None:
        appld_cfg.bc_space = bc_space
    space = bc_space_of(appld_cfg.bc_space)  # an unknown name fails here, before any learning
    if min_seg_len is not None:
        appld_cfg.champ = dataclasses.replace(appld_cfg.champ, min_seg_len=min_seg_len)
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
    n_trials = trials or (2 if quick else protocol.trials)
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
                               cfg)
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
