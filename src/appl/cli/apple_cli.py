"""The APPLE subcommands' arguments, for `appl learn apple` and `appl experiment apple` to mount:

    from appl.cli import apple_cli
    apple_cli.add_learn_args(parser_of_learn_apple);       parser.set_defaults(func=apple_cli.run_learn)
    apple_cli.add_experiment_args(parser_of_experiment_apple); ... func=apple_cli.run_experiment

Until they are mounted: `python -m appl.cli.apple_cli learn --data DIR --library FILE --out FILE [--continuous]`
and `python -m appl.cli.apple_cli experiment [--quick] [--out DIR]`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from appl.cli.common import CliError


def add_learn_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, metavar="DIR", help="a feedback dataset (NAME.appldata)")
    p.add_argument("--library", metavar="FILE", default=None,
                   help="a policy file holding the parameter library the feedback was collected with (APPLD, "
                        "APPLI or APPLE); default: the named sets the data records")
    p.add_argument("--out", required=True, metavar="FILE", help="the APPLE policy file to write")
    p.add_argument("--continuous", action="store_true", help="learn the continuous policy (seed Eq. 9)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                   help="an APPLEConfig field, e.g. --set epochs=100 --set credit_earliest=3")


def run_learn(args: argparse.Namespace) -> int:
    from appl.config import apply_overrides
    from appl.learners.apple import APPLEConfig, learn_apple_from_dataset

    cfg = apply_overrides(APPLEConfig(), args.set)
    if not Path(args.data).is_dir():
        raise CliError(f"--data {args.data}: no such folder; give a feedback dataset folder")
    learn_apple_from_dataset(args.data, args.out, args.library, args.continuous, cfg)
    return 0


def add_experiment_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="tiny courses and budgets (CI)")
    p.add_argument("--out", default=None, help="output folder (default runs/experiment-apple)")
    p.add_argument("--seed", type=int, default=0, help="seed of the learning and of the evaluation trials")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--trials", type=int, default=5, help="trials per course (seed: 5)")
    p.add_argument("--runs", type=int, default=None, help="collection runs per APPLE variant (default 12)")
    p.add_argument("--budget", type=float, default=None, metavar="S",
                   help="wall-clock learning budget per variant, collection included (default 900 s)")
    p.add_argument("--appli", metavar="FILE", default=None, help="an APPLI policy file instead of learning one")
    p.add_argument("--library", default=None,
                   help="APPLE's library: appli (default: APPLI's), named (the authors' sets) or a policy file")
    p.add_argument("--cma-iters", type=int, default=None, metavar="N", help="CMA-ES generations per APPLI context")
    p.add_argument("--no-continuous", action="store_true", help="skip APPLE (cont.)")
    p.add_argument("--barn-study", action="store_true", help="also all four on BARN (applr-paper protocol)")
    p.add_argument("--barn-worlds", default=None, metavar="SPEC")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                   help="an APPLEExperimentConfig field, e.g. --set apple.epochs=100 --set evaluator.min_gap=3")


def run_experiment(args: argparse.Namespace) -> int:
    from appl.config import apply_overrides
    from appl.experiments.apple import APPLEExperimentConfig, run_apple_experiment

    cfg = apply_overrides(APPLEExperimentConfig(), args.set)
    changes = {"quick": args.quick, "seed": args.seed, "workers": args.workers, "trials": args.trials,
               "appli": args.appli, "cma_iters": args.cma_iters, "continuous": not args.no_continuous,
               "barn": args.barn_study, "barn_worlds": args.barn_worlds}
    if args.runs is not None:
        changes["runs"] = args.runs
    if args.budget is not None:
        changes["budget_seconds"] = args.budget
    if args.library is not None:
        changes["library"] = args.library
    import dataclasses

    cfg = dataclasses.replace(cfg, **changes)
    try:
        cfg.check()
    except ValueError as exc:
        raise CliError(str(exc)) from None
    run_apple_experiment(Path(args.out or "runs/experiment-apple"), cfg)
    return 0


def run_from_experiment_args(args: argparse.Namespace) -> int:
    """`appl experiment apple` from the shared arguments of src/appl/cli/experiment.py (--quick, --workers,
    --trials (its default 40 means the seed's 5 here), --cma-iters, --barn-worlds (turns the BARN study on),
    --out)."""
    from appl.experiments.apple import APPLEExperimentConfig, run_apple_experiment

    trials = getattr(args, "trials", None)
    cfg = APPLEExperimentConfig(quick=bool(args.quick), workers=getattr(args, "workers", None) or 2,
                                trials=5 if trials in (None, 40) else int(trials),
                                cma_iters=getattr(args, "cma_iters", None),
                                barn=getattr(args, "barn_worlds", None) is not None,
                                barn_worlds=getattr(args, "barn_worlds", None))
    try:
        cfg.check()
    except ValueError as exc:
        raise CliError(str(exc)) from None
    run_apple_experiment(Path(getattr(args, "out", None) or "runs/experiment-apple"), cfg)
    return 0


def main(argv: list[str] | None = None) -> int:
    from appl.errors import ApplError

    p = argparse.ArgumentParser(prog="python -m appl.cli.apple_cli")
    sub = p.add_subparsers(dest="command", required=True)
    add_learn_args(sub.add_parser("learn", help="appl learn apple"))
    add_experiment_args(sub.add_parser("experiment", help="appl experiment apple"))
    args = p.parse_args(argv)
    try:
        return run_learn(args) if args.command == "learn" else run_experiment(args)
    except ApplError as exc:
        print(f"appl {args.command} apple: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
