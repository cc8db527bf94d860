"""`appl evaluate`, `appl report`, `appl compare`: the evaluation harness on the command line."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path

from appl.cli.common import BARN_HELP
from appl.eval.protocols import EvalError, get_protocol, list_protocols
from appl.eval.report import print_policy_table

POLICY_SYNTAX = """policy syntax (--policy, repeatable; names must be unique):
  default                        the Jackal defaults, named "default"
  NAME:P=V[,P=V...]              defaults with overrides:  fast:max_vel_x=1.5,max_vel_theta=2
  NAME=FILE[:P=V,...]            a parameter file (YAML/JSON, or a ROS YAML from 'appl params export')
  NAME=KIND:ARG                  a registered policy kind, e.g. fixed:params.yaml (learned kinds add theirs)
  FILE                           a parameter file, named after its stem"""


def _protocol_epilog() -> str:
    return ("protocols:\n" + list_protocols() + "\n\n" + POLICY_SYNTAX + "\n\n"
            "parallelism: --workers N local processes (default: all cores; 1 = in this process), or --ray for\n"
            "  a local Ray instance, --ray auto / --ray HOST:PORT for a running cluster\n"
            "  (pip install 'appl[distributed]')\n"
            "resume: rerunning the same command continues a killed run (finished trials are never redone);\n"
            "  --no-resume starts the --out folder over\n\n"
            "examples:\n"
            "  appl evaluate --protocol applr-paper --worlds barn:test --trials 4 --policy default \\\n"
            "      --policy fast:max_vel_x=1.5 --out runs/eval/fast\n"
            "  appl evaluate --protocol physical-course --policy default --policy tuned=params.yaml\n"
            "  appl report runs/eval/fast --baseline default\n"
            "  appl compare runs/eval/fast runs/eval/fast_v2")


def _guard(name: str, func: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        from appl.eval.runner import TaskError

        try:
            return func(args)
        except EvalError as exc:
            print(f"appl {name}: error: {exc}", file=sys.stderr)
            return 2
        except TaskError as exc:
            print(f"appl {name}: {exc}", file=sys.stderr)
            return 1

    return run


def cmd_evaluate(args: argparse.Namespace) -> int:
    from appl.cli.common import check_out_dir
    from appl.eval.report import write_report
    from appl.eval.runner import evaluate
    from appl.policies.registry import parse_policy_arg

    if args.out:
        check_out_dir(args.out)
    protocol = get_protocol(args.protocol)
    changes = {}
    if args.time_limit is not None:
        changes["time_limit"] = args.time_limit
    if args.seed is not None:
        changes["seed"] = args.seed
    if changes:
        protocol = dataclasses.replace(protocol, **changes)
    policies = [parse_policy_arg(p) for p in (args.policy or ["default"])]
    backend = "ray" if args.ray is not None else "local"
    address = None if args.ray in (None, "local") else args.ray
    out = Path(args.out) if args.out else check_out_dir(Path("runs") / "eval" / protocol.name)
    run = evaluate(policies, protocol, worlds_spec=args.worlds, trials=args.trials, workers=args.workers,
                   out_dir=out, backend=backend, ray_address=address, resume=not args.no_resume,
                   barn_root=args.barn, progress=not args.quiet)
    print(f"rows: {run / 'rows.csv'}")
    if not args.no_report:
        report = write_report(run, baseline=args.baseline, gallery=args.gallery, barn_root=args.barn)
        print(f"report: {report}")
    print_policy_table(run)
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from appl.eval.report import write_report

    path = write_report(args.run_dir, baseline=args.baseline, gallery=args.gallery, alpha=args.alpha,
                        barn_root=args.barn)
    print(f"report: {path}")
    print_policy_table(Path(args.run_dir))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from appl.eval.report import compare_runs

    compare_runs(args.run_a, args.run_b, alpha=args.alpha)
    return 0


def _int_at_least(lowest: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if v < lowest:
            raise argparse.ArgumentTypeError(f"expected a number >= {lowest}, got {v}")
        return v

    return parse


_positive_int = _int_at_least(1)
_non_negative_int = _int_at_least(0)


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {v}")
    return v


def add(subparsers: argparse._SubParsersAction) -> None:
    """Register `evaluate`, `report` and `compare` on an argparse sub-parser collection."""
    raw = argparse.RawDescriptionHelpFormatter
    e = subparsers.add_parser("evaluate", help="evaluate policies on worlds x trials in parallel; rows, stats, report",
                              formatter_class=raw, epilog=_protocol_epilog(),
                              description="Run every (policy, world, trial) of a protocol, append each finished "
                                          "trial to OUT/rows.csv, then write the report.")
    e.add_argument("--protocol", default="barn-challenge", metavar="NAME",
                   help="evaluation protocol (default barn-challenge; list below)")
    e.add_argument("--policy", action="append", metavar="SPEC",
                   help="a policy to evaluate (repeatable; default: 'default'); syntax below")
    e.add_argument("--worlds", metavar="SPEC", help="world spec instead of the protocol's (barn:test, gen:0-19, "
                   "course:appld ...); the protocol's start/goal is applied to barn:/gen: worlds")
    e.add_argument("--trials", type=_positive_int, metavar="N", help="trials per world and policy (default: the "
                   "protocol's)")
    e.add_argument("--time-limit", type=_positive_float, metavar="S", help="override the protocol's time limit (s)")
    e.add_argument("--seed", type=int, metavar="S", help="override the protocol's base seed (trial seeds derive "
                   "from it, the world and the trial)")
    e.add_argument("--workers", type=_positive_int, metavar="N", help="local worker processes (default: all cores) "
                   "or, with --ray, tasks in flight")
    e.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="run on Ray: alone for a local Ray instance, 'auto' or HOST:PORT for a running cluster")
    e.add_argument("--out", metavar="DIR", help="run folder (default runs/eval/PROTOCOL); rerun to resume")
    e.add_argument("--no-resume", action="store_true", help="start the --out folder over instead of resuming")
    e.add_argument("--baseline", metavar="NAME", help="baseline policy of the report (default: 'default' if "
                   "evaluated, else the first)")
    e.add_argument("--gallery", type=_non_negative_int, default=4, metavar="N",
                   help="pictures of the N worst worlds per policy in the report (default 4; 0 = none)")
    e.add_argument("--no-report", action="store_true", help="only run the trials (write the report later with "
                   "'appl report')")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.add_argument("--barn", metavar="DIR", help=BARN_HELP)
    e.set_defaults(func=_guard("evaluate", cmd_evaluate))

    r = subparsers.add_parser("report", help="statistics, tables and figures of an evaluation folder",
                              description="Write summary.json, report.md, per_world.csv and the figures of a run "
                                          "folder (works on a partial run too).")
    r.add_argument("run_dir", help="the evaluation folder (the --out of 'appl evaluate')")
    r.add_argument("--baseline", metavar="NAME", help="baseline policy (default: 'default' if evaluated, else first)")
    r.add_argument("--gallery", type=_non_negative_int, default=4, metavar="N",
                   help="re-run and draw the N worst worlds per policy (default 4; 0 = none)")
    r.add_argument("--alpha", type=float, default=0.05, help="significance level of the t-tests (default 0.05)")
    r.add_argument("--barn", metavar="DIR", help="BARN dataset folder for the gallery re-runs")
    r.set_defaults(func=_guard("report", cmd_report))

    c = subparsers.add_parser("compare", help="compare two evaluation folders on the same worlds",
                              description="Print each run's outcomes and, for policies in both, the change from "
                                          "A to B (paired over worlds).")
    c.add_argument("run_a", help="first evaluation folder (A)")
    c.add_argument("run_b", help="second evaluation folder (B)")
    c.add_argument("--alpha", type=float, default=0.05, help="significance level (default 0.05)")
    c.set_defaults(func=_guard("compare", cmd_compare))
