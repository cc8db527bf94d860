"""`appl worlds`."""

from __future__ import annotations

import argparse
from pathlib import Path

from appl.cli.common import CliError, add_barn_flag, check_out_file


def add(sub: argparse._SubParsersAction) -> None:
    from appl.world.registry import list_world_sources

    w = sub.add_parser("worlds", help="list or save worlds", formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="world specs:\n" + list_world_sources())
    w.add_argument("action", choices=["list", "save"], help="list: one line per world; save: write one world "
                   "to a file")
    w.add_argument("spec", help="world spec, e.g. barn:test, gen:0-4, course:appld, world.yaml")
    w.add_argument("out", nargs="?", help="output file for 'save' (.yaml/.json world file)")
    w.add_argument("--ros-map", action="store_true", help="save as a ROS map_server map (PGM + YAML)")
    add_barn_flag(w)
    w.set_defaults(func=run)



def run(args: argparse.Namespace) -> int:
    from appl.world.registry import resolve_worlds

    if args.action == "save":
        if not args.out:
            raise CliError("'worlds save' needs an output file, e.g. appl worlds save gen:seed=3 world.yaml")
        check_out_file(args.out, flag="output file")
    worlds = resolve_worlds(args.spec, barn_root=args.barn)
    if args.action == "list":
        for w in worlds:
            print(w.summary())
        print(f"{len(worlds)} world(s)")
        return 0
    if len(worlds) != 1:
        from appl.world.registry import world_spec

        raise CliError(f"'worlds save' needs a spec naming one world; {args.spec!r} gives {len(worlds)}: e.g. "
                       f"{world_spec(worlds[0])}")
    out = Path(args.out)
    if out.suffix in (".yaml", ".yml") and args.ros_map:
        from appl.world.mapfile import save_ros_map

        save_ros_map(worlds[0], out)
    else:
        from appl.world.fileformat import save_world

        save_world(worlds[0], out)
    print(f"wrote {out}")
    return 0
