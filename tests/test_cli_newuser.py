"""A new user's first commands: bad output paths, pipes, `python -m appl` (one line each, no lost work)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from appl.cli import main

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _one_line_error(capsys, *words: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    return err


@pytest.mark.parametrize("argv", [
    ["run", "gen:seed=1"],
    ["evaluate", "--worlds", "gen:seed=1", "--trials", "1", "--workers", "1"],
    ["demo", "--quick", "--workers", "1"],
    ["train", "applr", "--worlds", "gen:seed=1", "--steps", "10"],
    ["record", "gen:seed=1", "--driver", "teleop"],
])
def test_an_out_that_is_a_file_is_refused_before_any_work(argv, tmp_path, capsys, monkeypatch):
    import appl.episode.runner as runner

    def no_work(*a, **k):  # any simulation would be work lost when the output fails afterwards
        raise AssertionError("simulated before checking --out")

    monkeypatch.setattr(runner, "run_episode", no_work)
    f = tmp_path / "f"
    f.write_text("x")
    assert main(argv + ["--out", str(f)]) == 2
    _one_line_error(capsys, "this is a file, not a folder")
    under = f / "sub"
    assert main(argv + ["--out", str(under)]) == 2
    _one_line_error(capsys, "cannot create the folder", "is a file")


def test_params_export_to_a_folder_or_under_a_file(tmp_path, capsys):
    d = tmp_path / "d"
    d.mkdir()
    assert main(["params", "export", "--out", str(d)]) == 2
    _one_line_error(capsys, "this is a folder; give a file name")
    (tmp_path / "f").write_text("x")
    assert main(["params", "export", "--out", str(tmp_path / "f" / "p.yaml")]) == 2
    _one_line_error(capsys, "is a file")
    assert main(["params", "export", "--out", str(tmp_path / "new" / "p.yaml")]) == 0
    assert (tmp_path / "new" / "p.yaml").read_text().startswith("TrajectoryPlannerROS") or \
        (tmp_path / "new" / "p.yaml").stat().st_size > 50


def test_worlds_save_to_a_folder_is_one_line(tmp_path, capsys):
    assert main(["worlds", "save", "gen:seed=1", str(tmp_path)]) == 2
    _one_line_error(capsys, "this is a folder")


def test_a_closed_pipe_ends_quietly_and_python_dash_m_appl_is_the_command():
    # `appl worlds list ... | head -1` once head has left: every write meets a closed pipe
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        p = subprocess.run([sys.executable, "-m", "appl", "worlds", "list", "gen:seed=1"], stdout=write_end,
                           stderr=subprocess.PIPE, env=_env(), timeout=60)
    finally:
        os.close(write_end)
    err = p.stderr.decode()
    assert "Traceback" not in err and "BrokenPipe" not in err and p.returncode == 141, err
    # (that ran `python -m appl`, the command itself)
    out = subprocess.run([sys.executable, "-m", "appl", "--help"], capture_output=True, text=True, env=_env(),
                         timeout=60)
    assert out.returncode == 0 and "usage: appl" in out.stdout


def test_gen_specs_read_like_barn_specs(capsys):
    import warnings

    from appl.world.registry import GenSpecWarning, resolve_worlds, world_spec

    assert [w.name for w in resolve_worlds("gen:3-5")] == ["gen:3", "gen:4", "gen:5"]  # like barn:3-5
    assert [w.name for w in resolve_worlds("gen:0-1,7-7")] == ["gen:0", "gen:1", "gen:7"]
    # the older count form still works, and says the new form
    with pytest.warns(GenSpecWarning, match=r"write gen:0-2$"):
        assert [w.name for w in resolve_worlds("gen:3")] == ["gen:0", "gen:1", "gen:2"]
    with pytest.warns(GenSpecWarning, match=r"write gen:100-101,fill=0.25@applr"):
        resolve_worlds("gen:2,fill=0.25,seed0=100@applr")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        w = resolve_worlds("gen:5-5,fill=0.25@applr")[0]
    assert [x.circles.tolist() for x in resolve_worlds(world_spec(w))] == [w.circles.tolist()]
    # `appl run` on several worlds suggests one it can run, not a BARN world a new user may not have
    assert main(["run", "gen:2-4"]) == 2
    err = _one_line_error(capsys, "gives 3", "gen:seed=2")
    assert "barn:" not in err


def test_parameter_input_errors_are_one_line_and_nothing_is_rounded_silently(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("max_vel_x: [1, 2\nfoo: 3\n")
    assert main(["params", "export", "--params", str(bad)]) == 2
    _one_line_error(capsys, "not valid YAML/JSON", "line 2")
    half = tmp_path / "half.yaml"
    half.write_text("vx_samples: 4.5\n")
    assert main(["params", "export", "--params", str(half)]) == 2
    _one_line_error(capsys, "vx_samples is a whole number", "give 4 or 5")
    assert main(["params", "export", "--set", "vx_samples=4.5"]) == 2
    _one_line_error(capsys, "vx_samples is a whole number")
    from appl.policies.registry import PolicyError, parse_policy_arg

    with pytest.raises(PolicyError, match="vx_samples is a whole number"):
        parse_policy_arg("fast:vx_samples=4.5")
    assert main(["params", "export", "--set", "vx_samples=5"]) == 0


def test_every_option_has_help_and_the_demo_help_counts_its_policies():
    from appl.cli import build_parser
    from appl.demo import demo_policies

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    parsers = dict(sub.choices)
    experiments = next(a for a in parsers["experiment"]._actions if a.dest == "name")
    parsers.update({f"experiment {n}": p for n, p in experiments.choices.items()})
    missing = [f"{name} {' / '.join(a.option_strings) or a.dest}" for name, p in parsers.items()
               for a in p._actions if a.dest not in ("help", "name") and not a.help]
    assert not missing, missing
    demo_help = sub.choices["demo"].description or next(a.help for a in sub._choices_actions if a.dest == "demo")
    assert "two" not in demo_help and "APPLD" in demo_help and "APPLR" in demo_help
    assert {p.name for p in demo_policies()} <= {"default", "appld-open-space", "applr"}


def test_params_show_gives_units(capsys):
    assert main(["params", "show"]) == 0
    lines = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines()[1:]}
    assert " m/s " in lines["max_vel_x"] and " rad/s " in lines["max_vel_theta"]
    assert " m " in lines["inflation_radius"] and " count " in lines["vx_samples"]


def test_the_resume_refusal_says_what_changed():
    from appl.eval.runner import _differences
    from appl.policies.registry import parse_policy_arg

    def ident(*specs):
        return {"policies": sorted(({"name": s.name, "kind": s.kind, "data": s.data} for s in specs),
                                   key=lambda p: p["name"])}

    old = ident(parse_policy_arg("default"), parse_policy_arg("fast:max_vel_x=1.5"))
    new = ident(parse_policy_arg("default"), parse_policy_arg("fast:max_vel_x=1.8"))
    msg = _differences(old, new)
    assert "fast: " in msg and "theta" in msg and "default" not in msg  # not "['default','fast'] -> [...]"
    more = ident(parse_policy_arg("default"), parse_policy_arg("fast:max_vel_x=1.5"),
                 parse_policy_arg("slow:max_vel_x=0.3"))
    assert "slow added" in _differences(old, more)
