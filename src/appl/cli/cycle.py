"""`appl cycle`: the cycle of learning (seed Sec. 8, Alg. 4)."""

from __future__ import annotations

import argparse


def add(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("cycle", help="the cycle of learning (Alg. 4)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    raise NotImplementedError
