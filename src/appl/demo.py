"""The main job (README's first command): evaluate the Jackal default planner and a second parameter set on
generated BARN-like worlds, print the comparison and write a picture of every run.

The second set is APPLD's learned "open space" parameters (appl_reference Part A 4), which drive faster.
"""

from __future__ import annotations

import statistics
from pathlib import Path

from appl.episode.render import render_run
from appl.episode.runner import EpisodeConfig, run_episode
from appl.meta import run_record, write_json_atomic
from appl.nav.params import APPL_SPACE
from appl.policies.base import FixedPolicy
from appl.world.generator import generate_world

PARAM_SETS = {
    "default": APPL_SPACE.default,
    "appld-open-space": APPL_SPACE.validate([1.91, 1.70, 10, 47, 0.08, 0.71, 0.35, 0.23], "raise"),
}


def run_demo(out: Path, n_worlds: int = 6, seed: int = 0, quick: bool = False) -> dict:
    n_worlds = min(n_worlds, 2) if quick else n_worlds
    time_limit = 50.0 if quick else 100.0
    cfg = EpisodeConfig(time_limit=time_limit)
    worlds = [generate_world(seed + i, fill=0.15 + 0.05 * (i % 2)) for i in range(n_worlds)]
    rows = []
    print(f"appl demo: {len(PARAM_SETS)} parameter sets x {n_worlds} generated worlds, BARN Challenge rules "
          f"(success within 1 m, collision ends the trial, {time_limit:.0f} s limit)")
    for name, theta in PARAM_SETS.items():
        for w in worlds:
            res = run_episode(w, FixedPolicy(theta, name=name), seed=seed, config=cfg)
            png = render_run(out / f"{name}_{w.name.replace(':', '_')}.png", w, res, res.stack.global_,
                             res.stack.plan, res.stack.padded, title=f"{name} on {w.name}: {res.outcome} in "
                             f"{res.time:.1f} s, {res.n_recoveries} recoveries")
            rows.append({"params": name, **res.summary(), "picture": str(png)})
            print(f"  {name:18s} {w.name:8s} {res.outcome:9s} {res.time:6.1f} s  recoveries {res.n_recoveries}")
    table = {}
    for name in PARAM_SETS:
        r = [x for x in rows if x["params"] == name]
        times = [x["time"] for x in r]
        table[name] = {"success": sum(x["outcome"] == "success" for x in r) / len(r),
                       "mean_time": statistics.mean(times), "median_time": statistics.median(times)}
    print(f"\n{'parameters':18s} {'success':>8s} {'mean time (s)':>14s} {'median (s)':>11s}")
    for name, t in table.items():
        print(f"{name:18s} {t['success']:8.2f} {t['mean_time']:14.1f} {t['median_time']:11.1f}")
    write_json_atomic(out / "summary.json", {"table": table, "rows": rows,
                                             "params": {k: APPL_SPACE.as_dict(v) for k, v in PARAM_SETS.items()},
                                             **run_record(cfg, {"seed": seed, "worlds": [w.name for w in worlds]})})
    print(f"\nwrote {out}/summary.json and {len(rows)} pictures")
    return table
