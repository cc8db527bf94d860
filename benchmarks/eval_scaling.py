"""Scaling of the evaluation harness: the same small evaluation with 1 and 2 worker processes, side by side.

    python benchmarks/eval_scaling.py            # 12 BARN worlds (APPLR start/goal; gen:0-11 without BARN), applr-paper
    python benchmarks/eval_scaling.py --quick    # 4 worlds, 20 s time limit

workers=1 runs in the calling process (what `evaluate(workers=1)` does); workers=2 uses a spawn Pool, so its
time includes starting two interpreters. Both runs must give identical rows (the seeds do not depend on the
process), which the script checks.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from appl.eval import evaluate, get_protocol, parse_policy_arg, read_rows
    from appl.world.world import WorldError

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="4 worlds and a 20 s time limit")
    ap.add_argument("--barn", metavar="DIR", help="BARN folder (default: $APPL_BARN_DIR or ../shared/barn)")
    ap.add_argument("--worlds", type=int, default=None, help="number of worlds (default 12; --quick 4)")
    args = ap.parse_args(argv)

    n = args.worlds or (4 if args.quick else 12)
    protocol = get_protocol("applr-paper")
    if args.quick:
        protocol = dataclasses.replace(protocol, time_limit=20.0)
    from appl.world.barn import find_barn_root

    try:
        find_barn_root(args.barn)
        worlds = f"barn:0-{n - 1}"
    except WorldError:
        worlds = f"gen:0-{n - 1}"
    policies = [parse_policy_arg("default")]
    print(f"evaluation: {worlds} ({protocol.start_goal} start/goal), protocol {protocol.name}, "
          f"time limit {protocol.time_limit:g} s, 1 trial, policy default")

    # warm the on-disk numba cache in this process so the 1-process run does not pay first-compile costs
    from appl.episode.runner import run_episode
    from appl.eval.protocols import episode_config
    from appl.world.registry import resolve_worlds

    warm = resolve_worlds("gen:seed=0@applr")[0]
    run_episode(warm, None, 0, dataclasses.replace(episode_config(protocol), time_limit=1.0))

    results = {}
    with tempfile.TemporaryDirectory(prefix="appl_eval_scaling_") as tmp:
        for workers in (1, 2):
            t0 = time.perf_counter()
            run = evaluate(policies, protocol, worlds_spec=worlds, trials=1, workers=workers,
                           out_dir=Path(tmp) / f"w{workers}", resume=False, barn_root=args.barn, progress=False)
            elapsed = time.perf_counter() - t0
            rows = read_rows(run / "rows.csv").rows
            results[workers] = (elapsed, rows)
            med = statistics.median(r["wall_time"] for r in rows)
            print(f"  {workers} process{'es' if workers > 1 else '  '}: {elapsed:7.2f} s wall for {len(rows)} trials, "
                  f"median per-task wall time {med:.3f} s")

    def strip(rows: list[dict]) -> list[dict]:
        return sorted(({k: v for k, v in r.items() if k != "wall_time"} for r in rows),
                      key=lambda r: (r["policy"], r["world_index"], r["trial"]))

    same = strip(results[1][1]) == strip(results[2][1])
    print(f"rows identical between 1 and 2 processes: {same}")
    print(f"speed-up of 2 processes over 1: {results[1][0] / results[2][0]:.2f}x")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
