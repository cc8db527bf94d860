"""The Jackal base model at APPLR's speeds: policies on the kinematic base and on the skid-steer base, side by side.

    python benchmarks/base_model.py                        # 50 BARN worlds (every 6th), applr-paper protocol
    python benchmarks/base_model.py --worlds 0-299 --workers 2
    python benchmarks/base_model.py --policy default --policy fast:max_vel_x=2 --protocol barn-timing

Each policy runs one trial per world on both bases with the same seed (the protocol's seed rule, as `appl
evaluate`), so the two columns differ only by `JackalConfig.base`. Prints per policy and base: success, mean
traversal time under the protocol's failure rule, mean time of the trials both bases finished, and the paired
t-test between the bases. Defaults: the Jackal defaults, the fixed set max_vel_x = 2 (APPLR's upper bound, the
other parameters at their defaults) and the shipped APPLR policy. Rows go to runs/base-model/rows.csv as trials
finish; rerunning the same command resumes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fidelity import episode_config_for, parse_indices, run_rows  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_POLICIES = ["default", "fast:max_vel_x=2", f"applr=neural:{ROOT / 'src' / 'appl' / 'data' / 'applr.pt'}"]
BASES = ("kinematic", "skid-steer")
FIELDS = ["policy", "base", "world", "index", "seed", "outcome", "time", "trial_time", "rotating", "wall_time"]

_W: dict[str, Any] = {}


def _init(protocol_name: str, policies: list[str], barn: str | None) -> None:
    from appl.eval.protocols import get_protocol
    from appl.policies.registry import parse_policy_arg

    _W["protocol"] = get_protocol(protocol_name)
    _W["cfg"] = {b: episode_config_for(protocol_name, {"jackal": {"base": b}}) for b in BASES}
    _W["specs"] = {p: parse_policy_arg(p) for p in policies}
    _W["built"] = {}
    _W["barn"] = barn


def _trial(task: tuple[str, str, str, int]) -> dict[str, Any]:
    from appl.episode.runner import run_episode
    from appl.eval.protocols import apply_start_goal, trial_time
    from appl.eval.runner import trial_seed
    from appl.policies.registry import build_policy
    from appl.world.barn import load_barn_world

    _, arg, base, index = task
    proto = _W["protocol"]
    spec = _W["specs"][arg]
    policy = _W["built"].get(arg)
    if policy is None:
        policy = _W["built"][arg] = build_policy(spec)
    world = apply_start_goal([load_barn_world(index, _W["barn"])], proto)[0]
    seed = trial_seed(proto.seed, world.name, 0)
    res = run_episode(world, policy, seed, _W["cfg"][base])
    row = {"policy": spec.name, "base": base, "world": world.name, "index": index, "seed": seed,
           "outcome": res.outcome, "time": round(res.time, 3), "rotating": round(res.stats.rotating, 3),
           "wall_time": round(res.wall_time, 3)}
    row["trial_time"] = round(trial_time(row, proto), 3)
    return row


def _key(r) -> tuple[str, str, int]:
    if isinstance(r, tuple):  # a task: (policy name, policy spec, base, index)
        return (r[0], r[2], r[3])
    return (r["policy"], r["base"], int(r["index"]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worlds", default="0-299/6", help="BARN index range A-B[/STEP] (default 0-299/6: 50 worlds)")
    ap.add_argument("--protocol", default="applr-paper", help="evaluation protocol (default applr-paper)")
    ap.add_argument("--policy", action="append", default=None, help="policy spec as in `appl evaluate` "
                    "(repeatable; default: default, fast:max_vel_x=2 and the shipped APPLR policy)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--out", default="runs/base-model", help="results folder (default runs/base-model)")
    ap.add_argument("--barn", default=None, help="BARN folder (default: $APPL_BARN_DIR or ../shared/barn)")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error("--workers must be >= 1")
    try:
        indices = parse_indices(args.worlds)
    except ValueError as exc:
        raise SystemExit(f"base_model.py: error: {exc}") from None
    policies = args.policy or DEFAULT_POLICIES

    from scipy import stats

    from appl.eval.protocols import get_protocol
    from appl.policies.registry import parse_policy_arg
    from appl.world.barn import find_barn_root
    from appl.world.world import WorldError

    try:
        get_protocol(args.protocol)
        names = [parse_policy_arg(p).name for p in policies]
        barn = str(find_barn_root(args.barn))
    except (ValueError, WorldError) as exc:
        raise SystemExit(f"base_model.py: error: {exc}") from None
    tasks = [(n, p, b, i) for i in indices for n, p in zip(names, policies) for b in BASES]
    done = run_rows(Path(args.out) / "rows.csv", FIELDS, _key, tasks, _trial, _init, (args.protocol, policies, barn),
                    args.workers, "base model")
    print(f"{args.protocol} on {len(indices)} BARN worlds ({args.worlds}), one trial per world and base")
    print(f"{'policy':<10} {'base':<11} {'success':>8} {'mean time':>10} {'both ok':>8} {'rotating':>9}")
    for name in names:
        per = {b: [done[(name, b, i)] for i in indices] for b in BASES}
        both = [i for i in range(len(indices)) if all(per[b][i]["outcome"] == "success" for b in BASES)]
        for b in BASES:
            rs = per[b]
            ok = sum(r["outcome"] == "success" for r in rs) / len(rs)
            tt = statistics.fmean(float(r["trial_time"]) for r in rs)
            bo = statistics.fmean(float(rs[i]["time"]) for i in both) if both else float("nan")
            rot = statistics.fmean(float(r["rotating"]) for r in rs)
            print(f"{name:<10} {b:<11} {ok:>8.2f} {tt:>9.2f}s {bo:>7.2f}s {rot:>8.2f}s")
        a = [float(r["trial_time"]) for r in per["kinematic"]]
        s = [float(r["trial_time"]) for r in per["skid-steer"]]
        p = stats.ttest_rel(a, s).pvalue if len(a) > 1 and a != s else 1.0
        change = (statistics.fmean(s) - statistics.fmean(a)) / statistics.fmean(a)
        print(f"{'':<10} skid-steer vs kinematic: {100 * change:+.1f}% mean time, paired t-test p = {p:.3g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
