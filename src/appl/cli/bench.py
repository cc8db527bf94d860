"""`appl bench`."""

from __future__ import annotations

import argparse

from appl.cli.common import add_barn_flag


def add(sub: argparse._SubParsersAction) -> None:
    b = sub.add_parser("bench", help="speed figures: real-time factor, us per planner query, vs ir-sim")
    b.add_argument("--quick", action="store_true", help="a short run (CI)")
    b.add_argument("--no-peer", action="store_true", help="skip the ir-sim comparison")
    add_barn_flag(b)
    b.set_defaults(func=run)



def run(args: argparse.Namespace) -> int:
    from appl.bench import run_bench

    run_bench(quick=args.quick, barn_root=args.barn, peer=not args.no_peer)
    return 0
