"""`appl params`."""

from __future__ import annotations

import argparse
import sys

from appl.cli.common import check_out_file, parse_params, space_named
from appl.nav.params import APPL_SPACE


def add(sub: argparse._SubParsersAction) -> None:
    pa = sub.add_parser("params", help="show the parameter space, or export a parameter set as ROS YAML")
    pa.add_argument("action", choices=["show", "export"])
    pa.add_argument("--params", metavar="FILE")
    pa.add_argument("--set", action="append", metavar="NAME=VALUE")
    pa.add_argument("--space", default=APPL_SPACE.name)
    pa.add_argument("--out", metavar="FILE", help="write the YAML here instead of printing it")
    pa.set_defaults(func=run)



def run(args: argparse.Namespace) -> int:
    space = space_named(args.space)
    if args.action == "show":
        print(f"parameter space {space.name} ({space.dim} parameters)")
        for p in space.params:
            kind = "int" if p.integer else "float"
            print(f"  {p.name:18s} {kind:5s} [{p.low:g}, {p.high:g}]  default {p.default:g}")
        return 0
    if args.out:
        check_out_file(args.out)
    theta = parse_params(space, args.params, args.set)
    text = space.to_ros_yaml(theta)
    if args.out:
        from appl.meta import write_text_atomic

        write_text_atomic(args.out, text)
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text)
    return 0
