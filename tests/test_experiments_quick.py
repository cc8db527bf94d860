"""The experiments' --quick forms run end to end (the full runs are the same code with real budgets)."""

import json

import pytest

from appl.cli import main


@pytest.mark.slow
@pytest.mark.parametrize("name", ["appld", "appli"])
def test_quick_experiment_writes_its_reports(name, tmp_path, capsys):
    assert main(["experiment", name, "--quick", "--workers", "1", "--out", str(tmp_path)]) == 0
    reports = list(tmp_path.rglob("report.md"))
    assert reports and all(r.stat().st_size > 500 for r in reports)
    if name == "appld":
        res = json.loads((tmp_path / "appld_experiment.json").read_text())
        assert {"default", "no-context", "appld", "demonstrator"} <= set(res["table"])
        # the region breakdown re-runs the harness's trials: each trial's parts add up to that trial's time
        for name in ("default", "no-context", "appld", "demonstrator"):
            part = res["seconds_per_region"][name]
            assert len(part["per_trial"]) == len(res["table"][name]["times"]) == 2
            for secs, outcome, t in zip(part["per_trial"], part["outcomes"], res["table"][name]["times"]):
                assert len(secs) == 2
                if outcome == "success":
                    assert abs(sum(secs) - t) < 0.15
            ok = [s for s, o in zip(part["per_trial"], part["outcomes"]) if o == "success"]
            if ok:
                assert part["mean"] == pytest.approx([sum(c) / len(ok) for c in zip(*ok)])
    else:
        from appl.datasets.interaction import InteractionDataset
        from appl.policies.library import ParameterLibraryPolicy

        # the watched stretches without intervention are kept with the interventions and used by the classifier
        data = InteractionDataset(tmp_path / "interactions" / "AB")
        kinds = [data.segment(i).kind for i in range(len(data))]
        assert "intervention" in kinds and "observation" in kinds
        meta = ParameterLibraryPolicy.load(tmp_path / "appli_AB.pt").meta
        assert 0.0 <= meta["classifier"]["none_confidence"] <= 1.0 and meta["config"]["observations"] is True
        res = json.loads((tmp_path / "appli_experiment.json").read_text())
        assert res["intervention_rules"]["reset_from"] == "onset"
        _appli_learns_again_only_when_the_interaction_data_change(tmp_path, capsys)


def _appli_learns_again_only_when_the_interaction_data_change(tmp_path, capsys) -> None:
    """After a first run in tmp_path: a second run reuses every library, another reset rule learns them again."""
    args = ["experiment", "appli", "--quick", "--workers", "1", "--no-barn", "--out", str(tmp_path)]
    capsys.readouterr()
    assert main(args) == 0  # the same people and settings: every library is reused
    out = capsys.readouterr().out
    # a variant whose simulated person never intervened learns no library (each run prints that it skipped it)
    skipped = out.count("never intervened; skipped")
    assert out.count("reusing") >= 3 - skipped and "learning again" not in out
    # the earlier reset rule gives other interventions: the libraries learned from them are learned again
    assert main(args + ["--reset-from", "trigger"]) == 0
    out = capsys.readouterr().out
    assert "was learned with other interaction data; learning again" in out
    res = json.loads((tmp_path / "appli_experiment.json").read_text())
    assert res["intervention_rules"]["reset_from"] == "trigger" and res["intervention_rules"]["lookback"] == 3.0


@pytest.mark.slow
def test_quick_applr_experiment_trains_and_evaluates(tmp_path, barn_dir):
    pytest.importorskip("stable_baselines3")
    # barn_dir: the real BARN when present, else a generated BARN-format fixture (tests/conftest.py)
    assert main(["experiment", "applr", "--quick", "--workers", "1", "--barn", str(barn_dir),
                 "--out", str(tmp_path)]) == 0
    assert (tmp_path / "train" / "policy.pt").exists() and (tmp_path / "eval" / "report.md").exists()


@pytest.mark.slow
def test_main_job_quick(tmp_path, capsys):
    assert main(["demo", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "default" in out and "appld-open-space" in out and (tmp_path / "report.md").exists()


def test_appli_experiment_rejects_a_confident_share_outside_0_1(tmp_path, capsys):
    assert main(["experiment", "appli", "--quick", "--confident-share", "1.5", "--out", str(tmp_path)]) == 2
    assert "--confident-share: confident_share must be in [0, 1] (got 1.5)" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # rejected before any work


def test_experiment_refuses_a_cma_budget_below_one_generation(tmp_path, capsys):
    assert main(["experiment", "appld", "--cma-iters", "0", "--out", str(tmp_path / "x")]) == 2
    assert "--cma-iters 0: give at least 1" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # refused before any work


def test_appli_experiment_rejects_a_bad_barn_spec_before_learning(tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["experiment", "appli", "--quick", "--barn-worlds", "barn:0,3,...,297", "--out", str(out)]) == 2
    assert "unknown world spec 'barn:0,3,...,297'" in capsys.readouterr().err
    assert not any(out.rglob("*.pt")) and not (out / "interactions").exists()  # refused before any work
