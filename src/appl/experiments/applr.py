"""`appl experiment applr`: the seed's APPLR experiment (Sec. 7).

Trains APPLR (or loads a policy file), then evaluates it against the default planner under the `applr-paper`
protocol on the 250 BARN training worlds and the 50 test worlds, and writes the report: the tables "Average
Traversal Time of APPLR and DWA" and "Number and Percentage of All Environments in which One Method is Better"
(train / test rows), and the per-world difference figure.

--quick trains a few hundred steps on generated worlds and evaluates on a handful of worlds: it exercises the
whole pipeline (for CI), it does not reproduce the numbers.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from appl.eval.protocols import get_protocol
from appl.eval.report import write_report
from appl.eval.runner import evaluate_or_set_aside
from appl.policies.registry import file_spec, fixed_spec


def run_applr_experiment(out: Path, policy: str | None = None, trials: int = 40, steps: int = 40_000,
                         quick: bool = False, workers: int | None = None, barn_root=None) -> Path:
    from appl.envs.meta_env import MetaEnvConfig
    from appl.episode.runner import EpisodeConfig
    from appl.learners.applr import APPLRConfig, train_applr

    out = Path(out)
    if policy is None:
        if quick:
            env = MetaEnvConfig(worlds="gen:2", period=1.0, progress_axis="y", collision_penalty=35.0,
                                episode=EpisodeConfig(time_limit=10.0))
            cfg = APPLRConfig(env=env, total_steps=200, learning_starts=50, batch_size=32, checkpoint_every=100,
                              net_arch=(64, 64))
        else:
            cfg = APPLRConfig(total_steps=steps)
        policy = str(train_applr(cfg, out / "train", barn_root=barn_root))
    protocol = get_protocol("applr-paper")
    worlds = "barn:all"
    if quick:
        protocol = dataclasses.replace(protocol, time_limit=20.0)
        worlds, trials = "barn:0,8,1", 1
    policies = [fixed_spec("default"), file_spec("applr", "neural", policy)]
    run = evaluate_or_set_aside(out / "eval", policies, protocol, worlds_spec=worlds, trials=trials, workers=workers,
                                barn_root=barn_root)
    report = write_report(run, baseline="default", gallery=0 if quick else 4, barn_root=barn_root)
    print(f"report: {report}")
    return report
