"""`appl run`."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from appl.cli.common import CliError, add_barn_flag, check_out_dir, parse_params, space_named
from appl.nav.params import APPL_SPACE


def add(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("run", help="run one world with a parameter set; save picture, log and summary")
    r.add_argument("world", help="one world, e.g. barn:12, gen:seed=3, course:appld, world.yaml")
    r.add_argument("--params", metavar="FILE", help="parameter file (YAML/JSON mapping, or a ROS YAML from appl)")
    r.add_argument("--set", action="append", metavar="NAME=VALUE", help="override one parameter (repeatable)")
    r.add_argument("--space", default=APPL_SPACE.name, help=f"parameter space (default {APPL_SPACE.name}; "
                   "see 'appl params show --space NAME')")
    r.add_argument("--policy", metavar="SPEC", help="a parameter policy instead of a fixed set, e.g. "
                   "applr=neural:policy.pt or appld=library:appld.pt (see 'appl evaluate --help')")
    r.add_argument("--period", type=float, default=1.0, help="seconds between parameter decisions (default 1)")
    r.add_argument("--seed", type=int, default=0, help="seed of the trial: laser and motion noise (default 0)")
    r.add_argument("--time-limit", type=float, default=100.0, help="seconds (default 100, BARN Challenge)")
    r.add_argument("--goal-radius", type=float, default=1.0, help="success radius in metres (default 1.0)")
    r.add_argument("--out", default="runs/run", help="output folder (default runs/run)")
    add_barn_flag(r)
    r.set_defaults(func=run)



def run(args: argparse.Namespace) -> int:
    from appl.episode.render import render_run
    from appl.episode.runner import EpisodeConfig, run_episode
    from appl.meta import run_record, write_json_atomic
    from appl.policies.base import FixedPolicy
    from appl.world.registry import resolve_worlds

    check_out_dir(args.out)  # before the trial, so a bad --out loses nothing
    space = space_named(args.space)
    worlds = resolve_worlds(args.world, barn_root=args.barn)
    if len(worlds) != 1:
        from appl.world.registry import world_spec

        raise CliError(f"'run' needs one world; {args.world!r} gives {len(worlds)}: name one, e.g. "
                       f"{world_spec(worlds[0])}")
    world = worlds[0]
    if args.policy:
        from appl.policies.registry import build_policy, parse_policy_arg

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
    if args.policy:
        label = args.policy.partition("=")[0]
    else:  # the defaults, or what changed them
        label = ", ".join(([Path(args.params).name] if args.params else []) + (args.set or [])) or "default"
    png = render_run(out / f"{name}_seed{args.seed}.png", world, res, res.stack.global_, res.stack.plan,
                     res.stack.padded, space.names, policy=label)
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
