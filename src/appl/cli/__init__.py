"""The `appl` command. Subcommands mirror the library, one module each:

  appl demo                     the main job: default planner vs learned parameters on generated worlds
  appl worlds list|save SPEC    list worlds (barn:test, gen:0-4, course:appld, a world file, a ROS map ...) or save one
  appl run WORLD                run one world, save its picture and its log
  appl params show|export       the parameter space Theta, or a parameter set as a ROS YAML
  appl bench [--quick]          speed figures of the simulator and the navigation stack
  appl evaluate|report|compare  evaluation harness: policies x worlds x trials, statistics, reports
  appl train applr              TD3 in the meta-environment
  appl record WORLD             drive a world (keyboard or a simulated person) and record it
  appl learn METHOD --data DIR  learn a policy (appld, appli, apple) from recorded interaction data
  appl policies list|show DIR   the set of policies Pi as a tree of lineage
  appl cycle                    the cycle of learning (Alg. 4): deployments, human interaction, APPLR2
  appl experiment NAME          the papers' experiments
  appl ui [WORLD]               the browser interface: watch, drive, take over, feedback, learn, deploy
  appl ros run|sim|replay       a policy on a ROS robot, the simulator behind ROS, a bag replayed offline
  appl import-bag BAG           a robot's bag as an interaction-dataset segment
  appl export FILE --onnx       a neural policy as ONNX for robots without appl
"""

from __future__ import annotations

import argparse
import importlib
import sys

from appl.cli.common import CliError

__all__ = ["CliError", "build_parser", "main"]

#: the command modules, in the order of `appl --help`; each has add(subparsers) and sets func=run
COMMANDS = ("demo", "worlds", "run", "params", "bench", "evaluate", "train", "record", "learn", "policies", "cycle",
            "experiment", "ui", "ros", "import_bag", "export")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="appl", description="Adaptive Planner Parameter Learning on a fast 2D Jackal "
                                "simulator with a faithful ROS move_base / TrajectoryPlanner stack.",
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"appl.cli.{name}").add(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    import warnings

    from appl.errors import ApplError
    from appl.eval.runner import TaskError

    def one_line(message, category, filename, lineno, file=None, line=None) -> None:
        print(f"appl {args.command}: warning: {message}", file=sys.stderr)

    try:
        with warnings.catch_warnings():
            warnings.showwarning = one_line
            code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return code
    except ApplError as exc:
        print(f"appl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except TaskError as exc:  # a trial failed in a worker: the message names it (traceback in the worker)
        print(f"appl {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`appl worlds list ... | head`): stop quietly, like a Unix tool
        _silence_stdout()
        return 141
    except OSError as exc:  # a file the command could not read or write: one line, no traceback
        where = f" {exc.filename}" if exc.filename else ""
        print(f"appl {args.command}: error:{where}: {exc.strerror or exc}", file=sys.stderr)
        return 1


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush does not fail again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
