"""`appl bench`."""

from __future__ import annotations

import argparse
import sys

from appl.cli.common import add_barn_flag


def add(sub: argparse._SubParsersAction) -> None:
    b = sub.add_parser("bench", help="speed figures: real-time factor, us per planner query, vs ir-sim")
    b.add_argument("--quick", action="store_true", help="a short run (CI)")
    b.add_argument("--no-peer", action="store_true", help="skip the ir-sim comparison")
    b.add_argument("--min-rtf", type=float, default=None, metavar="X",
                   help="exit with status 1 when the median real-time factor at the Jackal defaults is below X "
                        "(the accepted figure of the faithful default is about 29x per core; 25 guards it)")
    add_barn_flag(b)
    b.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from appl.bench import run_bench

    out = run_bench(quick=args.quick, barn_root=args.barn, peer=not args.no_peer)
    rtf = out["defaults"]["rtf"]
    if args.min_rtf is not None and rtf < args.min_rtf:
        print(f"appl bench: real-time factor {rtf:.1f}x is below --min-rtf {args.min_rtf:g}x", file=sys.stderr)
        return 1
    return 0
