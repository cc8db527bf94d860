"""`appl experiment`."""

from __future__ import annotations

import argparse
from pathlib import Path

from appl.cli.common import CliError, add_barn_flag
from appl.nav.params import BC_SPACE_NAMES


def add(sub: argparse._SubParsersAction) -> None:
    x = sub.add_parser("experiment", help="reproduce a paper experiment (applr: Sec. 7, appld: 4.2, appli: 5)")
    x.add_argument("name", choices=["applr", "appld", "appli"])
    x.add_argument("--policy", metavar="FILE", help="evaluate this policy file instead of training one")
    x.add_argument("--trials", type=int, default=40, help="trials per world (seed: 40)")
    x.add_argument("--steps", type=int, default=40_000, help="training steps when no --policy is given")
    x.add_argument("--workers", type=int, default=None)
    x.add_argument("--quick", action="store_true", help="tiny training and evaluation (CI)")
    x.add_argument("--barn-worlds", default=None, metavar="SPEC",
                   help="appli: BARN worlds of the 7-variant study (default barn:all, as the seed)")
    x.add_argument("--barn-trials", type=int, default=None, metavar="N",
                   help="appli: trials per BARN world (default 12, as the seed)")
    x.add_argument("--cma-iters", type=int, default=None, metavar="N",
                   help="appld/appli: CMA-ES generations per context (default 40, bc.EXPERIMENT_CMA_ITERS; "
                        "popsize 12; the authors: up to 800)")
    x.add_argument("--bc-space", choices=BC_SPACE_NAMES, default=None,
                   help="appld/appli: the parameter box behaviour cloning searches (default appld8, the authors' "
                        "BC bounds; appl8 = APPLR's ranges, our runs before 2026-12-16; appld8-vt4 = the "
                        "authors' bounds with vtheta_samples >= 4, see nav/params.py)")
    x.add_argument("--min-seg-len", type=int, default=None, metavar="N",
                   help="appld: CHAMP's shortest segment, in segmentation samples of 0.5 s (default 4)")
    x.add_argument("--confident-share", type=float, default=None, metavar="F",
                   help="appli: train the classifier on until F of each context's scans are confident (default "
                        "0.9; 0 = the authors' fixed 500 epochs)")
    x.add_argument("--reset-from", choices=("onset", "trigger"), default="onset",
                   help="appli: the simulated intervener resets the robot to before the problem began (onset, "
                        "default) or 3 s before it intervened (trigger, the earlier rule)")
    x.add_argument("--no-barn", action="store_true", help="appli: skip the BARN study")
    x.add_argument("--out", default=None, help="output folder (default runs/experiment-NAME)")
    add_barn_flag(x)
    x.set_defaults(func=run)



def run(args: argparse.Namespace) -> int:
    args.out = args.out or f"runs/experiment-{args.name}"
    if args.cma_iters is not None and args.cma_iters < 1:
        raise CliError(f"--cma-iters {args.cma_iters}: give at least 1 CMA-ES generation per context (default 40)")
    if args.name == "appli":
        from appl.experiments.appli import run_appli_experiment
        from appl.learners.appli import APPLIConfig

        if args.confident_share is not None:
            try:
                APPLIConfig(confident_share=args.confident_share).check()
            except ValueError as exc:
                raise CliError(f"--confident-share: {exc}") from None

        run_appli_experiment(Path(args.out), quick=args.quick, workers=args.workers,
                             trials=args.trials if args.trials != 40 else None, barn=not args.no_barn,
                             barn_worlds=args.barn_worlds, barn_trials=args.barn_trials, barn_root=args.barn,
                             cma_iters=args.cma_iters, confident_share=args.confident_share,
                             reset_from=args.reset_from, bc_space=args.bc_space)
        return 0
    if args.name == "appld":
        from appl.experiments.appld import run_appld_experiment

        run_appld_experiment(Path(args.out), quick=args.quick, workers=args.workers,
                             trials=args.trials if args.trials != 40 else None, cma_iters=args.cma_iters,
                             min_seg_len=args.min_seg_len, bc_space=args.bc_space)
        return 0
    from appl.experiments.applr import run_applr_experiment

    run_applr_experiment(Path(args.out), policy=args.policy, trials=args.trials, steps=args.steps, quick=args.quick,
                         workers=args.workers, barn_root=args.barn)
    return 0
