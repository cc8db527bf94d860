"""`appl ui`."""

from __future__ import annotations

import argparse

from appl.cli.common import CliError, add_barn_flag

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def add(sub: argparse._SubParsersAction) -> None:
    u = sub.add_parser("ui", help="the browser interface: watch, drive, take over, give feedback, learn, deploy")
    u.add_argument("world", nargs="?", default="gen:seed=0", help="the first world (the page can pick others)")
    u.add_argument("--policy", metavar="FILE", help="the policy that drives itself: a policy file (.pt) or any "
                   "--policy spec of 'appl evaluate' (default: the Jackal defaults)")
    u.add_argument("--out", default="runs/ui.appldata", help="dataset folder: everything recorded is appended here")
    u.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1: this machine only)")
    u.add_argument("--port", type=int, default=8765, help="port on --host (default 8765)")
    u.add_argument("--seed", type=int, default=0, help="seed of the first trial (each new trial adds one)")
    u.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall-clock second (0.5-4)")
    u.add_argument("--time-limit", type=float, default=100.0, help="seconds of simulated time per trial")
    add_barn_flag(u)
    u.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        import fastapi  # noqa: F401
        import uvicorn  # noqa: F401
        import websockets  # noqa: F401
    except ImportError as exc:
        raise CliError(f"appl ui needs the ui extra ({exc.name} is missing): pip install -e '.[ui]'") from None
    if not 0 <= args.port <= 65535:
        raise CliError(f"--port {args.port} is not a port number (0-65535)")
    if not 0.5 <= args.speed <= 4.0:
        raise CliError(f"--speed {args.speed} is out of range; use 0.5 to 4")
    if args.time_limit <= 0:
        raise CliError(f"--time-limit must be positive (got {args.time_limit})")
    import socket

    try:
        with socket.socket(socket.AF_INET6 if ":" in args.host else socket.AF_INET) as probe:
            probe.bind((args.host, args.port))
    except OSError as exc:
        raise CliError(f"cannot serve on {args.host}:{args.port} ({exc.strerror}); pick another --port or --host") \
            from None
    from appl.episode.runner import warm_up
    from appl.ui.server import serve
    from appl.ui.session import Session

    session = Session(args.world, args.out, args.policy, args.seed, args.barn, args.speed, args.time_limit)
    # the first tick compiles the simulator's kernels after an install (tens of seconds): here, not on a click
    print("appl ui: loading the simulator ...", flush=True)
    warm_up(session.world, session.cfg, session.policy.space)
    if args.host not in LOOPBACK:
        print(f"WARNING: serving on {args.host}: anyone who can reach this address can drive the robot, start "
              "learning and write to the dataset; there is no authentication. Use the default 127.0.0.1 unless "
              "you trust the network.", flush=True)
    host = f"[{args.host}]" if ":" in args.host else args.host
    print(f"appl ui: http://{host}:{args.port}/  world {session.world.name}, dataset {session.ds.root}"
          + (f" ({len(session.recovered)} recording(s) recovered from the journal)" if session.recovered else ""),
          flush=True)
    serve(session, args.host, args.port)
    return 0
