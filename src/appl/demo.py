"""The main job (README's first command): evaluate the Jackal default planner against other parameter policies
on generated BARN-like worlds with the evaluation harness, print the comparison table and write the report
(tables, figures, pictures of the worst runs) to the output folder.

Policies: the Jackal defaults; APPLD's learned "open space" set (appl_reference Part A 4), which drives faster;
and the shipped APPLR policy when the package carries one (src/appl/data/applr.pt).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from appl.eval.protocols import get_protocol
from appl.eval.report import print_policy_table, write_report
from appl.eval.runner import evaluate_or_set_aside
from appl.nav.params import APPL_SPACE
from appl.policies.registry import PolicySpec, file_spec, fixed_spec

APPLD_OPEN_SPACE = [1.91, 1.70, 10, 47, 0.08, 0.71, 0.35, 0.23]
SHIPPED_APPLR = Path(__file__).parent / "data" / "applr.pt"


def demo_policies() -> list[PolicySpec]:
    pols = [fixed_spec("default"), fixed_spec("appld-open-space", APPL_SPACE.validate(APPLD_OPEN_SPACE, "raise"))]
    if SHIPPED_APPLR.exists():
        pols.append(file_spec("applr", "neural", SHIPPED_APPLR))
    return pols


def run_demo(out: Path, n_worlds: int = 6, seed: int = 0, quick: bool = False, workers: int | None = None) -> Path:
    n_worlds = min(n_worlds, 3) if quick else n_worlds
    protocol = dataclasses.replace(get_protocol("barn-challenge"), seed=seed,
                                   time_limit=50.0 if quick else 100.0)
    trials = 1 if quick else 2
    print(f"appl demo: {len(demo_policies())} policies x {n_worlds} generated worlds x {trials} trial(s), "
          f"BARN Challenge rules (success within 1 m, collision ends the trial, {protocol.time_limit:.0f} s limit)")
    run = evaluate_or_set_aside(out, demo_policies(), protocol, worlds_spec=f"gen:0-{n_worlds - 1}", trials=trials,
                                workers=workers, progress=True)
    report = write_report(run, baseline="default", gallery=1 if quick else 2)
    print_policy_table(run)
    summary = json.loads((run / "summary.json").read_text())
    for name, imp in summary.get("relative_improvement", {}).items():
        imp = imp.get("all", imp) if isinstance(imp, dict) else {}
        if imp.get("relative") is not None:
            p = imp.get("p_value")
            rel = 100 * imp["relative"]
            how = f"{rel:.1f}% faster" if rel >= 0 else f"{-rel:.1f}% slower"
            print(f"  {name} vs default: mean trial time {imp['method_time']:.1f} s vs {imp['baseline_time']:.1f} s, "
                  f"{how}" + (f" (p = {p:.3g} over worlds)" if p is not None else ""))
    print(f"report: {report}")
    return run
