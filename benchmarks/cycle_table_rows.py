"""Run rows of the cycle table (`appl cycle --experiment`) ahead of the experiment, with the experiment's exact
specs (names, protocol, seed, trials), so that the experiment resumes them: e.g. the Env. 1-2 rows while a long
cycle is still learning in Env. 3.

    python benchmarks/cycle_table_rows.py runs/cycle-exp 1:DWA,APPLR1 2:DWA,APPLR1,APPLD
"""
import dataclasses
import sys
from pathlib import Path

from appl.eval.against_base import policy_file_spec
from appl.eval.protocols import get_protocol
from appl.eval.runner import evaluate_or_set_aside
from appl.policies.registry import fixed_spec

FILES = {"APPLR1": "applr1.pt", "APPLD": "appld-env{k}.pt", "APPLI": "appli-env{k}.pt", "APPLE": "apple-env{k}.pt"}

if __name__ == "__main__":
    out = Path(sys.argv[1])
    pi = out / "cycle" / "Pi"
    proto = dataclasses.replace(get_protocol("physical-course"), seed=0, time_limit=200.0)
    learned_in = {}
    for d in sorted((out / "cycle" / "stages").glob("*-env*/done.json")):
        import json

        rec = json.loads(d.read_text())
        if rec.get("learned"):
            learned_in[rec["learned"].split("-")[0].upper()] = pi / rec["learned"]
    for arg in sys.argv[2:]:
        k, _, methods = arg.partition(":")
        specs = [fixed_spec("DWA") if m == "DWA" else policy_file_spec(m, pi / "applr1.pt" if m == "APPLR1"
                                                                        else learned_in[m])
                 for m in methods.split(",")]
        run = evaluate_or_set_aside(out / "table" / f"env{k}", specs, proto, worlds_spec=f"course:env{k}", trials=5,
                                    workers=2, progress=False)
        print(f"env {k}: {run}", flush=True)
