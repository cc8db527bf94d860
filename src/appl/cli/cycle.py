"""`appl cycle`: the cycle of learning (seed Sec. 8, Alg. 4): APPLR1 deployed in the seed's Env. 1-4 (hand-built
courses), each deployment judged by a simulated user, an unsatisfied user's interaction (demonstration ->
APPLD, interventions -> APPLI, feedback -> APPLE) learned and deployed, every learned policy kept in Pi/, then
APPLR2: TD3 on pi_R with the human-taught policies exploring where they beat it. Rerun the same command to
resume after a kill; every stage's outputs stay in --out/stages/.

With --experiment the command runs `appl experiment cycle` (the seed's cycle table with the t-tests, APPLR2 vs
APPLR1 on BARN, the report with the lineage tree): the cycle goes to --out/cycle and the --set keys are those of
CycleExperimentConfig (cycle.appld.cma.maxiter=..., table_trials=5, barn_worlds=barn:all, barn_trials=4).
"""

from __future__ import annotations

import argparse

from appl.cli.common import add_barn_flag


def add(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("cycle", help="the cycle of learning (Alg. 4): deployments with simulated users, APPLR2",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="runs/cycle", help="the cycle folder (rerun to resume; default runs/cycle)")
    p.add_argument("--quick", action="store_true", help="single-region courses and tiny budgets (CI)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override the cycle config, e.g. --set appld.cma.maxiter=20 --set applr2.total_steps=2000 "
                        "--set train_worlds=barn:0-249/10@applr --set judge_trials=3")
    p.add_argument("--experiment", action="store_true",
                   help="run the cycle experiment (table, t-tests, BARN comparison, report) in --out")
    p.add_argument("--seed", type=int, default=0, help="seed of the courses, the simulated users and the learning")
    p.add_argument("--workers", type=int, default=None, help="evaluation processes (default: all cores)")
    add_barn_flag(p)
    p.set_defaults(func=run)


def cycle_config(quick: bool, seed: int, sets: list[str]):
    import dataclasses

    from appl.config import apply_overrides
    from appl.experiments.cycle import CycleConfig, quick_config

    cfg = quick_config(seed) if quick else dataclasses.replace(CycleConfig(), seed=seed)
    return apply_overrides(cfg, sets)


def experiment_config(quick: bool, seed: int, sets: list[str]):
    import dataclasses

    from appl.config import apply_overrides
    from appl.experiments.cycle import CycleExperimentConfig, quick_experiment_config

    cfg = quick_experiment_config(seed) if quick else CycleExperimentConfig(
        cycle=dataclasses.replace(CycleExperimentConfig().cycle, seed=seed))
    return apply_overrides(cfg, sets)


def run(args: argparse.Namespace) -> int:
    from appl.experiments.cycle import run_cycle, run_cycle_experiment
    from appl.policies.history import render_tree

    if args.experiment:
        cfg = experiment_config(args.quick, args.seed, args.set)
        run_cycle_experiment(args.out, cfg, barn_root=args.barn, workers=args.workers)
        return 0
    cfg = cycle_config(args.quick, args.seed, args.set)
    rec = run_cycle(args.out, cfg, barn_root=args.barn, workers=args.workers)
    print(render_tree(f"{args.out}/Pi"))
    for s in rec["stages"]:
        print(f"  {s['stage']:12s} {s['seconds']:8.1f} s")
    return 0
