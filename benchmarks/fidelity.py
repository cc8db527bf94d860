"""Fidelity of the default planner to Gazebo under BARN's timing runner and the APPLR code's protocol (issue 19).

    python benchmarks/fidelity.py                          # all 300 BARN worlds, both protocols, 2 workers
    python benchmarks/fidelity.py --quick                  # 30 worlds (every 10th), both protocols
    python benchmarks/fidelity.py --label before --set planner.meter_scoring_effective=True
    python benchmarks/fidelity.py --compare before after   # the two saved runs side by side (no simulation)

One trial per world by default (`--trials N`: N, trial k in PROTOCOL.tK.csv; seeds from the protocol's rule, as
`appl evaluate`). Per protocol it prints the success rate,
the failure kinds, the mean time (failures counted at the cap, as the issue's Gazebo figure) and the mean time of
successes, both per block of 50 worlds (BARN's difficulty rises with the index), the seconds spent rotating in
place per trial, and the share of failures that are mostly rotation (an in-place rotation commanded for more than
half of the trial's simulated time). `--set SECTION.FIELD=VALUE` changes one field of the episode configuration
(`planner.` = TrajectoryPlannerConfig, `nav.` = NavConfig, `jackal.` = JackalConfig, `episode.` = EpisodeConfig).
Rows go to runs/fidelity/LABEL/PROTOCOL.csv as trials finish; rerunning the same command resumes.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

GAZEBO = {  # issue 19's Gazebo figures for the default Jackal on all 300 BARN worlds
    "barn-timing": {"success": 0.98, "mean_time": 18.0},
    "ros-jackal": {"success": 0.935, "mean_success_time": 27.7},
}
FIELDS = ("world", "index", "seed", "outcome", "kind", "time", "trial_time", "sim_end", "move_start", "rotating",
          "contact", "recoveries", "wall_time")


def _parse_set(items: list[str]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        key, eq, value = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not eq or not dot or section not in ("planner", "nav", "jackal", "episode"):
            raise SystemExit(f"fidelity.py: error: --set {item!r}: expected SECTION.FIELD=VALUE with SECTION one of "
                             "planner, nav, jackal, episode")
        v: Any = value.strip()
        if v.lower() in ("true", "false"):
            v = v.lower() == "true"
        else:
            try:
                v = float(v) if any(ch in v for ch in ".e") else int(v)
            except ValueError:
                pass
        out.setdefault(section, {})[name] = v
    return out


def episode_config_for(protocol_name: str, changes: dict[str, dict[str, Any]]):
    from appl.eval.protocols import episode_config, get_protocol

    cfg = episode_config(get_protocol(protocol_name))
    nav = cfg.nav
    for section, target in (("planner", "planner"), ("nav", None), ("jackal", "jackal"), ("episode", "episode")):
        fields = changes.get(section, {})
        if not fields:
            continue
        obj = {"planner": nav.planner, "nav": nav, "jackal": cfg.jackal, "episode": cfg}[section]
        known = {f.name for f in dataclasses.fields(obj)}
        bad = sorted(set(fields) - known)
        if bad:
            raise SystemExit(f"fidelity.py: error: {type(obj).__name__} has no field(s) {bad}")
        new = dataclasses.replace(obj, **fields)
        if section == "planner":
            nav = dataclasses.replace(nav, planner=new)
        elif section == "nav":
            nav = dataclasses.replace(new, planner=nav.planner)
        elif section == "jackal":
            cfg = dataclasses.replace(cfg, jackal=new)
        else:
            cfg = new
        del target
    return dataclasses.replace(cfg, nav=nav)


def failure_kind(outcome: str, sim_end: float, rotating: float, contact: float, aborted: bool) -> str:
    """success | collision | rotation (in-place rotation > half the trial) | contact (blocked > half) | aborted |
    stuck (other timeouts)."""
    if outcome in ("success", "collision"):
        return outcome
    if sim_end > 0 and rotating > 0.5 * sim_end:
        return "rotation"
    if sim_end > 0 and contact > 0.5 * sim_end:
        return "contact"
    return "aborted" if aborted else "stuck"


_W: dict[str, Any] = {}


def _init(protocol_name: str, changes: dict, barn: str | None, trial: int = 0) -> None:
    from appl.eval.protocols import apply_start_goal, get_protocol

    _W["protocol"] = get_protocol(protocol_name)
    _W["cfg"] = episode_config_for(protocol_name, changes)
    _W["barn"] = barn
    _W["apply"] = apply_start_goal
    _W["trial"] = trial


def _trial(index: int) -> dict[str, Any]:
    from appl.episode.runner import run_episode
    from appl.eval.protocols import trial_time
    from appl.eval.runner import trial_seed
    from appl.world.barn import load_barn_world

    proto = _W["protocol"]
    world = _W["apply"]([load_barn_world(index, _W["barn"])], proto)[0]
    seed = trial_seed(proto.seed, world.name, _W["trial"])
    res = run_episode(world, None, seed, _W["cfg"])
    st = res.stats
    row = {"world": world.name, "index": index, "seed": seed, "outcome": res.outcome,
           "kind": failure_kind(res.outcome, st.sim_end, st.rotating, st.contact, res.aborted),
           "time": round(res.time, 3), "trial_time": 0.0, "sim_end": round(st.sim_end, 3),
           "move_start": round(st.timer_start, 3), "rotating": round(st.rotating, 3), "contact": round(st.contact, 3),
           "recoveries": res.n_recoveries, "wall_time": round(res.wall_time, 3)}
    row["trial_time"] = round(trial_time(row, proto), 3)
    return row


def parse_indices(text: str) -> list[int]:
    """BARN indices from A-B[/STEP] (e.g. 0-49, 0-299/3); ValueError with the fix when malformed."""
    rng, _, step = text.partition("/")
    a, _, b = rng.partition("-")
    try:
        lo, hi, st = int(a), int(b or a), int(step or 1)
    except ValueError:
        raise ValueError(f"--worlds {text!r}: expected A-B or A-B/STEP, e.g. 0-299/6") from None
    if not (0 <= lo <= hi <= 299 and st >= 1):
        raise ValueError(f"--worlds {text!r}: BARN indices are 0-299 (A <= B) and STEP >= 1")
    return list(range(lo, hi + 1, st))


def run_rows(out: Path, fields, key, tasks: list, trial, init, initargs: tuple, workers: int,
             label: str) -> dict:
    """Run `trial` on each task not yet in the CSV `out` (rows keyed by `key(row)` = `key(task)`), in a spawn
    pool of `workers` with `init(*initargs)`; each row is appended and flushed as it finishes, so rerunning
    resumes. Returns every row of the file, new and old, by key."""
    import multiprocessing as mp

    out.parent.mkdir(parents=True, exist_ok=True)
    done: dict = {}
    if out.exists():
        with open(out) as fh:
            for r in csv.DictReader(fh):
                done[key(r)] = r
    todo = [t for t in tasks if key(t) not in done]
    new_file = not out.exists()
    with open(out, "a", newline="") as fh:
        w = csv.DictWriter(fh, fields)
        if new_file:
            w.writeheader()
        t0 = time.perf_counter()
        if todo:
            with mp.get_context("spawn").Pool(workers, initializer=init, initargs=initargs) as pool:
                for k, row in enumerate(pool.imap_unordered(trial, todo, chunksize=1), 1):
                    w.writerow(row)
                    fh.flush()
                    done[key(row)] = row
                    if k % 25 == 0 or k == len(todo):
                        print(f"  {label}: {k}/{len(todo)} trials, {time.perf_counter() - t0:.0f} s",
                              file=sys.stderr, flush=True)
    return done


def _index(r) -> int:
    return int(r if isinstance(r, int) else r["index"])


def run(protocol_name: str, indices: list[int], changes: dict, out: Path, workers: int, barn: str | None,
        trial: int = 0) -> list[dict]:
    done = run_rows(out, FIELDS, _index, indices, _trial, _init, (protocol_name, changes, barn, trial), workers,
                    protocol_name if trial == 0 else f"{protocol_name} trial {trial}")
    return [done[i] for i in indices]


def summarize(rows: list[dict], protocol_name: str) -> dict[str, Any]:
    f = [{k: (float(v) if k in ("time", "trial_time", "sim_end", "rotating", "contact") else v) for k, v in r.items()}
         for r in rows]
    n = len(f)
    succ = [r for r in f if r["outcome"] == "success"]
    fails = [r for r in f if r["outcome"] != "success"]
    kinds: dict[str, int] = {}
    for r in fails:
        kinds[r["kind"]] = kinds.get(r["kind"], 0) + 1
    blocks = {}
    for b in range(0, 300, 50):
        rb = [r for r in f if b <= int(r["index"]) < b + 50]
        if rb:
            sb = [r["time"] for r in rb if r["outcome"] == "success"]
            blocks[f"{b}-{b + 49}"] = {"n": len(rb), "success": round(len([1 for r in rb if r["outcome"] == "success"])
                                                                         / len(rb), 3),
                                       "mean_time": round(statistics.mean(r["trial_time"] for r in rb), 2),
                                       "mean_success_time": round(statistics.mean(sb), 2) if sb else math.nan}
    return {"protocol": protocol_name, "n": n, "success": round(len(succ) / n, 4) if n else math.nan,
            "failure_kinds": kinds,
            "mean_time": round(statistics.mean(r["trial_time"] for r in f), 2) if n else math.nan,
            "mean_success_time": round(statistics.mean(r["time"] for r in succ), 2) if succ else math.nan,
            "rotating_per_trial": round(statistics.mean(r["rotating"] for r in f), 2) if n else math.nan,
            "rotation_share_of_failures": round(kinds.get("rotation", 0) / len(fails), 3) if fails else 0.0,
            "blocks": blocks}


def print_side_by_side(results: dict[str, dict[str, dict]]) -> None:
    labels = list(results)
    for proto in GAZEBO:
        if not all(proto in results[lab] for lab in labels):
            continue
        print(f"\n{proto}  (Gazebo: {', '.join(f'{k} {v}' for k, v in GAZEBO[proto].items())})")
        head = f"  {'':<30}" + "".join(f"{lab:>22}" for lab in labels)
        print(head)
        keys = [("n", "trials"), ("success", "success"), ("mean_time", "mean time (fail = cap) s"),
                ("mean_success_time", "mean success time s"), ("rotating_per_trial", "rotating in place s/trial"),
                ("rotation_share_of_failures", "failures mostly rotation")]
        for k, name in keys:
            print(f"  {name:<30}" + "".join(f"{results[lab][proto][k]!s:>22}" for lab in labels))
        kinds = [", ".join(f"{k} {v}" for k, v in sorted(results[lab][proto]["failure_kinds"].items())) or "-"
                 for lab in labels]
        print(f"  {'failure kinds':<30}" + "".join(f"{k:>22}" for k in kinds))
        for b in results[labels[0]][proto]["blocks"]:
            cells = []
            for lab in labels:
                bb = results[lab][proto]["blocks"].get(b)
                cells.append("-" if bb is None
                             else f"{bb['success']:.2f} {bb['mean_time']:.1f} {bb['mean_success_time']:.1f}")
            print(f"  {'block ' + b + ' (succ, mean, succ t)':<30}" + "".join(f"{c:>22}" for c in cells))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="30 worlds (every 10th) instead of all 300")
    ap.add_argument("--worlds", metavar="A-B[/STEP]", help="a BARN index range instead (e.g. 0-49 or 0-299/3)")
    ap.add_argument("--protocol", action="append", choices=list(GAZEBO), help="one protocol (default both)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE", help="a config change")
    ap.add_argument("--label", default="default", help="run name under --out (default 'default')")
    ap.add_argument("--out", default="runs/fidelity", help="results folder (default runs/fidelity)")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="processes (default 2)")
    ap.add_argument("--barn", metavar="DIR", help="BARN folder (default: $APPL_BARN_DIR or ../shared/barn)")
    ap.add_argument("--trials", type=int, default=1, help="trials per world, each with its own seed (default 1)")
    ap.add_argument("--compare", nargs="+", metavar="LABEL", help="print saved runs side by side and exit")
    args = ap.parse_args(argv)
    if args.trials < 1:
        ap.error(f"--trials must be at least 1 (got {args.trials})")

    from appl.meta import run_record, write_json_atomic
    from appl.world.barn import find_barn_root
    from appl.world.world import WorldError

    root = Path(args.out)
    protocols = args.protocol or list(GAZEBO)
    if args.compare:
        results = {}
        for lab in args.compare:
            path = root / lab / "summary.json"
            if not path.exists():
                print(f"fidelity.py: error: {path} not found; run with --label {lab} first", file=sys.stderr)
                return 2
            results[lab] = json.loads(path.read_text())["summaries"]
        print_side_by_side(results)
        return 0
    try:
        barn = str(find_barn_root(args.barn))
    except WorldError as exc:
        print(f"fidelity.py: error: {exc}", file=sys.stderr)
        return 2
    if args.worlds:
        try:
            indices = parse_indices(args.worlds)
        except ValueError as exc:
            print(f"fidelity.py: error: {exc}", file=sys.stderr)
            return 2
    else:
        indices = list(range(0, 300, 10)) if args.quick else list(range(300))
    changes = _parse_set(args.set)
    for p in protocols:  # check the changes before any long work
        episode_config_for(p, changes)
    out = root / args.label
    summaries = {}
    for p in protocols:
        rows = []
        for k in range(args.trials):  # trial k of every world (its own seed) in its own file
            rows += run(p, indices, changes, out / (f"{p}.csv" if k == 0 else f"{p}.t{k}.csv"), args.workers, barn, k)
        summaries[p] = summarize(rows, p)
    old = out / "summary.json"
    if old.exists():
        prev = json.loads(old.read_text()).get("summaries", {})
        prev.update(summaries)
        summaries = {k: prev[k] for k in GAZEBO if k in prev}
    write_json_atomic(old, {"summaries": summaries, "set": args.set, "worlds": indices if args.worlds or args.quick
                            else "0-299", "record": run_record(vars(args), {"rule": "appl.eval.runner.trial_seed, "
                                                                                  "protocol seed 0, trial 0"})})
    print_side_by_side({args.label: summaries})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
