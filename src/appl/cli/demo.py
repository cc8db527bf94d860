"""`appl demo`."""

from __future__ import annotations

import argparse
from pathlib import Path


def add(sub: argparse._SubParsersAction) -> None:
    d = sub.add_parser("demo", help="the main job: the Jackal defaults against learned parameters (APPLD's open-space "
                       "set, and the shipped APPLR policy when present) on generated worlds; report and pictures")
    d.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    d.add_argument("--worlds", type=int, default=6, help="number of generated worlds (default 6)")
    d.add_argument("--seed", type=int, default=0, help="seed of the worlds and trials")
    d.add_argument("--quick", action="store_true", help="fewer, shorter trials (for CI)")
    d.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    d.set_defaults(func=run)



def run(args: argparse.Namespace) -> int:
    from appl.cli.common import check_out_dir
    from appl.demo import run_demo

    check_out_dir(args.out)
    run_demo(out=Path(args.out), n_worlds=args.worlds, seed=args.seed, quick=args.quick, workers=args.workers)
    return 0
