"""`appl experiment applr|appld|appli`: the papers' experiments, each with its own flags and `--set`.

Each experiment takes one nested config (experiments.<name>.<Name>ExperimentConfig): `--quick` picks its CI
preset, the flags below are shorthands for its most used fields, and `--set section.field=value` changes any
field (e.g. `--set appli.epsilon_u=0.9 --set rules.lookback=3`). Everything is checked before any work.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from appl.cli.common import CliError, add_barn_flag
from appl.config import apply_overrides
from appl.nav.params import BC_SPACE_NAMES


def _common(x: argparse.ArgumentParser, name: str) -> None:
    x.add_argument("--quick", action="store_true", help="the CI preset: tiny budgets, minutes on 2 cores")
    x.add_argument("--seed", type=int, default=None, help="seed of the whole experiment (default 0)")
    x.add_argument("--trials", type=int, default=None, metavar="N", help="trials per world and method")
    x.add_argument("--workers", type=int, default=None, metavar="N", help="worker processes (default: all cores)")
    x.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="change any field of the experiment's config (repeatable), e.g. --set trials=10")
    x.add_argument("--out", default=f"runs/experiment-{name}", help=f"output folder (default runs/experiment-{name})")
    add_barn_flag(x)


def _bc_flags(x: argparse.ArgumentParser) -> None:
    x.add_argument("--cma-iters", type=int, default=None, metavar="N",
                   help="CMA-ES generations per context (default 40; popsize 12; the authors: up to 800)")
    x.add_argument("--bc-space", choices=BC_SPACE_NAMES, default=None,
                   help="the parameter box behaviour cloning searches (default appld8-vt4, the authors' bounds with "
                        "vtheta_samples >= 4; appld8 = the authors' bounds exactly; appl8 = APPLR's ranges)")


def add(sub: argparse._SubParsersAction) -> None:
    x = sub.add_parser("experiment", help="reproduce a paper experiment (applr: Sec. 7, appld: 4.2, appli: 5)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    names = x.add_subparsers(dest="name", metavar="NAME", required=True)
    r = names.add_parser("applr", help="APPLR (seed Sec. 7): TD3 training, then BARN train/test tables")
    _common(r, "applr")
    r.add_argument("--policy", metavar="FILE", help="evaluate this policy file instead of training one")
    r.add_argument("--steps", type=int, default=None, metavar="N", help="training steps (default 40000)")
    r.add_argument("--worlds", default=None, metavar="SPEC", help="evaluation worlds (default barn:all)")
    d = names.add_parser("appld", help="APPLD (seed Sec. 4.2): demonstration -> CHAMP -> BC -> classifier")
    _common(d, "appld")
    _bc_flags(d)
    d.add_argument("--min-seg-len", type=int, default=None, metavar="N",
                   help="CHAMP's shortest segment, in segmentation samples of 0.5 s (default 4)")
    i = names.add_parser("appli", help="APPLI (seed Sec. 5.2): interventions, two courses, the 7-variant BARN table")
    _common(i, "appli")
    _bc_flags(i)
    i.add_argument("--confident-share", type=float, default=None, metavar="F",
                   help="train the classifier on until F of each context's scans are confident (default 0.9; "
                        "0 = the authors' fixed 500 epochs)")
    i.add_argument("--reset-from", choices=("onset", "trigger"), default=None,
                   help="the simulated intervener resets the robot to before the problem began (onset, default) or "
                        "3 s before it intervened (trigger)")
    i.add_argument("--barn-worlds", default=None, metavar="SPEC", help="BARN worlds of the 7-variant study "
                   "(default barn:all, as the seed)")
    i.add_argument("--barn-trials", type=int, default=None, metavar="N",
                   help="trials per BARN world (default 12, as the seed)")
    i.add_argument("--no-barn", action="store_true", help="skip the BARN study")
    e = names.add_parser("apple", help="APPLE (seed Sec. 6): evaluative feedback, training and unseen courses")
    _common(e, "apple")
    c = names.add_parser("cycle", help="the cycle of learning (seed Sec. 8): the Env 1-4 table and APPLR2 on BARN")
    _common(c, "cycle")
    for p in (r, d, i, e, c):
        p.set_defaults(func=run)


def _shorthands(args: argparse.Namespace) -> list[str]:
    """The flags as `--set` items, in the experiment's config."""
    items = []
    if args.seed is not None:
        items.append(f"seed={args.seed}" if args.name != "applr" else f"applr.seed={args.seed}")
    for flag, key in (("trials", "trials"), ("workers", "workers")):
        if getattr(args, flag) is not None:
            items.append(f"{key}={getattr(args, flag)}")
    if args.name == "applr":
        if args.policy is not None:
            items.append(f"policy={args.policy}")
        if args.steps is not None:
            items.append(f"applr.total_steps={args.steps}")
        if args.worlds is not None:
            items.append(f"worlds={args.worlds}")
        return items
    if args.name in ("apple", "cycle"):
        return items
    sec = args.name
    if args.cma_iters is not None:
        if args.cma_iters < 1:
            raise CliError(f"--cma-iters {args.cma_iters}: give at least 1 CMA-ES generation per context (default 40)")
        items.append(f"{sec}.cma.maxiter={args.cma_iters}")
    if args.bc_space is not None:
        items.append(f"{sec}.bc_space={args.bc_space}")
    if args.name == "appld":
        if args.min_seg_len is not None:
            items.append(f"appld.champ.min_seg_len={args.min_seg_len}")
        return items
    if args.confident_share is not None:
        items.append(f"appli.confident_share={args.confident_share}")
    if args.reset_from == "trigger":  # the other rule: 3 s before the trigger
        items += ["rules.reset_from=trigger", "rules.lookback=3"]
    if args.barn_worlds is not None:
        items.append(f"barn_worlds={args.barn_worlds}")
    if args.barn_trials is not None:
        items.append(f"barn_trials={args.barn_trials}")
    if args.no_barn:
        items.append("barn=false")
    return items


def run(args: argparse.Namespace) -> int:
    if args.name in ("apple", "cycle"):
        return _run_people(args)
    if args.name == "applr":
        from appl.experiments.applr import APPLRExperimentConfig as Config
        from appl.experiments.applr import run_applr_experiment as experiment
    elif args.name == "appld":
        from appl.experiments.appld import APPLDExperimentConfig as Config
        from appl.experiments.appld import run_appld_experiment as experiment
    else:
        from appl.experiments.appli import APPLIExperimentConfig as Config
        from appl.experiments.appli import run_appli_experiment as experiment
    cfg = apply_overrides(Config.preset(args.quick), _shorthands(args) + list(args.set))
    if args.name == "appli" and args.confident_share is not None:
        try:
            cfg.appli.check()
        except ValueError as exc:
            raise CliError(f"--confident-share: {exc}") from None
    kwargs = {} if args.name == "appld" else {"barn_root": args.barn}
    experiment(Path(args.out), cfg, **kwargs)
    return 0





def _run_people(args: argparse.Namespace) -> int:
    """`appl experiment apple` and `appl experiment cycle`."""
    if args.name == "cycle":
        from appl.cli.cycle import experiment_config
        from appl.experiments.cycle import run_cycle_experiment

        sets = [f"table_trials={args.trials}"] if args.trials is not None else []
        cfg = experiment_config(args.quick, args.seed or 0, sets + list(args.set))
        run_cycle_experiment(Path(args.out), cfg, barn_root=args.barn, workers=args.workers)
        return 0
    from appl.experiments.apple import APPLEExperimentConfig, print_result, run_apple_experiment

    cfg = apply_overrides(APPLEExperimentConfig(quick=args.quick), _shorthands(args) + list(args.set))
    try:
        cfg.check()
    except ValueError as exc:
        raise CliError(f"experiment apple: {exc}") from None
    print_result(run_apple_experiment(Path(args.out), cfg))
    return 0
