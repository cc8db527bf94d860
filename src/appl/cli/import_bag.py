"""`appl import-bag BAG --out DIR`: a robot's ROS bag as a segment of an interaction dataset."""

from __future__ import annotations

import argparse

from appl.cli.common import CliError


def add(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("import-bag", help="import a ROS bag (demonstration or intervention recorded on a robot) "
                       "into an interaction dataset, without a ROS install")
    p.add_argument("bag", help="a ROS 1 .bag file or a ROS 2 bag folder")
    p.add_argument("--out", required=True, metavar="DIR", help="the dataset folder (created if new; appended to)")
    p.add_argument("--kind", choices=["demonstration", "intervention"], default="demonstration",
                   help="APPLD demonstration (default) or APPLI intervention")
    p.add_argument("--type", choices=["A", "B"], help="intervention type (required with --kind intervention)")
    p.add_argument("--scan-topic", help="LaserScan topic (default: the bag's only one)")
    p.add_argument("--cmd-topic", help="the driver's Twist topic, e.g. /bluetooth_teleop/cmd_vel")
    p.add_argument("--odom-topic", help="Odometry topic (default: the bag's only one)")
    p.add_argument("--goal", metavar="X,Y", help="the goal (default: the last odometry position)")
    p.add_argument("--rate", type=float, default=20.0, help="resampling rate in Hz (default 20, the controller's)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from appl.datasets.interaction import InteractionDataset
    from appl.datasets.rosbag_import import segment_from_rosbag

    if args.kind == "intervention" and args.type is None:
        raise CliError("--kind intervention needs --type A or B (seed Sec. 5: A = the robot got stuck, "
                       "B = it would have failed)")
    if not args.rate > 0:
        raise CliError(f"--rate must be positive (got {args.rate})")
    goal = None
    if args.goal:
        try:
            goal = tuple(float(v) for v in args.goal.split(","))
        except ValueError:
            goal = ()
        if len(goal) != 2:
            raise CliError(f"--goal expects X,Y (got {args.goal!r})")
    meta = {"type": args.type} if args.kind == "intervention" else {}
    seg = segment_from_rosbag(args.bag, args.kind, args.scan_topic, args.cmd_topic, args.odom_topic, goal,
                              rate=args.rate, meta=meta)
    ds = InteractionDataset(args.out, laser={"beams": int(seg.scan.shape[1])}, create=True)
    i = ds.append(seg)
    print(f"{args.bag}: {len(seg)} steps ({seg.t[-1] - seg.t[0]:.1f} s) as {args.kind} segment {i} of {args.out} "
          f"({len(ds)} segments)")
    return 0
