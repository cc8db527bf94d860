"""`appl experiment appli`: the seed's Table "APPLI Traversal Time" (Sec. 5.2.1) on simulated courses.

A simulated person watches the default planner on the training course and intervenes: only imperatively
(Type A), or also when it is clearly suboptimal (Type A + B); a full demonstration of the course is recorded too.
APPLI learns a parameter library from each data set (one context per intervention, EDL classifier, confidence
rule); the full demonstration is learned with APPLD. All are evaluated under the physical-course protocol on the
training course and on an unseen course with the same kinds of region in another order.

Not here yet: the seed's 7-variant table on BARN ((A), DWA, (A+c), (A+B+D+c), ...).
--quick: short courses, tiny CMA-ES budgets, two trials.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from appl.episode.runner import EpisodeConfig
from appl.eval.policyspec import PolicySpec, fixed_spec
from appl.eval.protocols import get_protocol
from appl.eval.report import write_report
from appl.eval.runner import evaluate
from appl.humans.intervener import InterventionRules, SimulatedIntervener
from appl.humans.record import record_drive
from appl.humans.teleop import SimulatedTeleoperator
from appl.learners.appld import APPLDConfig, learn_appld
from appl.learners.appli import APPLIConfig, learn_appli
from appl.learners.bc import CMAConfig
from appl.policies.base import FixedPolicy
from appl.world.courses import COURSES, make_course


def run_appli_experiment(out: Path, quick: bool = False, seed: int = 0, workers: int | None = None,
                         trials: int | None = None) -> dict[str, Path]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    train_kinds = ["open", "corridor", "gap"] if quick else COURSES["appli-train"]
    unseen_kinds = ["gap", "open", "corridor"] if quick else COURSES["appli-unseen"]
    train = make_course(train_kinds, seed=seed)
    cfg = EpisodeConfig(time_limit=200.0)
    cma = CMAConfig(popsize=4, maxiter=2, workers=1) if quick else CMAConfig(maxiter=30, workers=workers or 0)
    acfg = APPLIConfig(cma=cma, classifier_epochs=20 if quick else 60, lr=1e-3 if quick else 3e-4)
    rules = InterventionRules(max_interventions=3 if quick else 10)
    policies = [fixed_spec("default")]
    for label, type_b in (("type-a", False), ("type-a+b", True)):
        person = SimulatedIntervener(train, rules=dataclasses.replace(rules, type_b=type_b), seed=seed)
        segs, _ = person.watch(FixedPolicy(), seed=seed, config=cfg)
        if not segs:
            print(f"APPLI {label}: the person never intervened; skipped")
            continue
        policy, _ = learn_appli(segs, acfg)
        path = policy.save(out / f"appli_{label}.pt")
        policies.append(PolicySpec(label, "library", {"path": str(path.resolve())}, "appl.eval.policyspec"))
        print(f"APPLI {label}: {len(segs)} interventions ({', '.join(s.meta['type'] for s in segs)})")
    demo, _ = record_drive(train, SimulatedTeleoperator(train, seed=seed).command, seed, cfg)
    full, _ = learn_appld(demo, APPLDConfig(cma=cma, classifier_epochs=30 if quick else 100))
    path = full.save(out / "full_demo.pt")
    policies.append(PolicySpec("full-demo", "library", {"path": str(path.resolve())}, "appl.eval.policyspec"))
    protocol = dataclasses.replace(get_protocol("physical-course"), seed=seed)
    n_trials = trials or (2 if quick else protocol.trials)
    reports = {}
    for name, kinds in (("training", train_kinds), ("unseen", unseen_kinds)):
        spec = "course:" + "+".join(kinds) + f",seed={seed}"
        run = evaluate(policies, protocol, worlds_spec=spec, trials=n_trials, workers=workers, out_dir=out / name)
        reports[name] = write_report(run, baseline="default", gallery=0)
        print(f"{name} course: {reports[name]}")
    return reports
