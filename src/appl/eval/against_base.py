"""Evaluate a learned policy file against the policy it was derived from, on the world its data was recorded in,
and record the result in its lineage (appl.policies.lineage: meta["lineage"]["evaluation"]).

This is what `appl learn` and the cycle of learning (seed Sec. 8, Alg. 4 line 13: "deploy with pi") run after
learning: the same trials, seeds and protocol for the learned policy and its base (common random numbers), the
mean trial times, the outcomes and a Welch t-test.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from appl.eval.protocols import EvalError, get_protocol
from appl.eval.runner import evaluate_or_set_aside
from appl.policies.files import read_blob, save_blob
from appl.policies.lineage import LINEAGE_KEY
from appl.policies.registry import PolicySpec, file_spec, fixed_spec

#: policy-file kind -> the registered policy kind that builds it
FILE_POLICY_KIND = {"neural": "neural", "library": "library", "feedback": "feedback"}


def policy_file_spec(name: str, path: str | Path) -> PolicySpec:
    """The PolicySpec of any appl policy file (its kind read from the file)."""
    kind = read_blob(path).get("kind")
    if kind not in FILE_POLICY_KIND:
        raise EvalError(f"{path}: policy kind {kind!r} cannot be evaluated; known: {', '.join(FILE_POLICY_KIND)}")
    return file_spec(name, FILE_POLICY_KIND[kind], path)


def evaluate_against_base(policy_path: str | Path, world_spec: str, out_dir: str | Path,
                          base_path: str | Path | None = None, trials: int = 3, protocol: str = "physical-course",
                          seed: int = 0, workers: int | None = None, barn_root=None,
                          progress: bool = True) -> dict[str, Any]:
    """Run `policy_path` and its base (a policy file, or the Jackal defaults when None) on `world_spec`.

    policy_path: the learned policy file.
    world_spec: where to evaluate (a spec for appl.world.registry.resolve_worlds).
    out_dir: the evaluation folder (resumed when it holds the same evaluation).
    base_path: the base policy file; None = the Jackal defaults.
    trials, protocol, seed: the evaluation protocol (appl.eval.protocols) and its trials and seed.
    Returns the evaluation record stored in the lineage."""
    from appl.eval.report import load_run
    from appl.eval.stats import policy_times, welch

    proto = dataclasses.replace(get_protocol(protocol), seed=int(seed))
    learned = policy_file_spec("learned", policy_path)
    base = fixed_spec("base") if base_path is None else policy_file_spec("base", base_path)
    run = evaluate_or_set_aside(out_dir, [base, learned], proto, worlds_spec=world_spec, trials=trials,
                                workers=workers, barn_root=barn_root, progress=progress)
    _, rows, _ = load_run(run)
    times = policy_times(rows)
    outcomes = {p: [r["outcome"] for r in rows if r["policy"] == p] for p in ("base", "learned")}
    _, p_value = welch(times["learned"], times["base"])
    mean = {k: float(np.mean(v)) for k, v in times.items()}
    return {"protocol": proto.name, "worlds": world_spec, "trials": trials, "seed": int(seed),
            "mean_time": mean["learned"], "baseline": "default" if base_path is None else str(base_path),
            "baseline_mean_time": mean["base"], "success": outcomes["learned"].count("success"),
            "baseline_success": outcomes["base"].count("success"), "p_value": None if np.isnan(p_value) else p_value,
            "better": mean["learned"] < mean["base"], "run": str(run)}


def record_evaluation(path: str | Path, evaluation: dict[str, Any]) -> Path:
    """Write `evaluation` into the lineage of the policy file at `path` (rewritten atomically)."""
    blob = read_blob(path)
    meta = dict(blob.get("meta") or {})
    lineage = dict(meta.get(LINEAGE_KEY) or {})
    lineage["evaluation"] = evaluation
    meta[LINEAGE_KEY] = lineage
    blob["meta"] = meta
    return save_blob(blob, path)
