"""Reports of an evaluation folder: summary.json, report.md, per_world.csv, figures (headless Agg) and a gallery
of the worst worlds, re-run deterministically from the saved seed and policy. `compare_runs` puts two folders
side by side."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from appl.eval.protocols import EvalError, Protocol, apply_start_goal, episode_config
from appl.eval.runner import SEED_RULE, load_config, read_rows, write_parquet
from appl.eval.stats import (
    default_baseline,
    per_world_difference,
    policy_times,
    relative_improvement,
    summarize,
    welch,
)
from appl.meta import write_json_atomic, write_text_atomic
from appl.policies.registry import PolicySpec, build_policy

COLOURS = {"better": "tab:green", "worse": "tab:red", "n.s.": "0.6"}


def _f(x: Any, nd: int = 2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{nd}f}"


def _p(x: Any) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{x:.2g}" if x >= 1e-3 else f"{x:.1e}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _dedupe(rows: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], int]:
    """Keep the first row of each (policy, world, trial); runs never write twice, but a hand-merged file might."""
    seen: set[tuple[str, int, int]] = set()
    out = []
    for r in rows:
        k = (r["policy"], r["world_index"], r["trial"])
        if k not in seen:
            seen.add(k)
            out.append(r)
    return out, len(rows) - len(out)


def course_table(run_dir: str | Path, names: list[str]) -> tuple[dict[str, dict], dict[str, list[float]]]:
    """The seed's course tables: per policy the mean and std of the trial times, the trial count and the Welch
    p-value against "default"; also the trial times themselves, for further tests."""
    times = policy_times(load_run(run_dir)[1])
    table = {}
    for n in names:
        t = times[n]
        _, p = welch(t, times["default"]) if n != "default" else (None, None)
        table[n] = {"mean": float(np.mean(t)), "std": float(np.std(t, ddof=1)) if len(t) > 1 else 0.0,
                    "trials": len(t), "p_vs_default": p}
    return table, times


def load_run(run_dir: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]], list[str]]:
    """config, validated rows (duplicates dropped) and notes about the file."""
    run = Path(run_dir)
    cfg = load_config(run)
    rf = read_rows(run / "rows.csv")
    notes = []
    if rf.partial_tail:
        notes.append("rows.csv ends in a partial line (an interrupted write); it was ignored")
    rows, dups = _dedupe(rf.rows)
    if dups:
        notes.append(f"{dups} duplicate row(s) ignored (the first row of each trial counts)")
    if not rows:
        raise EvalError(f"{rf.path} has a header but no rows yet; run or resume the evaluation first")
    return cfg, rows, notes


# ---------------------------------------------------------------------------------------------- figures
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path, dpi: int) -> Path:
    from appl.episode.render import _atomic_savefig

    _atomic_savefig(fig, path, dpi)
    return path


def plot_normalised(summary: dict[str, Any], path: Path, dpi: int = 110) -> Path:
    plt = _plt()
    pols = summary["policies"]
    nt = summary["normalised_time"]
    means = [nt[p]["mean"] if nt[p]["mean"] is not None else math.nan for p in pols]
    errs = [nt[p]["std"] if nt[p]["std"] is not None else 0.0 for p in pols]
    fig, ax = plt.subplots(figsize=(max(4.0, 1.1 * len(pols) + 2), 3.6))
    ax.bar(range(len(pols)), means, yerr=errs, capsize=4, color=["0.6" if p == summary["baseline"] else "tab:blue"
                                                                  for p in pols])
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xticks(range(len(pols)), pols, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel(f"trial time / {summary['baseline']}'s")
    ax.set_title("Normalised traversal time\n(mean over worlds; error bars: std)", fontsize=9)
    fig.tight_layout()
    return _save(fig, path, dpi)


#: worlds up to which every bar of the per-world difference figure is labelled with its world (beyond: every k-th)
LABELLED_WORLDS = 60


def plot_differences(diffs: dict[str, dict[str, Any]], baseline: str, path: Path, dpi: int = 110,
                     alpha: float = 0.05) -> Path:
    """Per-world difference of each method's mean trial time from the baseline's, one bar per world (sorted,
    labelled with the world's name), coloured by the significance at `alpha`."""
    plt = _plt()
    from matplotlib.patches import Patch
    n_max = max((len(d["worlds"]) for d in diffs.values()), default=0)
    width = min(24.0, max(7.5, 0.16 * min(n_max, LABELLED_WORLDS) + 2))
    fig, axes = plt.subplots(len(diffs), 1, figsize=(width, 3.4 * len(diffs)), squeeze=False, layout="constrained")
    for ax, (m, d) in zip(axes[:, 0], diffs.items()):
        ws = sorted(d["worlds"], key=lambda w: w["diff"])
        ax.bar(range(len(ws)), [w["diff"] for w in ws], width=1.0, color=[COLOURS[w["sig"]] for w in ws])
        ax.axhline(0.0, color="k", lw=0.6)
        how = (f"Welch t-test per world, p < {alpha:g}" if d["test"] == "welch"
               else "1 trial per world: the sign of the difference, no test")
        ax.set_title(f"{m} - {baseline}: per-world mean trial time ({how})", fontsize=9)
        ax.set_ylabel("difference (s)", fontsize=8)
        step = max(1, -(-len(ws) // LABELLED_WORLDS))
        ticks = list(range(0, len(ws), step))
        ax.set_xticks(ticks, [ws[i]["world"] for i in ticks], rotation=90, fontsize=6)
        ax.set_xlim(-0.5, len(ws) - 0.5)
        every = "" if step == 1 else f", every {step}th labelled"
        ax.set_xlabel(f"worlds, sorted by difference{every}", fontsize=8)
        handles = [Patch(color=c, label=f"{sig} ({sum(1 for w in ws if w['sig'] == sig)})")
                   for sig, c in COLOURS.items()]
        ax.legend(handles=handles, fontsize=7, loc="best")
    return _save(fig, path, dpi)


def _gallery(cfg: dict[str, Any], rows: list[dict[str, Any]], summary: dict[str, Any], n: int, out: Path,
             barn_root: str | Path | None, dpi: int) -> tuple[list[dict[str, Any]], list[str]]:
    """Re-run and render the worst trials: for each non-baseline policy, its `n` worlds with the largest
    slowdown vs the baseline (the slowest worlds when there is no baseline to compare with), each at the
    policy's slowest trial there."""
    from appl.episode.render import render_run
    from appl.episode.runner import run_episode
    from appl.world.registry import resolve_worlds
    from appl.world.world import WorldError

    if n <= 0:
        return [], []
    baseline = summary["baseline"]
    pols = [p for p in summary["policies"] if p != baseline] or [baseline]
    try:
        worlds = resolve_worlds(cfg["worlds_spec"], barn_root=barn_root or cfg.get("barn_root"))
    except WorldError as exc:
        return [], [f"gallery skipped: the worlds could not be loaded ({exc})"]
    if [w.name for w in worlds] != cfg["worlds"]:
        return [], ["gallery skipped: the world spec now resolves to other worlds than the run used"]
    protocol = Protocol.from_dict(cfg["protocol"])
    worlds = apply_start_goal(worlds, protocol)
    ecfg = episode_config(protocol)
    specs = {p["name"]: PolicySpec.from_dict(p) for p in cfg["policies"]}
    items, notes = [], []
    for m in pols:
        mine = [r for r in rows if r["policy"] == m]
        if m != baseline:
            d = per_world_difference(rows, m, baseline, summary["alpha"])["worlds"]
            order = [w["world_index"] for w in sorted(d, key=lambda w: (-w["diff"], w["world_index"]))]
        else:
            by_w: dict[int, list[float]] = {}
            for r in mine:
                by_w.setdefault(r["world_index"], []).append(r["trial_time"])
            order = sorted(by_w, key=lambda w: (-sum(by_w[w]) / len(by_w[w]), w))
        try:
            policy = build_policy(specs[m])
        except EvalError as exc:  # e.g. a policy file relearned since the run: its rows stand, no gallery
            notes.append(f"no gallery for {m}: {exc}")
            continue
        for wi in order[:n]:
            row = max((r for r in mine if r["world_index"] == wi), key=lambda r: (r["trial_time"], -r["trial"]))
            res = run_episode(worlds[wi], policy, int(row["seed"]), ecfg)
            same = res.outcome == row["outcome"] and abs(res.time - row["time"]) < 1e-3
            if not same:
                notes.append(f"re-run of {m} on {row['world']} trial {row['trial']} gave {res.outcome} in "
                             f"{res.time:.2f} s, the run recorded {row['outcome']} in {row['time']:.2f} s "
                             "(the code or the policy changed since the run)")
            safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in f"{m}_{row['world']}_t{row['trial']}")
            png = render_run(out / "gallery" / f"{safe}.png", worlds[wi], res, res.stack.global_, res.stack.plan,
                             res.stack.padded, policy.space.names,
                             title=f"{row['world']}, policy {m}, trial {row['trial']} (seed {row['seed']})\n"
                                   f"{res.outcome} in {res.time:.1f} s", dpi=dpi)
            items.append({"policy": m, "world": row["world"], "trial": row["trial"], "seed": row["seed"],
                          "outcome": res.outcome, "time": res.time, "reproduced": same,
                          "file": str(png.relative_to(out))})
    return items, notes


# ---------------------------------------------------------------------------------------------- report
def _per_world_csv(summary: dict[str, Any]) -> str:
    buf = io.StringIO()
    cols = ["policy", "world", "world_index", "n", "mean_time", "std_time", "success", "collision", "timeout",
            "mean_score"]
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for e in summary["per_world"]:
        w.writerow(["" if e[c] is None else e[c] for c in cols])
    return buf.getvalue()


def _success_rule(p: Protocol) -> str:
    if p.success_y is not None:
        return f"success when the robot passes y = {p.success_y:g} m"
    return f"success within {p.goal_radius:g} m of the goal"


def _failure_rule(p: Protocol) -> str:
    if p.failure_penalty is None:
        return "a failed trial counts its raw time (collision time, or the time limit)"
    return f"a failed trial counts {p.time_limit:g} + {p.failure_penalty:g} = {p.time_limit + p.failure_penalty:g} s"


def write_report(run_dir: str | Path, baseline: str | None = None, gallery: int = 4, alpha: float = 0.05,
                 barn_root: str | Path | None = None, dpi: int = 110) -> Path:
    """Write summary.json, report.md, per_world.csv, normalised_time.png, per_world_difference.png and
    gallery/*.png into `run_dir`; return the path of report.md."""
    run = Path(run_dir)
    cfg, rows, notes = load_run(run)
    if not 0 < alpha < 1:
        raise EvalError(f"alpha must be in (0, 1), got {alpha}")
    protocol = Protocol.from_dict(cfg["protocol"])
    names = [p["name"] for p in cfg["policies"]]
    baseline = baseline or default_baseline([n for n in names if any(r["policy"] == n for r in rows)])
    summary = summarize(rows, names, baseline, alpha)
    expected = len(names) * len(cfg["worlds"]) * int(cfg["trials"])
    if len(rows) < expected:
        notes.append(f"incomplete run: {len(rows)} of {expected} trials (resume it with the same command)")
    others = [m for m in summary["policies"] if m != baseline]
    diffs = {m: per_world_difference(rows, m, baseline, alpha) for m in others}

    figures = [plot_normalised(summary, run / "normalised_time.png", dpi).name]
    if diffs:
        figures.append(plot_differences(diffs, baseline, run / "per_world_difference.png", dpi, alpha).name)
    shots, gnotes = _gallery(cfg, rows, summary, gallery, run, barn_root, dpi)
    notes += gnotes

    write_text_atomic(run / "per_world.csv", _per_world_csv(summary))
    write_parquet(rows, run / "rows.parquet")
    full = {"run": {"protocol": protocol.name, "worlds_spec": cfg["worlds_spec"], "n_worlds": len(cfg["worlds"]),
                    "trials": cfg["trials"], "policies": names, "complete": len(rows) >= expected,
                    "rows": len(rows), "expected_rows": expected},
            **summary, "figures": figures, "gallery": shots, "notes": notes}
    write_json_atomic(run / "summary.json", full)

    pt = summary["policy_table"]
    md = [f"# Evaluation: {protocol.name}", "",
          f"- protocol: **{protocol.name}**: {protocol.description}",
          f"- worlds: `{cfg['worlds_spec']}` ({len(cfg['worlds'])} worlds), {cfg['trials']} trial(s) per world "
          f"and policy; policies: {', '.join(names)}; baseline: {baseline}",
          f"- trial: time limit {protocol.time_limit:g} s, {_success_rule(protocol)}, collision ends the trial; "
          f"{_failure_rule(protocol)}; parameters every {protocol.policy_period:g} s",
          f"- seeds: {SEED_RULE}", f"- rows: {len(rows)} of {expected}", ""]
    if notes:
        md += ["**Notes**", ""] + [f"- {n}" for n in notes] + [""]
    md += ["## Outcomes", "", "Trial time = traversal time with the failure rule; mean over worlds of the per-world "
           "mean (± SE over worlds). Score = BARN Challenge score, success · OT / clip(AT, 2 OT, 8 OT).", "",
           _table(["policy", "trials", "success", "collision", "timeout", "mean trial time (s)",
                   "mean success time (s)", "mean score"],
                  [[e["policy"], str(e["trials"]), f"{e['success']} ({100 * e['success_rate']:.0f}%)",
                    f"{e['collision']} ({100 * e['collision_rate']:.0f}%)",
                    f"{e['timeout']} ({100 * e['timeout_rate']:.0f}%)",
                    f"{_f(e['mean_time'])} ± {_f(e['se_time'])}", _f(e["mean_success_time"]),
                    _f(e["mean_score"], 4)] for e in pt]), ""]
    nt = summary["normalised_time"]
    md += [f"## Normalised traversal time (per-world mean / {baseline}'s)", "",
           _table(["policy", "mean", "std", "SE", "worlds"],
                  [[p, _f(nt[p]["mean"], 3), _f(nt[p]["std"], 3), _f(nt[p]["se"], 3), str(nt[p]["n_worlds"])]
                   for p in summary["policies"]]), "", "![normalised time](normalised_time.png)", ""]
    wm = summary["worse_matrix"]
    md += ["## % of worlds where method 1 (row) is significantly worse than method 2 (column)", "",
           f"Welch t-test per world on the trial times, p < {alpha:g}, and a larger mean (seed Sec. 6).", "",
           _table(["method 1 \\ method 2"] + wm["policies"],
                  [[m1] + [_f(wm["percent"][m1][m2], 0) for m2 in wm["policies"]] for m1 in wm["policies"]]), ""]
    if wm["note"]:
        md += [f"_{wm['note']}_", ""]
    if others:
        rel = summary["relative_improvement"]
        body = []
        for m in others:
            for split, r in rel[m].items():
                pct = None if r["relative"] is None else 100 * r["relative"]
                body.append([m, split, str(r["n_worlds"]), f"{_f(r['method_time'])} ± {_f(r['method_se'])}",
                             f"{_f(r['baseline_time'])} ± {_f(r['baseline_se'])}",
                             f"{_f(r['improvement'])} ({_f(pct, 1)}%)",
                             _p(r["p_value"]), f"{r['better']} ({_f(r['better_pct'], 1)}%)",
                             f"{r['worse']} ({_f(r['worse_pct'], 1)}%)"])
        md += [f"## Improvement over {baseline} (seed Sec. 7)", "",
               "T = mean over worlds of the per-world mean trial time (± SE over worlds); improvement = "
               "T_base - T_method; p = paired t-test over the per-world means; better / worse = worlds where the "
               f"method is significantly faster / slower (Welch, p < {alpha:g}).", "",
               _table(["method", "worlds", "count", "T method (s)", f"T {baseline} (s)", "improvement (s)", "p-value",
                       "better", "worse"], body), ""]
        nts = sorted({r["note"] for m in others for r in rel[m].values() if r["note"]})
        md += [f"_{n}_" for n in nts] + ([""] if nts else [])
        md += ["![per-world difference](per_world_difference.png)", ""]
    if shots:
        md += ["## Gallery: worst worlds", ""]
        for s in shots:
            flag = "" if s["reproduced"] else " (re-run differs from the recorded row)"
            md += [f"**{s['policy']}** on {s['world']}, trial {s['trial']} (seed {s['seed']}): {s['outcome']} in "
                   f"{s['time']:.1f} s{flag}", "", f"![{s['policy']} {s['world']}]({s['file']})", ""]
    path = write_text_atomic(run / "report.md", "\n".join(md))
    return path


# ---------------------------------------------------------------------------------------------- compare
def compare_runs(run_a: str | Path, run_b: str | Path, alpha: float = 0.05, echo: bool = True) -> str:
    """A table of two run folders on the same worlds: every policy's outcomes and times, and for a policy name in
    both runs the change from A to B (paired over worlds). Returns the text (and prints it when echo)."""
    cfg_a, rows_a, _ = load_run(run_a)
    cfg_b, rows_b, _ = load_run(run_b)
    wa, wb = cfg_a["worlds"], cfg_b["worlds"]
    if wa != wb:
        first = next((i for i, (x, y) in enumerate(zip(wa, wb)) if x != y), min(len(wa), len(wb)))
        raise EvalError(f"the runs use different worlds ({len(wa)} in {run_a}, {len(wb)} in {run_b}; first "
                        f"difference at index {first}); compare runs made with the same --worlds")
    rows = [{**r, "policy": f"A:{r['policy']}"} for r in rows_a] + [{**r, "policy": f"B:{r['policy']}"} for r in rows_b]
    from appl.eval.stats import policy_table

    lines = [f"A = {run_a} (protocol {cfg_a['protocol']['name']}, {cfg_a['trials']} trial(s))",
             f"B = {run_b} (protocol {cfg_b['protocol']['name']}, {cfg_b['trials']} trial(s))",
             f"{len(wa)} worlds", ""]
    if cfg_a["protocol"] != cfg_b["protocol"]:
        diff = [k for k in cfg_a["protocol"] if cfg_a["protocol"][k] != cfg_b["protocol"].get(k)]
        lines += [f"note: the protocols differ in {', '.join(diff)}; times may not be comparable", ""]
    head = (f"{'policy':<24} {'trials':>6} {'success':>8} {'collision':>9} {'timeout':>8} {'trial time':>11} "
            f"{'score':>7}")
    lines += [head, "-" * len(head)]
    for e in policy_table(rows):
        lines.append(f"{e['policy']:<24} {e['trials']:>6} {100 * e['success_rate']:>7.0f}% "
                     f"{100 * e['collision_rate']:>8.0f}% {100 * e['timeout_rate']:>7.0f}% "
                     f"{e['mean_time']:>11.2f} {e['mean_score']:>7.4f}")
    shared = [p["name"] for p in cfg_a["policies"] if p["name"] in {q["name"] for q in cfg_b["policies"]}]
    shared = [p for p in shared if any(r["policy"] == f"A:{p}" for r in rows)
              and any(r["policy"] == f"B:{p}" for r in rows)]
    if shared:
        lines += ["", f"{'B vs A':<24} {'worlds':>6} {'T_A':>8} {'T_B':>8} {'change':>9} {'p':>8} "
                      f"{'B better':>9} {'B worse':>8}"]
        for p in shared:
            r = relative_improvement(rows, f"B:{p}", f"A:{p}", alpha)
            ok = r["relative"] is not None and math.isfinite(r["relative"])
            rel = f"{-100 * r['relative'] + 0.0:+.1f}%" if ok else "–"
            lines.append(f"{p:<24} {r['n_worlds']:>6} {r['baseline_time']:>8.2f} {r['method_time']:>8.2f} "
                         f"{rel:>9} {_p(r['p_value']):>8} {r['better']:>9} {r['worse']:>8}")
            if r["note"]:
                lines.append(f"  ({r['note']})")
    text = "\n".join(lines)
    if echo:
        print(text)
    return text


def print_policy_table(run: Path) -> None:
    """One line per policy of a run folder's summary: outcome rates, mean trial time, score."""
    import json

    summary = json.loads((run / "summary.json").read_text())
    for e in summary["policy_table"]:
        print(f"  {e['policy']:<20} success {100 * e['success_rate']:5.1f}%"
              f"  collision {100 * e['collision_rate']:5.1f}%  timeout {100 * e['timeout_rate']:5.1f}%"
              f"  mean trial time {e['mean_time']:7.2f} s"
              f"  score {e['mean_score']:.4f}")
