"""The cycle of learning: `appl learn` from recorded data, the policy history (lineage tree), `appl cycle`'s
folder rules, the Env. 1-4 courses, APPLR2's exploration schedule, and the quick cycle experiment (slow)."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from appl.cli import main
from appl.datasets.interaction import InteractionDataset, SegmentRecorder
from appl.experiments.cycle import SHIPPED_APPLR, CycleConfig, CycleError, open_cycle, quick_config
from appl.learners.applr2 import APPLR2Config
from appl.nav.params import APPL_SPACE
from appl.policies.history import policy_tree, render_tree
from appl.policies.lineage import LINEAGE_KEY, make_lineage, parent_record
from appl.policies.neural import NeuralPolicy, mlp
from appl.world.registry import resolve_worlds


def _dataset(path: Path, kind: str = "demonstration", n: int = 30) -> Path:
    rec = SegmentRecorder(kind, {"world": "course:env1", "type": "A"} if kind == "intervention" else
                          {"world": "course:env1"})
    for i in range(n):
        rec.add(0.05 * i, np.full(720, 2.0, dtype=np.float32), (0.1 * i, 0, 0), (0.5, 0), (0.5, 0.0), (5, 0))
    ds = InteractionDataset(path, laser={"beams": 720}, create=True)
    ds.append(rec.segment())
    return path


def _tiny_policy(path: Path, lineage: dict | None = None) -> Path:
    net = mlp(720 + 1 + APPL_SPACE.dim, (4,), APPL_SPACE.dim)
    meta = {} if lineage is None else {LINEAGE_KEY: lineage}
    return NeuralPolicy(net, APPL_SPACE, arch=(4,), meta=meta).save(path)


def test_learn_refuses_bad_input_in_one_line_before_any_work(tmp_path, capsys):
    data = _dataset(tmp_path / "d.appldata")
    cases = [
        (["learn", "appli", "--data", str(data), "--out", str(tmp_path / "a.pt")], "APPLI learns from intervention"),
        (["learn", "appld", "--data", str(data), "--out", str(tmp_path / "a.pt"), "--base", str(SHIPPED_APPLR)],
         "--set bc_space=appl8"),
        (["learn", "appld", "--data", str(data), "--out", str(tmp_path / "a.pt"), "--set", "cma.maxiterx=3"],
         "unknown key 'maxiterx'"),
        (["learn", "appld", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "a.pt")], "no dataset.json"),
        (["learn", "applr", "--data", str(data), "--out", str(tmp_path / "a.pt")], "appl train applr"),
        (["learn", "nope", "--data", str(data), "--out", str(tmp_path / "a.pt")], "unknown learner"),
    ]
    for argv, message in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (argv, err)
    assert not (tmp_path / "a.pt").exists()
    (tmp_path / "a.pt").write_bytes(b"keep")
    assert main(["learn", "appld", "--data", str(data), "--out", str(tmp_path / "a.pt")]) == 2
    assert "exists" in capsys.readouterr().err and (tmp_path / "a.pt").read_bytes() == b"keep"


def test_policy_history_is_a_tree_by_sha256_with_old_files_as_roots(tmp_path, capsys):
    pi = tmp_path / "Pi"
    pi.mkdir()
    shutil.copy(SHIPPED_APPLR, pi / "applr1.pt")  # written before lineage: a root
    child = _tiny_policy(pi / "appld-env2.pt", make_lineage(
        "appld", [{"kind": "demonstration", "sha256": "ab" * 32, "segments": 1, "path": None}],
        [parent_record(pi / "applr1.pt")], seed=3,
        evaluation={"mean_time": 10.0, "baseline_mean_time": 12.0, "baseline": "applr1.pt", "worlds": "course:env2",
                    "trials": 3, "p_value": 0.01}))
    _tiny_policy(pi / "applr2.pt", make_lineage("applr2", parents=[parent_record(pi / "applr1.pt"),
                                                                  parent_record(child)], seed=0))
    _tiny_policy(pi / "orphan.pt", make_lineage("appli", parents=[{"name": "gone", "sha256": "0" * 64}]))
    (pi / "broken.pt").write_bytes(b"not a policy")
    roots, nodes = policy_tree(pi)
    assert len(nodes) == 5
    assert {r.name for r in roots} == {"applr1", "orphan", "broken"}
    applr1 = next(r for r in roots if r.name == "applr1")
    assert sorted(c.name for c in applr1.children) == ["appld-env2", "applr2"]
    text = render_tree(pi)
    assert "(no lineage)" in text and "not in this folder" in text and "unreadable" in text
    assert "10.0 s vs applr1 12.0 s" in text and "seed 3" in text
    assert text.count("applr2  [applr2]") == 2  # under each of its two parents
    assert main(["policies", "list", str(pi)]) == 0
    assert "appld-env2" in capsys.readouterr().out
    assert main(["policies", "show", str(pi / "appld-env2.pt")]) == 0
    assert '"learner": "appld"' in capsys.readouterr().out
    assert main(["policies", "list", str(pi / "applr1.pt")]) == 2


def test_a_cycle_folder_of_another_configuration_is_refused(tmp_path):
    cfg = quick_config()
    open_cycle(tmp_path / "c", cfg)
    open_cycle(tmp_path / "c", cfg)  # the same configuration: resumable
    saved = json.loads((tmp_path / "c" / "config.json").read_text())
    with pytest.raises(CycleError, match=r"another configuration \(judge_trials\)"):
        open_cycle(tmp_path / "c", CycleConfig(**{**cfg.__dict__, "judge_trials": 5}))
    assert json.loads((tmp_path / "c" / "config.json").read_text()) == saved  # nothing overwritten
    import os
    import socket

    from appl.experiments.cycle import run_cycle

    (tmp_path / "c" / ".lock").write_text(f"{socket.gethostname()} {os.getpid()}")
    with pytest.raises(CycleError, match="in use by another cycle run"):
        run_cycle(tmp_path / "c", cfg)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x.txt").write_text("x")
    with pytest.raises(CycleError, match="not a cycle folder"):
        open_cycle(tmp_path / "other", cfg)
    with pytest.raises(CycleError, match="one modality per environment"):
        CycleConfig(modalities=("demonstration",)).check()
    with pytest.raises(CycleError, match="Theta 'appl8'"):
        CycleConfig(appld=CycleConfig().appld.__class__(bc_space="appld8")).check()


def test_env_courses_match_the_seed_descriptions():
    kinds = {k: resolve_worlds(f"course:env{k}")[0].meta["kinds"] for k in range(1, 5)}
    assert kinds[1] == ["open", "open"] and "gap" in kinds[2] and "squeeze" in kinds[3]
    assert set(kinds[4]) == {"field"}
    env3 = resolve_worlds("course:env3")[0]
    # the squeeze's extra-narrow part: 0.65 m wide, narrower than the corridor's 0.9 m
    widths = sorted({round(2 * abs(y), 3) for _, y in env3.meta["regions"][1]["polygon"] if abs(y) < 0.6})
    assert widths == [0.65, 0.9]


def test_applr2_exploration_probability_falls_from_one_to_zero():
    cfg = APPLR2Config(total_steps=101)
    p = [cfg.explore_probability(s) for s in range(101)]
    assert p[0] == 1.0 and p[-1] == 0.0 and np.all(np.diff(p) < 0)


@pytest.mark.slow
def test_quick_cycle_experiment_runs_every_stage_and_resumes(tmp_path):
    from appl.experiments.cycle import quick_experiment_config, run_cycle_experiment

    cfg = quick_experiment_config()
    cfg.barn_worlds = "gen:0-1"
    report = run_cycle_experiment(tmp_path / "x", cfg, workers=2)
    text = report.read_text()
    assert "## Table" in text and "Policy history" in text and "applr1" in text
    rec = json.loads((tmp_path / "x" / "cycle" / "cycle.json").read_text())
    assert [s["stage"] for s in rec["stages"]][0] == "00-applr1" and rec["stages"][-1]["stage"].endswith("applr2")
    for p in (tmp_path / "x" / "cycle" / "Pi").glob("*.pt"):
        blob = torch.load(p, weights_only=False)
        assert p.name == "applr1.pt" or LINEAGE_KEY in blob["meta"]
    # a rerun resumes: every stage is done, nothing is learned again
    mtimes = {p: p.stat().st_mtime for p in (tmp_path / "x" / "cycle" / "Pi").glob("*.pt")}
    run_cycle_experiment(tmp_path / "x", cfg, workers=2)
    assert {p: p.stat().st_mtime for p in mtimes} == mtimes
