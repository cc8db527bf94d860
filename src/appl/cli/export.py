"""`appl export FILE --onnx`: a policy for a robot without appl's Python stack."""

from __future__ import annotations

import argparse

from appl.cli.common import CliError


def add(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a neural policy as ONNX (pre/post-processing included) + a JSON spec, "
                       "checked against the original on recorded observations")
    p.add_argument("policy", metavar="FILE", help="a neural policy file (e.g. src/appl/data/applr.pt)")
    p.add_argument("--onnx", nargs="?", const="", metavar="OUT", required=True,
                   help="write ONNX (default: FILE with .onnx); the spec goes next to it (.json)")
    p.add_argument("--check-world", default="gen:seed=0",
                   help="world of the recorded observations (default gen:seed=0)")
    p.add_argument("--check", type=int, default=200, help="observations to compare on (default 200)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from appl.ros.export import export_onnx

    if args.check < 1:
        raise CliError(f"--check must be at least 1 (got {args.check})")
    r = export_onnx(args.policy, args.onnx or None, args.check_world, args.check)
    print(f"{r['onnx']}: matches {args.policy} on {r['n']} recorded observations (max difference "
          f"{r['max_diff']:.2e} of a parameter's range, {r['ties']} rounding ties); spec: {r['spec']}")
    return 0
