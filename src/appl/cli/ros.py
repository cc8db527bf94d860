"""`appl ros run|sim|replay`: a learned policy on a ROS 1 robot, the simulator behind ROS, and offline replay."""

from __future__ import annotations

import argparse

from appl.cli.common import CliError, add_barn_flag, space_named


def _topics(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--scan", default="/front/scan", metavar="TOPIC", help="laser scan (default /front/scan)")
    sp.add_argument("--odom", default="/odometry/filtered", metavar="TOPIC",
                    help="odometry (default /odometry/filtered)")
    sp.add_argument("--plan", default="/move_base/NavfnROS/plan", metavar="TOPIC",
                    help="move_base's global plan (default /move_base/NavfnROS/plan)")
    sp.add_argument("--goal", default="/move_base/current_goal", metavar="TOPIC",
                    help="move_base's current goal (default /move_base/current_goal)")
    sp.add_argument("--move-base", default="/move_base", metavar="NS",
                    help="namespace of TrajectoryPlannerROS and the costmaps (default /move_base)")


def _stream(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--space", help="the Theta the policy must have been made for (e.g. appl8); default: the "
                    "file's own")
    sp.add_argument("--period", type=float, default=1.0, help="seconds between parameter decisions (default 1)")
    sp.add_argument("--stale-timeout", type=float, default=0.5,
                    help="scan/odometry older than this (s) -> the Jackal defaults (default 0.5)")
    sp.add_argument("--min-interval", type=float, default=0.2,
                    help="rate limit: seconds between two parameter pushes at least (default 0.2)")
    sp.add_argument("--max-step", type=float, default=1.0,
                    help="largest change per decision, as a fraction of each range (default 1 = unlimited)")


def add(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("ros", help="ROS 1: run a policy on a robot, the simulator behind ROS, replay a bag")
    rs = r.add_subparsers(dest="ros_command", metavar="ACTION", help="run (the node), sim, replay")
    run_p = rs.add_parser("run", help="a rospy node that sets move_base's parameters live from a policy")
    run_p.add_argument("--policy", required=True, metavar="FILE",
                       help="a policy file (neural, library) or a parameter YAML (a fixed policy)")
    _stream(run_p)
    _topics(run_p)
    run_p.add_argument("--log", default="runs/ros/params.csv", metavar="CSV",
                       help="the parameter stream, one line per push (default runs/ros/params.csv; '' = none)")
    run_p.add_argument("--name", default="appl_params", help="node name (default appl_params)")
    run_p.add_argument("--server-timeout", type=float, default=10.0,
                       help="seconds to wait for move_base's dynamic_reconfigure servers (default 10)")
    run_p.set_defaults(func=run)

    sim_p = rs.add_parser("sim", help="the simulator behind the Jackal's ROS interface (scan, odometry, plan, "
                          "goal, dynamic_reconfigure servers)")
    sim_p.add_argument("world", help="one world, e.g. gen:seed=3, barn:12, world.yaml")
    sim_p.add_argument("--seed", type=int, default=0, help="seed of the laser noise and the start")
    sim_p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second (default 1)")
    sim_p.add_argument("--time-limit", type=float, default=100.0, help="seconds per episode (default 100)")
    sim_p.add_argument("--goal-radius", type=float, default=1.0, help="success radius in metres (default 1)")
    sim_p.add_argument("--kill-scan-at", type=float, metavar="T",
                       help="stop publishing the scan at T simulated seconds (a dead laser driver)")
    sim_p.add_argument("--wait-for-params", action="store_true",
                       help="stand still (publishing) until a client sets a parameter, then drive")
    sim_p.add_argument("--loop", action="store_true", help="start a new episode whenever one ends (until killed)")
    sim_p.add_argument("--result", metavar="JSON", help="write outcomes and the parameter updates received here")
    sim_p.add_argument("--name", default="appl_sim", help="node name (default appl_sim)")
    _topics(sim_p)
    add_barn_flag(sim_p)
    sim_p.set_defaults(func=run)

    rep = rs.add_parser("replay", help="offline (no ROS install): the parameters a policy would have set along a bag")
    rep.add_argument("bag", help="a ROS 1 .bag (or ROS 2 bag folder)")
    rep.add_argument("--policy", required=True, metavar="FILE", help="a policy file or a parameter YAML")
    _stream(rep)
    rep.add_argument("--scan", metavar="TOPIC", help="scan topic (default: the bag's LaserScan topic)")
    rep.add_argument("--odom", metavar="TOPIC", help="odometry topic (default: the bag's Odometry topic)")
    rep.add_argument("--plan", metavar="TOPIC", help="global plan topic (default: the bag's Path topic, if any)")
    rep.add_argument("--goal", metavar="TOPIC", help="goal topic (default: the bag's PoseStamped topic, if any)")
    rep.add_argument("--goal-xy", metavar="X,Y", help="the goal when the bag has none (default: the last odometry "
                     "position)")
    rep.add_argument("--out", default="runs/replay", help="output folder: params.csv and params.png")
    rep.set_defaults(func=run)
    r.set_defaults(func=lambda a: (r.print_help(), 0)[1])


def run(args: argparse.Namespace) -> int:
    from appl.ros.bridge import StreamConfig

    if args.ros_command in ("run", "replay"):
        for k in ("period", "stale_timeout", "min_interval"):
            if not getattr(args, k) > 0:
                raise CliError(f"--{k.replace('_', '-')} must be positive (got {getattr(args, k)})")
        if not 0 < args.max_step <= 1:
            raise CliError(f"--max-step must be in (0, 1] (got {args.max_step})")
        cfg = StreamConfig(period=args.period, stale_timeout=args.stale_timeout, min_interval=args.min_interval,
                           max_step=args.max_step)
        space = space_named(args.space) if args.space else None
    if args.ros_command == "run":
        from appl.ros.node import Topics, run_node

        topics = Topics(args.scan, args.odom, args.plan, args.goal, args.move_base)
        return run_node(args.policy, space, topics, cfg, args.log or None, args.name, args.server_timeout)
    if args.ros_command == "replay":
        from appl.ros.replay import replay_bag

        goal = None
        if args.goal_xy:
            try:
                goal = tuple(float(v) for v in args.goal_xy.split(","))
                assert len(goal) == 2
            except (ValueError, AssertionError):
                raise CliError(f"--goal-xy expects X,Y (got {args.goal_xy!r})") from None
        out = replay_bag(args.bag, args.policy, space, cfg, args.out, scan_topic=args.scan, odom_topic=args.odom,
                         plan_topic=args.plan, goal_topic=args.goal, goal=goal)
        print(f"{out['n']} decisions ({out['n_fallback']} fallbacks) over {out['duration']:.1f} s of bag; "
              f"stream: {out['csv']}; figure: {out['png']}")
        return 0
    return run_sim(args)


def run_sim(args: argparse.Namespace) -> int:
    from appl.episode.runner import EpisodeConfig
    from appl.meta import run_record, write_json_atomic
    from appl.ros import require_rospy
    from appl.world.registry import resolve_worlds

    if not args.speed > 0:
        raise CliError(f"--speed must be positive (got {args.speed})")
    worlds = resolve_worlds(args.world, barn_root=args.barn)
    if len(worlds) != 1:
        raise CliError(f"'ros sim' needs one world; {args.world!r} gives {len(worlds)} (try e.g. gen:seed=3)")
    rospy = require_rospy()
    from appl.ros.sim import RosSim, SimTopics

    cfg = EpisodeConfig(time_limit=args.time_limit, goal_radius=args.goal_radius)
    rospy.init_node(args.name, anonymous=False)
    topics = SimTopics(scan=args.scan, odom=args.odom, plan=args.plan, goal=args.goal, move_base=args.move_base)
    sim = RosSim(worlds[0], args.seed, cfg, topics, args.speed, args.kill_scan_at, args.loop,
                 wait_for_params=args.wait_for_params)
    rospy.loginfo(f"appl sim: {worlds[0].name} ready, speed {args.speed:g}")
    try:
        episodes = sim.run()
    finally:
        if args.result:
            write_json_atomic(args.result, {**sim.report(), **run_record(cfg, {"seed": args.seed})})
    for e in episodes:
        print(f"{e['world']}: {e['outcome']} in {e['time']:.2f} s, path {e['path_length']:.2f} m, "
              f"{e['recoveries']} recoveries; parameter updates received: {sim.n_updates}")
    return 0
