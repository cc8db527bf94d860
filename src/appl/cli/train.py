"""`appl train`."""

from __future__ import annotations

import argparse
from pathlib import Path

from appl.cli.common import CliError, add_barn_flag, check_out_dir
from appl.config import apply_overrides


def add(sub: argparse._SubParsersAction) -> None:
    t = sub.add_parser("train", help="learn a parameter policy (applr: TD3 in the meta-environment)")
    t.add_argument("method", choices=["applr"], help="the learner (applr: TD3, seed Sec. 3)")
    t.add_argument("--worlds", default=None, help="training worlds (default barn:train@applr; env.worlds)")
    t.add_argument("--steps", type=int, default=None, help="meta-steps to collect (default 50000; total_steps)")
    t.add_argument("--envs", type=int, default=None, help="parallel environments (default: all cores; n_envs)")
    t.add_argument("--period", type=float, default=None, help="seconds per parameter decision (seed: 2; env.period)")
    t.add_argument("--seed", type=int, default=None, help="seed of the networks, exploration and environments (0)")
    t.add_argument("--checkpoint-every", type=int, default=None, help="steps between checkpoints (5000)")
    t.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="change any field of APPLRConfig (repeatable), e.g. --set env.c_c=0.2 --set gamma=0.99")
    t.add_argument("--out", default="runs/applr", help="run folder; rerun to resume from its checkpoint")
    t.add_argument("--no-resume", action="store_true", help="start over even if --out has a checkpoint")
    t.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="run the environments as Ray actors: alone for a local Ray, 'auto' or HOST:PORT for a cluster")
    add_barn_flag(t)
    t.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from appl.learners.applr import APPLRConfig, train_applr

    if args.method != "applr":
        raise CliError(f"unknown method {args.method!r}; 'appl train' knows: applr")
    check_out_dir(args.out)
    flags = {"env.worlds": args.worlds, "total_steps": args.steps, "n_envs": args.envs, "env.period": args.period,
             "seed": args.seed, "checkpoint_every": args.checkpoint_every}
    cfg = apply_overrides(APPLRConfig(), [f"{k}={v}" for k, v in flags.items() if v is not None] + list(args.set))
    path = train_applr(cfg, Path(args.out), resume=not args.no_resume, barn_root=args.barn,
                       use_ray=args.ray is not None, ray_address=None if args.ray in (None, "local") else args.ray)
    print(f"wrote {path} (evaluate it with: appl evaluate --protocol applr-paper --policy default "
          f"--policy applr=neural:{path})")
    return 0
