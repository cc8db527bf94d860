"""Evaluation harness: protocols, policy specs, statistics against hand computations, resume after a kill,
serial = parallel = Ray rows, reports and the CLI commands. Tiny protocols keep it fast (2 generated worlds, 6 s)."""

import argparse
import dataclasses
import json
import math
import shutil
import sys

import numpy as np
import pytest
from scipy import stats as sps

from appl.cli.evaluate import add as add_eval_commands
from appl.eval import (
    COLUMNS,
    EvalError,
    PolicySpec,
    barn_score,
    build_policy,
    episode_config,
    evaluate,
    get_protocol,
    normalised_times,
    parse_policy_arg,
    read_rows,
    register_policy_kind,
    relative_improvement,
    trial_seed,
    trial_time,
    welch,
    worse_matrix,
)
from appl.eval import runner as eval_runner
from appl.eval.protocols import worlds_for
from appl.eval.report import compare_runs, write_report
from appl.policies.base import FixedPolicy
from appl.policies.registry import PolicyError

TINY = dataclasses.replace(get_protocol("applr-paper"), name="tiny", worlds="gen:0-1@applr", time_limit=6.0,
                           failure_penalty=4.0, trials=2, description="test protocol")
POLICIES = ["default", "fast:max_vel_x=1.5,max_vel_theta=2.5"]


def key(r):
    return (r["policy"], r["world_index"], r["trial"])


def comparable(rows):
    """Rows without the wall time, in task order."""
    return [{c: v for c, v in r.items() if c != "wall_time"} for r in sorted(rows, key=key)]


def run_tiny(out, **kw):
    kw.setdefault("workers", 1)
    return evaluate([parse_policy_arg(p) for p in POLICIES], TINY, out_dir=out, progress=False, **kw)


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory):
    return run_tiny(tmp_path_factory.mktemp("clean") / "run")


@pytest.fixture(scope="module")
def clean_rows(clean_run):
    return read_rows(clean_run / "rows.csv").rows


# ---------------------------------------------------------------------------------------------- protocols
def test_protocol_registry_and_rules():
    with pytest.raises(EvalError, match="unknown protocol 'nope'.*barn-challenge.*applr-paper.*physical-course"):
        get_protocol("nope")
    applr = get_protocol("applr-paper")
    assert (applr.time_limit, applr.failure_penalty, applr.success_y, applr.start_goal) == (50.0, 20.0, 10.0, "applr")
    assert trial_time({"outcome": "success", "time": 31.5}, applr) == 31.5
    assert trial_time({"outcome": "collision", "time": 3.0}, applr) == 70.0
    assert trial_time({"outcome": "timeout", "time": 50.0}, get_protocol("physical-course")) == 200.0
    assert trial_time({"outcome": "collision", "time": 7.0}, get_protocol("barn-challenge")) == 7.0  # raw time
    cfg = episode_config(applr)
    assert (cfg.time_limit, cfg.success_y, cfg.goal_radius) == (50.0, 10.0, 1.0)
    # score = OT / clip(AT, 2 OT, 8 OT)
    assert barn_score(True, 8.0, 5.0) == pytest.approx(0.5)
    assert barn_score(True, 20.0, 5.0) == pytest.approx(0.25)
    assert barn_score(True, 90.0, 5.0) == pytest.approx(5.0 / 40.0)
    assert barn_score(False, 20.0, 5.0) == 0.0
    assert worlds_for(applr, "barn:test") == "barn:test@applr"
    assert worlds_for(get_protocol("barn-challenge"), "gen:0-2") == "gen:0-2"
    with pytest.raises(EvalError, match="@challenge.*applr-paper"):
        worlds_for(applr, "barn:test@challenge")
    with pytest.raises(EvalError, match="trials"):
        dataclasses.replace(applr, trials=0)


def test_trial_seed_is_policy_free_and_stable():
    s = trial_seed(0, "barn:12", 3)
    assert s == trial_seed(0, "barn:12", 3) and 0 <= s < 2**32
    assert len({trial_seed(0, "barn:12", t) for t in range(50)}) == 50
    assert trial_seed(1, "barn:12", 3) != s and trial_seed(0, "barn:13", 3) != s


# ---------------------------------------------------------------------------------------------- policy specs
def test_policy_syntax(tmp_path):
    d = parse_policy_arg("default")
    assert d.name == "default" and d.kind == "fixed" and d.data["theta"][0] == 0.5
    f = parse_policy_arg("fast:max_vel_x=1.5,max_vel_theta=2")
    assert f.name == "fast" and f.data["theta"][:2] == [1.5, 2.0]
    (tmp_path / "tuned.yaml").write_text("max_vel_x: 1.2\ninflation_radius: 0.2\n")
    t = parse_policy_arg(f"mine={tmp_path / 'tuned.yaml'}:vx_samples=10")
    assert t.name == "mine" and t.data["params"]["max_vel_x"] == 1.2 and t.data["params"]["vx_samples"] == 10
    assert parse_policy_arg(str(tmp_path / "tuned.yaml")).name == "tuned"
    assert parse_policy_arg("x=fixed:max_vel_x=0.9").data["theta"][0] == 0.9
    pol = build_policy(f)
    assert isinstance(pol, FixedPolicy) and pol.theta[0] == 1.5
    import pickle

    assert pickle.loads(pickle.dumps(f)) == f
    (tmp_path / "bad.yaml").write_text("max_vel_x: fast\n")
    bad = [("x=" + str(tmp_path / "bad.yaml"), "must be a number"), ("x=missing.yaml", "not found"),
           ("x=champ:lib.pt", "unknown policy kind 'champ'"), ("x=neural:nowhere.pt", "not found"),
           ("fast:warp=2", "unknown parameter 'warp'"),
           ("fast:max_vel_x=9", "out of bounds"), ("fast:max_vel_x=abc", "not a number"), ("??", "cannot read")]
    for arg, msg in bad:
        with pytest.raises(PolicyError, match=msg):
            parse_policy_arg(arg)
    with pytest.raises(PolicyError, match="unknown kind 'nope'"):
        build_policy(PolicySpec("p", "nope", {}))
    with pytest.raises(PolicyError, match="cannot import 'appl.no_such_module'"):
        build_policy(PolicySpec("p", "nope", {}, module="appl.no_such_module"))


def test_register_policy_kind(tmp_path):
    built = []

    def builder(spec):
        built.append(spec.data["path"])
        return FixedPolicy(name=spec.name)

    register_policy_kind("testkind", builder, help="a test kind")
    (tmp_path / "w.bin").write_bytes(b"x")
    spec = parse_policy_arg(f"learned=testkind:{tmp_path / 'w.bin'}")
    assert spec.kind == "testkind" and spec.data["path"].endswith("w.bin") and spec.module == __name__
    assert PolicySpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
    build_policy(spec)
    assert built == [spec.data["path"]]
    with pytest.raises(PolicyError, match="not found"):
        parse_policy_arg("learned=testkind:/nonexistent/file.bin")


def test_a_changed_policy_file_is_another_policy(tmp_path, capsys):
    """A relearned policy file must not resume the rows of the old one (specs carry the file's sha256)."""
    from appl.demo import SHIPPED_APPLR
    from appl.eval.protocols import RunMismatchError
    from appl.eval.runner import evaluate_or_set_aside

    register_policy_kind("testkind", lambda spec: FixedPolicy(name=spec.name), help="a test kind")
    weights = tmp_path / "w.bin"
    weights.write_bytes(b"first")
    one = dataclasses.replace(TINY, worlds="gen:seed=0@applr", trials=1, time_limit=2.0)
    run = tmp_path / "run"
    evaluate([parse_policy_arg(f"learned=testkind:{weights}")], one, out_dir=run, workers=1, progress=False)
    weights.write_bytes(b"relearned")
    again = [parse_policy_arg(f"learned=testkind:{weights}")]
    with pytest.raises(RunMismatchError, match=r"different evaluation \(policies \(learned: .*sha256.* changed\)"):
        evaluate(again, one, out_dir=run, workers=1, progress=False)
    # experiments set the outdated run aside and evaluate anew
    evaluate_or_set_aside(run, again, one, workers=1, progress=False)
    assert "moving" in capsys.readouterr().out
    assert len(read_rows(run / "rows.csv").rows) == 1 and len(read_rows(tmp_path / "run.old" / "rows.csv").rows) == 1
    saved = json.loads((run / "config.json").read_text())["policies"][0]["data"]
    assert saved["sha256"] == again[0].data["sha256"]
    # an earlier set-aside run is kept, never replaced; other differences (here the trials) are the caller's
    weights.write_bytes(b"relearned twice")
    evaluate_or_set_aside(run, [parse_policy_arg(f"learned=testkind:{weights}")], one, workers=1, progress=False)
    assert (tmp_path / "run.old" / "rows.csv").exists() and (tmp_path / "run.old.1" / "rows.csv").exists()
    with pytest.raises(RunMismatchError, match="trials"):
        evaluate_or_set_aside(run, [parse_policy_arg(f"learned=testkind:{weights}")], one, trials=2, workers=1,
                              progress=False)
    assert not (tmp_path / "run.old.2").exists()
    # a file that changes while an evaluation runs is refused when a worker loads it
    copy = tmp_path / "applr.pt"
    shutil.copy(SHIPPED_APPLR, copy)
    spec = parse_policy_arg(f"n=neural:{copy}")
    build_policy(spec)
    with copy.open("ab") as f:
        f.write(b"\0")
    with pytest.raises(PolicyError, match="changed after the evaluation started"):
        build_policy(spec)


# ---------------------------------------------------------------------------------------------- statistics
def test_welch_against_hand_formula():
    a, b = [1.0, 2.0, 3.0, 4.0], [2.0, 4.0, 6.0, 9.0, 10.0]
    ma, mb = np.mean(a), np.mean(b)
    va, vb = np.var(a, ddof=1) / 4, np.var(b, ddof=1) / 5
    t_hand = (ma - mb) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / 3 + vb**2 / 4)
    p_hand = 2 * sps.t.sf(abs(t_hand), df)
    t, p = welch(a, b)
    assert t == pytest.approx(t_hand, rel=1e-12) and p == pytest.approx(p_hand, rel=1e-10)
    ref = sps.ttest_ind(a, b, equal_var=False)
    assert (t, p) == pytest.approx((ref.statistic, ref.pvalue), rel=1e-10)
    assert welch([3.0, 3.0, 3.0], [3.0, 3.0]) == (0.0, 1.0)  # identical constant samples
    assert all(math.isnan(v) for v in welch([1.0], [2.0, 3.0]))  # n < 2: no variance estimate
    assert welch([1.0, 1.0], [2.0, 2.0]) == (-math.inf, 0.0)  # constant, different: no noise at all


def _rows(table):
    """table: policy -> list over worlds of trial-time lists."""
    rows = []
    for p, worlds in table.items():
        for w, times in enumerate(worlds):
            for t, v in enumerate(times):
                rows.append({"policy": p, "world": f"w{w}", "world_index": w, "trial": t, "seed": t,
                             "outcome": "success", "time": v, "trial_time": v, "path_length": 1.0,
                             "recoveries": 0, "score": 0.1, "wall_time": 0.1})
    return rows


def test_worse_matrix_synthetic():
    noise = np.array([0.0, 1.0, 2.0])
    base = [10 + noise] * 4
    a = [base[0] + 5, base[1] + 5, base[2] + 0.1, base[3]]  # much slower in worlds 0, 1; n.s. in 2; equal in 3
    c = [base[0], base[1], base[2], base[3] - 5]  # much faster in world 3 only
    rows = _rows({"A": [list(x) for x in a], "B": [list(x) for x in base], "C": [list(x) for x in c]})
    wm = worse_matrix(rows)
    pc = wm["percent"]
    assert wm["policies"] == ["A", "B", "C"] and wm["note"] == ""
    assert pc["A"]["B"] == 50.0 and pc["B"]["A"] == 0.0
    assert pc["A"]["C"] == 75.0 and pc["B"]["C"] == 25.0
    assert pc["C"]["A"] == 0.0 and pc["C"]["B"] == 0.0 and pc["A"]["A"] == 0.0
    # 1 trial: the same rule as the better/worse counts (the sign of the difference, stated in the note)
    one_rows = _rows({"A": [[20.0], [5.0]], "B": [[10.0], [6.0]]})
    one = worse_matrix(one_rows)
    assert one["percent"]["A"]["B"] == 50.0 and one["percent"]["B"]["A"] == 50.0 and "1 trial" in one["note"]
    r = relative_improvement(one_rows, "A", "B")
    assert one["count"]["A"]["B"] == r["worse"] and one["count"]["B"]["A"] == r["better"] and r["note"] in one["note"]


def test_normalised_times():
    rows = _rows({"base": [[10.0], [20.0]], "m": [[5.0], [30.0]]})
    nt = normalised_times(rows, "base")
    assert nt["base"]["mean"] == 1.0
    assert nt["m"]["mean"] == pytest.approx(1.0)  # ratios 0.5 and 1.5
    assert nt["m"]["std"] == pytest.approx(math.sqrt(0.5))
    assert nt["m"]["se"] == pytest.approx(0.5)
    with pytest.raises(EvalError, match="baseline 'zz'"):
        normalised_times(rows, "zz")


def test_relative_improvement():
    one = _rows({"dwa": [[20.0], [30.0], [40.0]], "applr": [[10.0], [30.0], [35.0]]})
    r = relative_improvement(one, "applr", "dwa")
    assert (r["baseline_time"], r["method_time"], r["improvement"]) == pytest.approx((30.0, 25.0, 5.0))
    assert r["relative"] == pytest.approx(5.0 / 30.0)
    assert r["p_value"] == pytest.approx(sps.ttest_rel([10, 30, 35], [20, 30, 40]).pvalue)
    assert (r["better"], r["worse"], r["per_world_test"]) == (2, 0, "means")
    assert "no per-world t-test is possible" in r["note"] and r["better_pct"] == pytest.approx(200 / 3)
    noise = [0.0, 0.5, 1.0]
    many = _rows({"dwa": [[20 + e for e in noise], [30 + e for e in noise], [40 + e for e in noise]],
                  "applr": [[10 + e for e in noise], [30.2 + e for e in noise], [48 + e for e in noise]]})
    r = relative_improvement(many, "applr", "dwa")
    assert (r["better"], r["worse"], r["per_world_test"], r["note"]) == (1, 1, "welch", "")


# ---------------------------------------------------------------------------------------------- runs
def test_run_files_and_rows(clean_run, clean_rows):
    assert len(clean_rows) == 2 * 2 * 2
    cfg = json.loads((clean_run / "config.json").read_text())
    assert cfg["protocol"]["name"] == "tiny" and cfg["worlds"] == ["gen:0", "gen:1"] and cfg["trials"] == 2
    assert cfg["policies"][1]["data"]["theta"][0] == 1.5 and "versions" in cfg["record"]
    assert (clean_run / "rows.csv").read_text().splitlines()[0] == ",".join(COLUMNS)
    summary = json.loads((clean_run / "summary.json").read_text())
    assert summary["run"]["complete"] and summary["baseline"] == "default"
    by = {key(r): r for r in clean_rows}
    for r in clean_rows:  # common random numbers: the seed does not depend on the policy
        assert r["seed"] == by[("default", r["world_index"], r["trial"])]["seed"]
        assert r["seed"] == trial_seed(TINY.seed, r["world"], r["trial"])
        assert r["trial_time"] == (r["time"] if r["outcome"] == "success" else 10.0)
    assert not (clean_run / ".lock").exists()


def test_parallel_rows_equal_serial(clean_rows, tmp_path):
    par = run_tiny(tmp_path / "par", workers=2)
    assert comparable(read_rows(par / "rows.csv").rows) == comparable(clean_rows)


def test_resume_after_interruption(clean_run, clean_rows, tmp_path, monkeypatch):
    run = tmp_path / "resumed"
    shutil.copytree(clean_run, run)
    lines = (run / "rows.csv").read_text().splitlines(keepends=True)
    kept = lines[:4]  # header + 3 rows
    (run / "rows.csv").write_text("".join(kept) + "fast,gen:1,1,0,2315")  # a kill mid-write
    calls = []
    real = eval_runner.execute_task

    def counting(ctx, task):
        calls.append(task)
        return real(ctx, task)

    monkeypatch.setattr(eval_runner, "execute_task", counting)
    run_tiny(run)
    assert len(calls) == 8 - 3  # only the missing trials ran
    rf = read_rows(run / "rows.csv")
    assert not rf.partial_tail
    assert comparable(rf.rows) == comparable(clean_rows)
    assert rf.rows[:3] == read_rows(clean_run / "rows.csv").rows[:3]  # saved rows untouched (same wall times)
    calls.clear()
    run_tiny(run)
    assert calls == []  # a finished run recomputes nothing


def test_resume_refuses_other_config(clean_run, tmp_path):
    run = tmp_path / "other"
    shutil.copytree(clean_run, run)
    with pytest.raises(EvalError, match=r"different evaluation \(protocol .*trials.*--no-resume"):
        run_tiny(run, trials=3)
    with pytest.raises(EvalError, match="different evaluation.*policies"):
        evaluate([parse_policy_arg("default")], TINY, out_dir=run, workers=1, progress=False)
    one = dataclasses.replace(TINY, worlds="gen:seed=0@applr", trials=1, time_limit=2.0)
    evaluate([parse_policy_arg("default")], one, out_dir=run, workers=1, progress=False, resume=False)
    assert len(read_rows(run / "rows.csv").rows) == 1 and not (run / "report.md").exists()


def test_bad_inputs(tmp_path):
    pols = [parse_policy_arg("default")]
    with pytest.raises(EvalError, match="given twice"):
        evaluate(pols * 2, TINY, out_dir=tmp_path / "x", progress=False)
    with pytest.raises(EvalError, match="unknown backend"):
        evaluate(pols, TINY, out_dir=tmp_path / "x", backend="slurm", progress=False)
    with pytest.raises(EvalError, match="does not fit world course:appld"):
        evaluate(pols, dataclasses.replace(TINY, worlds="course:appld"), out_dir=tmp_path / "x", progress=False)
    with pytest.raises(EvalError, match="unknown protocol"):
        evaluate(pols, "nope", out_dir=tmp_path / "x", progress=False)


def test_missing_ray_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` fail
    with pytest.raises(EvalError, match=r"pip install 'appl\[distributed\]'"):
        eval_runner._require_ray()


def test_corrupt_rows_csv(clean_run, tmp_path):
    good = (clean_run / "rows.csv").read_text().splitlines()
    path = tmp_path / "rows.csv"
    fields = good[2].split(",")
    fields[6] = "abc"
    path.write_text("\n".join(good[:2] + [",".join(fields)]) + "\n")
    with pytest.raises(EvalError, match=r"rows\.csv, line 3: column 'time' must be a finite number, got 'abc'"):
        read_rows(path)
    path.write_text("policy,world\n")
    with pytest.raises(EvalError, match="line 1: missing column"):
        read_rows(path)
    path.write_text("")
    with pytest.raises(EvalError, match="is empty"):
        read_rows(path)
    run = tmp_path / "run"
    shutil.copytree(clean_run, run)
    (run / "rows.csv").write_text("\n".join(good[:3] + ["default,gen:0,0"]) + "\n")
    with pytest.raises(EvalError, match="line 4: 3 fields, expected 12"):
        write_report(run)
    with pytest.raises(EvalError, match="line 4"):
        run_tiny(run)  # resume refuses too, instead of appending to a broken file


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.xdist_group("ray")  # one local Ray cluster at a time
def test_ray_rows_equal_local(clean_rows, tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    try:
        out = run_tiny(tmp_path / "ray", backend="ray")
    finally:
        ray.shutdown()
    assert comparable(read_rows(out / "rows.csv").rows) == comparable(clean_rows)


# ---------------------------------------------------------------------------------------------- reports, CLI
def test_report_files(clean_run, tmp_path):
    run = tmp_path / "rep"
    shutil.copytree(clean_run, run)
    md = write_report(run, gallery=1)
    text = md.read_text()
    for part in ("# Evaluation: tiny", "## Outcomes", "Normalised traversal time", "significantly worse",
                 "Improvement over default", "p-value", "Gallery"):
        assert part in text
    for f in ("summary.json", "normalised_time.png", "per_world_difference.png", "per_world.csv"):
        assert (run / f).stat().st_size > 0
    summary = json.loads((run / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert len(summary["gallery"]) == 1 and summary["gallery"][0]["reproduced"]  # deterministic re-run
    assert (run / summary["gallery"][0]["file"]).stat().st_size > 0
    with pytest.raises(EvalError, match="baseline 'nobody'"):
        write_report(run, baseline="nobody", gallery=0)


def test_compare_runs(clean_run, tmp_path):
    text = compare_runs(clean_run, clean_run, echo=False)
    assert "A:default" in text and "B:fast" in text and "B vs A" in text
    other = evaluate([parse_policy_arg("default")], dataclasses.replace(TINY, worlds="gen:seed=0@applr", trials=1,
                                                                        time_limit=2.0),
                     out_dir=tmp_path / "one", workers=1, progress=False)
    with pytest.raises(EvalError, match="different worlds"):
        compare_runs(clean_run, other, echo=False)


def _cli(argv):
    p = argparse.ArgumentParser(prog="appl")
    add_eval_commands(p.add_subparsers(dest="command"))
    args = p.parse_args(argv)
    return args.func(args)


def test_cli_commands(tmp_path, capsys, clean_run):
    out = tmp_path / "cli"
    rc = _cli(["evaluate", "--protocol", "physical-course", "--worlds", "course:appld", "--trials", "1",
               "--time-limit", "3", "--workers", "1", "--policy", "default", "--policy", "fast:max_vel_x=1.2",
               "--out", str(out), "--quiet", "--gallery", "0"])
    assert rc == 0 and (out / "report.md").exists()
    assert "mean trial time" in capsys.readouterr().out
    assert _cli(["report", str(out), "--gallery", "0"]) == 0
    assert _cli(["compare", str(out), str(out)]) == 0
    assert _cli(["evaluate", "--protocol", "nope"]) == 2
    assert "known protocols: barn-challenge" in capsys.readouterr().err
    assert _cli(["compare", str(out), str(clean_run)]) == 2
    assert "different worlds" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        _cli(["evaluate", "--trials", "0"])
