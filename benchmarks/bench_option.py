"""Speed of the full stack with a named option against the default, side by side in one process.

    python benchmarks/bench_option.py --set planner.meter_scoring_effective=True
    python benchmarks/bench_option.py --set nav.planner_frequency=5 --reps 3 --seconds 20

The two configurations run alternately (default, option, default, ...) on the benchmark worlds of `appl bench`
(BARN 0, 50, ..., 250, or generated worlds without BARN), Jackal defaults, each episode capped at `--seconds` of
simulated time after a short warm-up run. Prints the median real-time factor of each and their ratio: on a noisy
machine only the ratio means something. `--set SECTION.FIELD=VALUE` as in benchmarks/fidelity.py (planner, nav,
jackal and episode sections).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fidelity import _parse_set, episode_config_for  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", action="append", default=[], required=True, metavar="SECTION.FIELD=VALUE")
    ap.add_argument("--reps", type=int, default=2, help="alternations of the two configurations (default 2)")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per episode (default 20)")
    ap.add_argument("--barn", default=None, help="BARN folder (default: $APPL_BARN_DIR or ../shared/barn)")
    args = ap.parse_args(argv)
    if args.reps < 1 or args.seconds <= 0:
        ap.error("--reps must be >= 1 and --seconds > 0")
    changes = _parse_set(args.set)

    from appl.bench import bench_worlds
    from appl.episode.runner import EpisodeConfig, run_episode
    from appl.nav.params import APPL_SPACE
    from appl.policies.base import FixedPolicy
    from appl.robot.geometry import Geometry

    base = EpisodeConfig(time_limit=args.seconds)
    option = episode_config_for("barn-challenge", changes)
    option = dataclasses.replace(base, nav=option.nav, jackal=option.jackal, **changes.get("episode", {}))
    worlds = bench_worlds(False, args.barn)
    rtf: dict[str, list[float]] = {"default": [], "option": []}
    for _ in range(args.reps):
        for label, cfg in (("default", base), ("option", option)):
            for i, w in enumerate(worlds):
                geom = Geometry(w)
                warm = dataclasses.replace(cfg, time_limit=0.5)
                run_episode(w, FixedPolicy(APPL_SPACE.default), seed=i, config=warm, geometry=geom)
                t0 = time.perf_counter()
                res = run_episode(w, FixedPolicy(APPL_SPACE.default), seed=i, config=cfg, geometry=geom)
                rtf[label].append(res.time / (time.perf_counter() - t0))
    d, o = statistics.median(rtf["default"]), statistics.median(rtf["option"])
    print(f"worlds: {', '.join(w.name for w in worlds)}; {args.reps} alternations, {args.seconds:g} s episodes")
    print(f"median real-time factor, default: {d:.1f}x   {' '.join(args.set)}: {o:.1f}x   ratio option/default "
          f"{o / d:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
