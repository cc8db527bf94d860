"""`appl params`."""

from __future__ import annotations

import argparse
import sys

from appl.cli.common import check_out_file, parse_params, space_named
from appl.nav.params import APPL_SPACE, SPACES

#: what each parameter measures (TrajectoryPlannerROS / costmap_2d inflation layer)
UNITS = {
    "max_vel_x": ("m/s", "top forward speed"),
    "max_vel_theta": ("rad/s", "top turning speed"),
    "vx_samples": ("count", "forward speeds sampled per cycle"),
    "vtheta_samples": ("count", "turning speeds sampled per cycle"),
    "occdist_scale": ("weight", "cost of passing near obstacles"),
    "pdist_scale": ("weight", "cost of leaving the global path (path_distance_bias)"),
    "gdist_scale": ("weight", "cost of not heading to the local goal (goal_distance_bias)"),
    "inflation_radius": ("m", "how far obstacle costs spread in the costmap"),
}


def add(sub: argparse._SubParsersAction) -> None:
    pa = sub.add_parser("params", help="show the parameter space, or export a parameter set as ROS YAML")
    pa.add_argument("action", choices=["show", "export"], help="show: the space with units, bounds and defaults; "
                    "export: a parameter set as a ROS move_base YAML")
    pa.add_argument("--params", metavar="FILE", help="export: start from this parameter file (YAML/JSON mapping, "
                    "or a ROS YAML from appl) instead of the defaults")
    pa.add_argument("--set", action="append", metavar="NAME=VALUE", help="export: override one parameter "
                    "(repeatable), e.g. --set max_vel_x=1.5")
    pa.add_argument("--space", default=APPL_SPACE.name, help=f"parameter space (default {APPL_SPACE.name}; "
                    f"known: {', '.join(SPACES)})")
    pa.add_argument("--out", metavar="FILE", help="write the YAML here instead of printing it")
    pa.set_defaults(func=run)



def run(args: argparse.Namespace) -> int:
    space = space_named(args.space)
    if args.action == "show":
        print(f"parameter space {space.name} ({space.dim} parameters)")
        for p in space.params:
            kind = "int" if p.integer else "float"
            unit, what = UNITS.get(p.name, ("", ""))
            print(f"  {p.name:18s} {kind:5s} {unit:6s} [{p.low:g}, {p.high:g}]  default {p.default:g}  {what}")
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
