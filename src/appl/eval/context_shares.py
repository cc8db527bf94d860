"""Which context of a parameter library drives how much of its trials, per world.

`python -m appl.eval.context_shares LIBRARY WORLDS [--protocol applr-paper] [--trials 2]` runs the library
policy on each world with the evaluation's own trial seeds (`trial_seed`, so trial k is the same trial as in
`appl evaluate` under that protocol) and prints, per world, each trial's outcome and time and the share of the
parameter decisions each context made (0 = the default set), then the shares over all worlds. Used to see
where a library's sets act, e.g. in the BARN worlds where it is significantly worse than the default planner.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

from appl.episode.runner import run_episode
from appl.eval.protocols import EvalError, episode_config, get_protocol, worlds_for
from appl.eval.runner import trial_seed
from appl.nav.params import ParamError
from appl.policies.library import ParameterLibraryPolicy
from appl.world.registry import resolve_worlds
from appl.world.world import WorldError


def context_shares(library: str, worlds: str, protocol: str = "applr-paper", trials: int = 2,
                   barn_root: str | None = None, log=print) -> dict[str, float]:
    """Shares of the decisions per context over every trial, {context: share}; logs one line per world."""
    proto = get_protocol(protocol)
    cfg = episode_config(proto)
    policy = ParameterLibraryPolicy.load(library)
    total: Counter[int] = Counter()
    for world in resolve_worlds(worlds_for(proto, worlds), barn_root=barn_root):
        counts: Counter[int] = Counter()
        outcomes = []
        for k in range(trials):
            res = run_episode(world, policy, trial_seed(proto.seed, world.name, k), cfg)
            counts.update(policy.contexts)
            outcomes.append(f"{res.outcome} {res.time:.1f} s")
        n = sum(counts.values()) or 1
        log(f"{world.name}: {', '.join(outcomes)}; contexts "
            + ", ".join(f"{c}: {100 * v / n:.0f}%" for c, v in sorted(counts.items())))
        total.update(counts)
    n = sum(total.values()) or 1
    return {str(c): v / n for c, v in sorted(total.items())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m appl.eval.context_shares", description=__doc__.split("\n\n")[0])
    ap.add_argument("library", help="a parameter-library policy file (appl experiment appld / appli)")
    ap.add_argument("worlds", help="a world spec, e.g. barn:15,20,25 (the protocol's start/goal are applied)")
    ap.add_argument("--protocol", default="applr-paper")
    ap.add_argument("--trials", type=int, default=2, help="trials per world (the evaluation's first ones)")
    ap.add_argument("--barn", default=None, metavar="DIR", help="BARN dataset folder")
    args = ap.parse_args(argv)
    if args.trials < 1:
        print(f"error: --trials {args.trials}: give at least 1", file=sys.stderr)
        return 2
    try:
        shares = context_shares(args.library, args.worlds, args.protocol, args.trials, args.barn)
    except (EvalError, ParamError, WorldError, FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("all worlds: " + ", ".join(f"{c}: {100 * v:.1f}%" for c, v in shares.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
