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
from dataclasses import dataclass, field
from pathlib import Path

from appl.config import ConfigError
from appl.envs.meta_env import MetaEnvConfig
from appl.episode.runner import EpisodeConfig
from appl.eval.protocols import get_protocol
from appl.eval.report import write_report
from appl.eval.runner import evaluate_or_set_aside
from appl.learners.applr import APPLRConfig
from appl.meta import run_record, write_json_atomic
from appl.policies.registry import file_spec, fixed_spec
from appl.world.registry import resolve_worlds


@dataclass
class APPLRExperimentConfig:
    """`appl experiment applr` (seed Sec. 7); any field can be set with `--set section.field=value`.

    quick: a few hundred training steps on generated worlds, one trial on three worlds, 20 s limit (CI).
    policy: evaluate this policy file instead of training one.
    worlds: the evaluation worlds (the seed: all 300 BARN worlds, train and test rows).
    trials: trials per world (seed: 40).
    time_limit: the protocol's time limit (None = applr-paper's 50 s).
    workers: evaluation processes (None = all cores).
    applr: the training (learners.applr.APPLRConfig: meta-environment, TD3, steps).
    """

    quick: bool = False
    policy: str | None = None
    worlds: str = "barn:all"
    trials: int = 40
    time_limit: float | None = None
    workers: int | None = None
    applr: APPLRConfig = field(default_factory=lambda: APPLRConfig(total_steps=40_000))

    @classmethod
    def preset(cls, quick: bool = False) -> APPLRExperimentConfig:
        if not quick:
            return cls()
        env = MetaEnvConfig(worlds="gen:0-1", period=1.0, progress_axis="y", collision_penalty=35.0,
                            episode=EpisodeConfig(time_limit=10.0))
        return cls(quick=True, worlds="barn:0,8,1", trials=1, time_limit=20.0,
                   applr=APPLRConfig(env=env, total_steps=200, learning_starts=50, batch_size=32,
                                     checkpoint_every=100, net_arch=(64, 64)))

    def check(self, barn_root=None) -> None:
        """Every input before any training: the policy file, the training and evaluation worlds, the budgets."""
        if self.policy is not None and not Path(self.policy).is_file():
            raise ConfigError(f"policy file {self.policy!r} not found; give an existing file or leave --policy out "
                              "to train one")
        if self.trials < 1 or self.applr.total_steps < 1:
            raise ConfigError(f"trials ({self.trials}) and applr.total_steps ({self.applr.total_steps}) must be >= 1")
        if self.policy is None:
            resolve_worlds(self.applr.env.worlds, barn_root)
        resolve_worlds(self.worlds, barn_root)


def run_applr_experiment(out: Path, cfg: APPLRExperimentConfig | None = None, barn_root=None) -> Path:
    """The experiment of the module docstring with the settings `cfg` (default: the full experiment)."""
    from appl.learners.applr import train_applr

    cfg = cfg or APPLRExperimentConfig()
    cfg.check(barn_root)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "config.json", run_record(cfg, {"seed": cfg.applr.seed}))
    policy = cfg.policy or str(train_applr(cfg.applr, out / "train", barn_root=barn_root))
    protocol = get_protocol("applr-paper")
    if cfg.time_limit is not None:
        protocol = dataclasses.replace(protocol, time_limit=cfg.time_limit)
    policies = [fixed_spec("default"), file_spec("applr", "neural", policy)]
    run = evaluate_or_set_aside(out / "eval", policies, protocol, worlds_spec=cfg.worlds, trials=cfg.trials,
                                workers=cfg.workers, barn_root=barn_root)
    report = write_report(run, baseline="default", gallery=0 if cfg.quick else 4, barn_root=barn_root)
    print(f"report: {report}")
    return report
