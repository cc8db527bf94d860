"""`appl record`."""

from __future__ import annotations

import argparse
import sys

from appl.cli.common import CliError, add_barn_flag, check_out_dir


def add(sub: argparse._SubParsersAction) -> None:
    rc = sub.add_parser("record", help="drive a world yourself (keyboard) or with a simulated person; record it")
    rc.add_argument("world", help="one world, e.g. course:appld, barn:12")
    rc.add_argument("--driver", choices=["keyboard", "teleop"], default="keyboard",
                    help="keyboard: you drive in this terminal; teleop: a simulated person drives (default keyboard)")
    rc.add_argument("--kind", choices=["demonstration", "intervention"], default="demonstration",
                    help="what the segment is recorded as (an intervention is Type A; default demonstration)")
    rc.add_argument("--seed", type=int, default=0, help="seed of the simulation (motion noise) and the simulated "
                    "person (default 0)")
    rc.add_argument("--out", default="runs/demo.appldata", help="dataset folder (appended to; created if new)")
    add_barn_flag(rc)
    rc.set_defaults(func=run)



def run(args: argparse.Namespace) -> int:
    from appl.datasets.interaction import InteractionDataset
    from appl.world.registry import resolve_worlds

    check_out_dir(args.out)
    worlds = resolve_worlds(args.world, barn_root=args.barn)
    if len(worlds) != 1:
        from appl.world.registry import world_spec

        raise CliError(f"'record' needs one world; {args.world!r} gives {len(worlds)}: name one, e.g. "
                       f"{world_spec(worlds[0])}")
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

        meta = {"driver": "teleop", **({"type": "A"} if args.kind == "intervention" else {})}
        seg, outcome = record_drive(world, SimulatedTeleoperator(world, seed=args.seed).command, args.seed,
                                    kind=args.kind, meta=meta)
    ds = InteractionDataset(args.out, laser={"beams": seg.scan.shape[1]}, create=True)
    i = ds.append(seg)
    print(f"{world.name}: {outcome} after {seg.meta.get('time', 0):.1f} s; segment {i} ({len(seg)} steps) "
          f"appended to {args.out}")
    return 0
