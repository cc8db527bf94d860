"""Nested configs: `--set section.field=value` overrides, checked before any work."""

import pytest

from appl.cli import main
from appl.config import ConfigError, apply_overrides, differences
from appl.experiments.appld import APPLDExperimentConfig
from appl.experiments.appli import APPLIExperimentConfig
from appl.experiments.applr import APPLRExperimentConfig


def test_overrides_reach_nested_fields_with_their_types():
    cfg = apply_overrides(APPLIExperimentConfig(), ["appli.cma.maxiter=7", "appli.epsilon_u=0.9", "barn=false",
                                                     "rules.reset_from=trigger", "appli.h=2,0.5", "barn_trials=none",
                                                     "barn_worlds=barn:0-9"])
    assert cfg.appli.cma.maxiter == 7 and isinstance(cfg.appli.cma.maxiter, int)
    assert cfg.appli.epsilon_u == 0.9 and cfg.barn is False and cfg.rules.reset_from == "trigger"
    assert cfg.appli.h == (2.0, 0.5) and cfg.barn_trials is None and cfg.barn_worlds == "barn:0-9"
    assert APPLIExperimentConfig().appli.cma.maxiter == 40  # the original is not changed
    assert differences(APPLIExperimentConfig(), cfg) == ["appli.cma.maxiter", "appli.epsilon_u", "appli.h", "barn",
                                                          "barn_worlds", "rules.reset_from"]


@pytest.mark.parametrize("item, message", [
    ("appli.cma.maxitr=3", "unknown key 'maxitr'; valid keys here: popsize, maxiter"),
    ("appli.cma=3", "'cma' is a section; set one of its fields"),
    ("appli.epsilon_u=high", "expected a number"),
    ("appli.cma.maxiter=2.5", "expected a whole number"),
    ("barn=maybe", "expected true or false"),
    ("rules.reset_from=later", "reset_from must be 'onset' or 'trigger'"),
    ("nothing", "expects section.field=value"),
])
def test_bad_overrides_are_one_line_errors(item, message):
    with pytest.raises(ConfigError, match=message):
        apply_overrides(APPLIExperimentConfig(), [item])


def test_quick_presets_are_what_ci_runs():
    assert APPLDExperimentConfig.preset(True).appld.cma.maxiter == 2
    assert APPLIExperimentConfig.preset(True).rules.max_interventions == 3
    q = APPLRExperimentConfig.preset(True)
    assert q.applr.total_steps == 200 and q.applr.env.episode.time_limit == 10.0 and q.trials == 1


def test_experiment_set_flag_is_checked_before_any_work(tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["experiment", "appld", "--quick", "--set", "appld.segmenter=pelt", "--out", str(out)]) == 2
    assert "appld.segmenter 'pelt': use champ or ruptures" in capsys.readouterr().err
    assert main(["experiment", "applr", "--quick", "--policy", str(tmp_path / "none.pt"), "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err
    assert not out.exists()


def test_a_field_added_after_a_config_was_saved_matches_only_at_its_default():
    import json

    from appl.config import flatten
    from appl.experiments.cycle import CycleConfig, quick_config

    cfg = quick_config(0)
    saved = json.loads(json.dumps(flatten(cfg), default=str))
    old = {k: v for k, v in saved.items() if not k.endswith("jackal.base")}  # written before the option existed
    assert len(old) < len(saved)
    assert differences(old, cfg, defaults=CycleConfig()) == []
    assert differences(old, cfg) != []  # without the defaults the new key counts as a change
    changed = quick_config(0)
    changed.applr2.env.episode.jackal.base = "skid-steer"
    assert any(k.endswith("jackal.base") for k in differences(old, changed, defaults=CycleConfig()))
