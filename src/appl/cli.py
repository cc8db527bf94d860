"""The `appl` command. Subcommands mirror the library:

  appl demo                     the main job: default planner vs another parameter set on generated worlds
  appl worlds list SPEC         list worlds (barn:test, gen:5, course:appld, a world file, a ROS map ...)
  appl worlds save SPEC OUT     write a world as an appl world file (YAML/JSON) or a ROS map (PGM + YAML)
  appl run WORLD                run one world, save its picture and its log
  appl params show|export       the parameter space Theta, or a parameter set as a ROS YAML
  appl bench [--quick]          speed figures of the simulator and the navigation stack
  appl evaluate|report|compare  evaluation harness: policies x worlds x trials, statistics, reports
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from appl.nav.params import APPL_SPACE, BC_SPACE_NAMES, SPACES, ParamError, ParamSpace, load_param_file
from appl.world.world import WorldError


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


def parse_params(space: ParamSpace, param_file: str | None, sets: list[str] | None) -> np.ndarray:
    """A parameter set from a file and/or name=value pairs (the rest: the space's defaults)."""
    theta = load_param_file(param_file, space) if param_file else space.default.copy()
    values = dict(zip(space.names, theta))
    for item in sets or []:
        if "=" not in item:
            raise CliError(f"--set expects name=value, got {item!r} (e.g. --set max_vel_x=1.5)")
        k, v = item.split("=", 1)
        if k not in values:
            raise CliError(f"unknown parameter {k!r}; known: {', '.join(space.names)}")
        try:
            values[k] = float(v)
        except ValueError:
            raise CliError(f"--set {k}: {v!r} is not a number") from None
    return space.validate(values, "raise")


def _space(name: str) -> ParamSpace:
    if name not in SPACES:
        raise CliError(f"unknown parameter space {name!r}; known: {', '.join(SPACES)}")
    return SPACES[name]


# ---------------------------------------------------------------------------------------------- commands
def cmd_worlds(args: argparse.Namespace) -> int:
    from appl.world.registry import resolve_worlds

    worlds = resolve_worlds(args.spec, barn_root=args.barn)
    if args.action == "list":
        for w in worlds:
            print(w.summary())
        print(f"{len(worlds)} world(s)")
        return 0
    if len(worlds) != 1:
        raise CliError(f"'worlds save' needs a spec naming one world; {args.spec!r} gives {len(worlds)}")
    out = Path(args.out)
    if out.suffix in (".yaml", ".yml") and args.ros_map:
        from appl.world.mapfile import save_ros_map

        save_ros_map(worlds[0], out)
    else:
        from appl.world.fileformat import save_world

        save_world(worlds[0], out)
    print(f"wrote {out}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from appl.episode.render import render_run
    from appl.episode.runner import EpisodeConfig, run_episode
    from appl.meta import run_record, write_json_atomic
    from appl.policies.base import FixedPolicy
    from appl.world.registry import resolve_worlds

    space = _space(args.space)
    worlds = resolve_worlds(args.world, barn_root=args.barn)
    if len(worlds) != 1:
        raise CliError(f"'run' needs one world; {args.world!r} gives {len(worlds)} (try e.g. barn:12)")
    world = worlds[0]
    if args.policy:
        from appl.eval.policyspec import build_policy, parse_policy_arg

        policy = build_policy(parse_policy_arg(args.policy, space))
        space = policy.space
        theta = space.default
    else:
        theta = parse_params(space, args.params, args.set)
        policy = FixedPolicy(theta, space)
    cfg = EpisodeConfig(time_limit=args.time_limit, goal_radius=args.goal_radius, policy_period=args.period)
    res = run_episode(world, policy, seed=args.seed, config=cfg)
    out = Path(args.out)
    name = world.name.replace(":", "_").replace("/", "_")
    png = render_run(out / f"{name}_seed{args.seed}.png", world, res, res.stack.global_, res.stack.plan,
                     res.stack.padded, space.names)
    import io

    from appl.meta import write_bytes_atomic

    buf = io.BytesIO()
    np.savez_compressed(buf, **res.log)
    write_bytes_atomic(out / f"{name}_seed{args.seed}_log.npz", buf.getvalue())
    # a parameter library: which context drove how much of the trial (0 = the default set)
    chosen = list(getattr(policy, "contexts", None) or [])
    shares = {str(c): round(chosen.count(c) / len(chosen), 4) for c in sorted(set(chosen))} if chosen else None
    write_json_atomic(out / f"{name}_seed{args.seed}.json",
                      {"result": res.summary(), "recoveries": res.recovery_log,
                       "params": space.as_dict(theta) if not args.policy else args.policy,
                       **({"context_shares": shares} if shares else {}),
                       **run_record(cfg, {"seed": args.seed})})
    s = res.summary()
    print(f"{world.name}: {s['outcome']} in {s['time']:.2f} s, path {s['path_length']:.2f} m, "
          f"{s['recoveries']} recoveries, wall {s['wall_time']:.2f} s")
    if shares:
        print("contexts (share of the parameter decisions; 0 = default): "
              + ", ".join(f"{c}: {100 * v:.0f}%" for c, v in shares.items()))
    print(f"picture: {png}")
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    space = _space(args.space)
    if args.action == "show":
        print(f"parameter space {space.name} ({space.dim} parameters)")
        for p in space.params:
            kind = "int" if p.integer else "float"
            print(f"  {p.name:18s} {kind:5s} [{p.low:g}, {p.high:g}]  default {p.default:g}")
        return 0
    theta = parse_params(space, args.params, args.set)
    text = space.to_ros_yaml(theta)
    if args.out:
        from appl.meta import write_text_atomic

        write_text_atomic(args.out, text)
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text)
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from appl.bench import run_bench

    run_bench(quick=args.quick, barn_root=args.barn, peer=not args.no_peer)
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from appl.learners.applr import APPLRConfig, train_applr

    if args.method != "applr":
        raise CliError(f"unknown method {args.method!r}; 'appl train' knows: applr")
    cfg = APPLRConfig(worlds=args.worlds, total_steps=args.steps, n_envs=args.envs, period=args.period,
                      seed=args.seed, checkpoint_every=args.checkpoint_every)
    path = train_applr(cfg, Path(args.out), resume=not args.no_resume, barn_root=args.barn,
                       use_ray=args.ray is not None, ray_address=None if args.ray in (None, "local") else args.ray)
    print(f"wrote {path} (evaluate it with: appl evaluate --protocol applr-paper --policy default "
          f"--policy applr=neural:{path})")
    return 0


def cmd_experiment(args: argparse.Namespace) -> int:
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


def cmd_record(args: argparse.Namespace) -> int:
    from appl.datasets.interaction import InteractionDataset
    from appl.world.registry import resolve_worlds

    worlds = resolve_worlds(args.world, barn_root=args.barn)
    if len(worlds) != 1:
        raise CliError(f"'record' needs one world; {args.world!r} gives {len(worlds)}")
    world = worlds[0]
    if args.driver == "keyboard":
        if not sys.stdin.isatty():
            raise CliError("the keyboard driver needs a terminal; use --driver teleop for a simulated person")
        from appl.humans.keyboard import drive_with_keys, terminal_keys

        print("keys: w/s faster/slower, a/d left/right, x straight, space stop, q finish")
        seg, outcome = drive_with_keys(world, terminal_keys(), args.kind, args.seed,
                                       status=lambda m: print(m, end="", flush=True))
        print()
    else:
        from appl.humans.record import record_drive
        from appl.humans.teleop import SimulatedTeleoperator

        seg, outcome = record_drive(world, SimulatedTeleoperator(world, seed=args.seed).command, args.seed,
                                    kind="demonstration")
    ds = InteractionDataset(args.out, laser={"beams": seg.scan.shape[1]}, create=True)
    i = ds.append(seg)
    print(f"{world.name}: {outcome} after {seg.meta.get('time', 0):.1f} s; segment {i} ({len(seg)} steps) "
          f"appended to {args.out}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from appl.demo import run_demo

    run_demo(out=Path(args.out), n_worlds=args.worlds, seed=args.seed, quick=args.quick, workers=args.workers)
    return 0


# ---------------------------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="appl", description="Adaptive Planner Parameter Learning on a fast 2D Jackal "
                                "simulator with a faithful ROS move_base / TrajectoryPlanner stack.",
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--barn", metavar="DIR", help="BARN dataset folder (default: $APPL_BARN_DIR or ../shared/barn)")

    d = sub.add_parser("demo", help="the main job: compare two parameter sets on generated worlds, write pictures")
    d.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    d.add_argument("--worlds", type=int, default=6, help="number of generated worlds (default 6)")
    d.add_argument("--seed", type=int, default=0, help="seed of the worlds and trials")
    d.add_argument("--quick", action="store_true", help="fewer, shorter trials (for CI)")
    d.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    d.set_defaults(func=cmd_demo)

    from appl.world.registry import list_world_sources

    w = sub.add_parser("worlds", help="list or save worlds", formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="world specs:\n" + list_world_sources())
    w.add_argument("action", choices=["list", "save"])
    w.add_argument("spec", help="world spec, e.g. barn:test, gen:5, course:appld, world.yaml")
    w.add_argument("out", nargs="?", help="output file for 'save' (.yaml/.json world file)")
    w.add_argument("--ros-map", action="store_true", help="save as a ROS map_server map (PGM + YAML)")
    common(w)
    w.set_defaults(func=cmd_worlds)

    r = sub.add_parser("run", help="run one world with a parameter set; save picture, log and summary")
    r.add_argument("world", help="one world, e.g. barn:12, gen:seed=3, course:appld, world.yaml")
    r.add_argument("--params", metavar="FILE", help="parameter file (YAML/JSON mapping, or a ROS YAML from appl)")
    r.add_argument("--set", action="append", metavar="NAME=VALUE", help="override one parameter (repeatable)")
    r.add_argument("--space", default=APPL_SPACE.name, help=f"parameter space (default {APPL_SPACE.name})")
    r.add_argument("--policy", metavar="SPEC", help="a parameter policy instead of a fixed set, e.g. "
                   "applr=neural:policy.pt or appld=library:appld.pt (see 'appl evaluate --help')")
    r.add_argument("--period", type=float, default=1.0, help="seconds between parameter decisions (default 1)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--time-limit", type=float, default=100.0, help="seconds (default 100, BARN Challenge)")
    r.add_argument("--goal-radius", type=float, default=1.0, help="success radius in metres (default 1.0)")
    r.add_argument("--out", default="runs/run", help="output folder (default runs/run)")
    common(r)
    r.set_defaults(func=cmd_run)

    pa = sub.add_parser("params", help="show the parameter space, or export a parameter set as ROS YAML")
    pa.add_argument("action", choices=["show", "export"])
    pa.add_argument("--params", metavar="FILE")
    pa.add_argument("--set", action="append", metavar="NAME=VALUE")
    pa.add_argument("--space", default=APPL_SPACE.name)
    pa.add_argument("--out", metavar="FILE", help="write the YAML here instead of printing it")
    pa.set_defaults(func=cmd_params)

    b = sub.add_parser("bench", help="speed figures: real-time factor, us per planner query, vs ir-sim")
    b.add_argument("--quick", action="store_true", help="a short run (CI)")
    b.add_argument("--no-peer", action="store_true", help="skip the ir-sim comparison")
    common(b)
    b.set_defaults(func=cmd_bench)

    t = sub.add_parser("train", help="learn a parameter policy (applr: TD3 in the meta-environment)")
    t.add_argument("method", choices=["applr"])
    t.add_argument("--worlds", default="barn:train@applr", help="training worlds (default barn:train@applr)")
    t.add_argument("--steps", type=int, default=50_000, help="meta-steps to collect (default 50000)")
    t.add_argument("--envs", type=int, default=0, help="parallel environments (default: all cores)")
    t.add_argument("--period", type=float, default=2.0, help="seconds per parameter decision (seed: 2)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--checkpoint-every", type=int, default=5000, help="steps between checkpoints")
    t.add_argument("--out", default="runs/applr", help="run folder; rerun to resume from its checkpoint")
    t.add_argument("--no-resume", action="store_true", help="start over even if --out has a checkpoint")
    t.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="run the environments as Ray actors: alone for a local Ray, 'auto' or HOST:PORT for a cluster")
    common(t)
    t.set_defaults(func=cmd_train)

    rc = sub.add_parser("record", help="drive a world yourself (keyboard) or with a simulated person; record it")
    rc.add_argument("world", help="one world, e.g. course:appld, barn:12")
    rc.add_argument("--driver", choices=["keyboard", "teleop"], default="keyboard")
    rc.add_argument("--kind", choices=["demonstration", "intervention"], default="demonstration")
    rc.add_argument("--seed", type=int, default=0)
    rc.add_argument("--out", default="runs/demo.appldata", help="dataset folder (appended to; created if new)")
    common(rc)
    rc.set_defaults(func=cmd_record)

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
    common(x)
    x.set_defaults(func=cmd_experiment)

    from appl.eval.cli_eval import add_eval_commands

    add_eval_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    from appl.eval.protocols import EvalError
    from appl.eval.runner import TaskError

    try:
        return int(args.func(args) or 0)
    except (CliError, WorldError, ParamError, EvalError) as exc:
        print(f"appl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except TaskError as exc:  # a trial failed in a worker: the message names it (traceback in the worker)
        print(f"appl {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
