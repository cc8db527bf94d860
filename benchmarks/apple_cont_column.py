"""APPLE (cont.) column beside runs/apple-named: online continuous APPLE on the training course (the same
simulated evaluator, continuous scores, 420 s learning budget), then the physical-course protocol (5 trials,
seed 0, the same trial seeds as `appl experiment apple`) on the training and unseen courses.

    PYTHONPATH=src python benchmarks/apple_cont_column.py   # -> runs/apple-cont/{training,unseen}/rows.csv
"""

import dataclasses
from pathlib import Path

import torch

from appl.eval.protocols import get_protocol
from appl.eval.runner import evaluate
from appl.experiments.apple import train_online
from appl.humans.evaluator import EvaluatorTraits
from appl.learners.apple import APPLEConfig
from appl.policies.feedback import FeedbackPolicy
from appl.policies.registry import file_spec
from appl.world.courses import COURSES, make_course


def main() -> None:
    torch.set_num_threads(1)
    out = Path("runs/apple-cont")
    world = make_course(COURSES["appli-train"], seed=0)
    st = train_online(out / "apple-cont", world, APPLEConfig(continuous=True), EvaluatorTraits(feedback="continuous"),
                      runs=12, round_size=2, workers=2, budget_seconds=420, time_limit=200.0, seed=0)
    keys = ("runs", "signals", "driving_seconds", "collect_seconds", "learn_seconds", "cpu_seconds")
    print({k: st.get(k) for k in keys}, flush=True)
    FeedbackPolicy.load(out / "apple-cont" / "policy.pt").save(out / "apple-cont.pt")
    proto = dataclasses.replace(get_protocol("physical-course"), seed=0, time_limit=200.0)
    for label, kinds in (("training", COURSES["appli-train"]), ("unseen", COURSES["appli-unseen"])):
        run = evaluate([file_spec("apple-cont", "feedback", out / "apple-cont.pt")], proto,
                       worlds_spec="course:" + "+".join(kinds) + ",seed=0", trials=5, workers=2, out_dir=out / label)
        print(label, run, flush=True)


if __name__ == "__main__":
    main()
