"""Statistics of an evaluation, as in the seed paper's tables. Input: rows (dicts with the rows.csv columns).
Output: plain dicts and lists (JSON-able; NaN becomes None in `summarize`).

* per (policy, world): n, mean/std of trial_time, outcome counts, mean BARN score
* welch(a, b): Welch's unequal-variance t-test (seed: "pair-wise t-test ... p < 0.05")
* worse_matrix: % of worlds where method 1 is significantly worse (slower) than method 2 (seed Sec. 6, APPLI table)
* normalised_times: mean over worlds of mean time / baseline mean time (seed Sec. 6 figure, normalised by DWA)
* relative_improvement: (T_base - T_m) / T_base with a paired t-test over the per-world means, and the number of
  worlds where the method is significantly better / worse (seed Sec. 7, APPLR tables)
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from scipy import stats as sps

from appl.eval.protocols import OUTCOMES, EvalError

Row = dict[str, Any]
_BARN = re.compile(r"^barn:(\d+)$")


def _order(rows: Iterable[Row], policies: Sequence[str] | None = None) -> list[str]:
    seen = list(dict.fromkeys(r["policy"] for r in rows))
    if policies is None:
        return seen
    return [p for p in policies if p in set(seen)] + [p for p in seen if p not in set(policies)]


def group_times(rows: Iterable[Row], metric: str = "trial_time") -> dict[str, dict[int, list[float]]]:
    """policy -> world_index -> the metric of each trial (in trial order)."""
    out: dict[str, dict[int, list[tuple[int, float]]]] = {}
    for r in rows:
        cell = out.setdefault(r["policy"], {}).setdefault(int(r["world_index"]), [])
        cell.append((int(r["trial"]), float(r[metric])))
    return {p: {w: [v for _, v in sorted(vals)] for w, vals in sorted(ws.items())} for p, ws in out.items()}


def policy_times(rows: Iterable[Row], metric: str = "trial_time") -> dict[str, list[float]]:
    """policy -> the metric of every trial, world by world in trial order (one list per policy)."""
    return {p: [v for vals in ws.values() for v in vals] for p, ws in group_times(rows, metric).items()}


def world_names(rows: Iterable[Row]) -> dict[int, str]:
    return {int(r["world_index"]): str(r["world"]) for r in rows}


def world_split(name: str) -> str | None:
    """'train' / 'test' for BARN worlds (the APPLR split), None for other worlds."""
    from appl.world.barn import BARN_TEST_IDS

    m = _BARN.match(name)
    if m is None:
        return None
    return "test" if int(m.group(1)) in BARN_TEST_IDS else "train"


# ---------------------------------------------------------------------------------------------- tables
def per_world(rows: Sequence[Row], policies: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """One entry per (policy, world): n, mean/std (ddof=1) of trial_time, outcome counts, mean score."""
    names = world_names(rows)
    acc: dict[tuple[str, int], list[Row]] = {}
    for r in rows:
        acc.setdefault((r["policy"], int(r["world_index"])), []).append(r)
    out = []
    for p in _order(rows, policies):
        for w in sorted(k[1] for k in acc if k[0] == p):
            rs = acc[(p, w)]
            t = np.array([float(r["trial_time"]) for r in rs])
            entry = {"policy": p, "world": names[w], "world_index": w, "n": len(rs), "mean_time": float(t.mean()),
                     "std_time": float(t.std(ddof=1)) if len(t) > 1 else math.nan,
                     "mean_score": float(np.mean([float(r["score"]) for r in rs]))}
            for o in OUTCOMES:
                entry[o] = sum(1 for r in rs if r["outcome"] == o)
            out.append(entry)
    return out


def policy_table(rows: Sequence[Row], policies: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """One entry per policy over all its trials: outcome counts and rates, mean trial time (mean over worlds of
    the per-world means, so every world weighs the same), mean raw time of successes, mean score."""
    out = []
    for p in _order(rows, policies):
        rs = [r for r in rows if r["policy"] == p]
        by_world = group_times(rs)[p]
        means = [float(np.mean(v)) for v in by_world.values()]
        succ = [float(r["time"]) for r in rs if r["outcome"] == "success"]
        entry: dict[str, Any] = {"policy": p, "trials": len(rs), "worlds": len(by_world),
                                 "mean_time": float(np.mean(means)),
                                 "se_time": float(np.std(means, ddof=1) / math.sqrt(len(means))) if len(means) > 1
                                 else math.nan,
                                 "mean_success_time": float(np.mean(succ)) if succ else math.nan,
                                 "mean_score": float(np.mean([float(r["score"]) for r in rs]))}
        for o in OUTCOMES:
            k = sum(1 for r in rs if r["outcome"] == o)
            entry[o] = k
            entry[f"{o}_rate"] = k / len(rs)
        out.append(entry)
    return out


# ---------------------------------------------------------------------------------------------- tests
def welch(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """Welch's t-test of mean(a) vs mean(b): (t, two-sided p).

    Degenerate cases: fewer than 2 samples on either side -> (nan, nan) (no variance estimate); both samples
    constant -> (0, 1) if the means are equal, else (+-inf, 0) (a difference with no noise at all).
    """
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    if len(x) < 2 or len(y) < 2:
        return math.nan, math.nan
    mx, my = float(x.mean()), float(y.mean())
    vx, vy = float(x.var(ddof=1)) / len(x), float(y.var(ddof=1)) / len(y)
    se2 = vx + vy
    if se2 <= 0.0:
        if math.isclose(mx, my, rel_tol=0.0, abs_tol=1e-12):
            return 0.0, 1.0
        return math.copysign(math.inf, mx - my), 0.0
    t = (mx - my) / math.sqrt(se2)
    df = se2 * se2 / (vx * vx / (len(x) - 1) + vy * vy / (len(y) - 1))
    p = float(2.0 * sps.t.sf(abs(t), df))
    return float(t), min(1.0, p)


def paired_t(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """Paired t-test of a vs b (same worlds): (t, p); all differences equal -> (0, 1) if zero else (+-inf, 0)."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    if len(d) < 2:
        return math.nan, math.nan
    sd = float(d.std(ddof=1))
    if sd <= 0.0:
        m = float(d.mean())
        return (0.0, 1.0) if abs(m) < 1e-12 else (math.copysign(math.inf, m), 0.0)
    t = float(d.mean() / (sd / math.sqrt(len(d))))
    return t, float(min(1.0, 2.0 * sps.t.sf(abs(t), len(d) - 1)))


#: how every per-world table decides when a world has a single trial (stated in the reports)
ONE_TRIAL_RULE = ("some world has 1 trial, where no per-world t-test is possible: every world is then compared by "
                  "its mean trial times alone (the sign of the difference, no test)")


def _common(g: dict[str, dict[int, list[float]]], m1: str, m2: str) -> list[int]:
    return sorted(set(g.get(m1, {})) & set(g.get(m2, {})))


def worse_matrix(rows: Sequence[Row], alpha: float = 0.05, policies: Sequence[str] | None = None) -> dict[str, Any]:
    """percent[m1][m2] = % of the worlds (run by both) where m1 is worse than m2 by the rule of
    `per_world_difference` (the one rule of every per-world table): a larger mean trial_time and Welch p < alpha;
    when some world has 1 trial no test is possible, and every world is compared by its means (see `note`)."""
    g = group_times(rows)
    order = _order(rows, policies)
    percent: dict[str, dict[str, float]] = {}
    counts: dict[str, dict[str, int]] = {}
    untested = False
    for m1 in order:
        percent[m1], counts[m1] = {}, {}
        for m2 in order:
            common = _common(g, m1, m2)
            k = 0
            if m1 != m2 and common:
                d = per_world_difference(rows, m1, m2, alpha)
                k = sum(1 for w in d["worlds"] if w["sig"] == "worse")
                untested |= d["test"] != "welch"
            counts[m1][m2] = k
            percent[m1][m2] = 100.0 * k / len(common) if common else math.nan
    note = ("" if not untested else f"{ONE_TRIAL_RULE}, here as in the better/worse counts")
    return {"policies": order, "alpha": alpha, "percent": percent, "count": counts, "note": note}


def normalised_times(rows: Sequence[Row], baseline: str, policies: Sequence[str] | None = None
                     ) -> dict[str, dict[str, float]]:
    """policy -> mean, std, se over worlds of (mean trial_time / baseline's mean trial_time), on common worlds."""
    g = group_times(rows)
    if baseline not in g:
        raise EvalError(f"baseline {baseline!r} has no rows; policies: {', '.join(g)}")
    out = {}
    for p in _order(rows, policies):
        ratios = [float(np.mean(g[p][w]) / np.mean(g[baseline][w])) for w in _common(g, p, baseline)
                  if np.mean(g[baseline][w]) > 0]
        r = np.array(ratios)
        out[p] = {"mean": float(r.mean()) if len(r) else math.nan,
                  "std": float(r.std(ddof=1)) if len(r) > 1 else math.nan,
                  "se": float(r.std(ddof=1) / math.sqrt(len(r))) if len(r) > 1 else math.nan,
                  "n_worlds": len(r)}
    return out


def per_world_difference(rows: Sequence[Row], method: str, baseline: str, alpha: float = 0.05
                         ) -> dict[str, Any]:
    """Per common world: mean time of method - of baseline, the Welch p and 'better' / 'worse' / 'n.s.'.
    With 1 trial in some world the test is impossible: then every world is compared by its means ('means')."""
    g = group_times(rows)
    for m in (method, baseline):
        if m not in g:
            raise EvalError(f"policy {m!r} has no rows; policies: {', '.join(g)}")
    names = world_names(rows)
    common = _common(g, method, baseline)
    testable = bool(common) and all(len(g[method][w]) >= 2 and len(g[baseline][w]) >= 2 for w in common)
    worlds = []
    for w in common:
        a, b = g[method][w], g[baseline][w]
        diff = float(np.mean(a) - np.mean(b))
        if testable:
            _, p = welch(a, b)
            sig = "n.s." if not p < alpha else ("better" if diff < 0 else "worse")
        else:
            p = math.nan
            sig = "better" if diff < 0 else "worse" if diff > 0 else "n.s."
        worlds.append({"world_index": w, "world": names[w], "method_mean": float(np.mean(a)),
                       "baseline_mean": float(np.mean(b)), "diff": diff, "p": p, "sig": sig})
    return {"test": "welch" if testable else "means", "worlds": worlds}


def relative_improvement(rows: Sequence[Row], method: str, baseline: str, alpha: float = 0.05,
                         worlds: Iterable[int] | None = None) -> dict[str, Any]:
    """The seed's APPLR tables for `method` vs `baseline` on their common worlds (or the given world indices):
    T = mean over worlds of the per-world mean trial_time; improvement = T_base - T_m, relative = that / T_base,
    p = paired t-test over the per-world means; better / worse = number and % of worlds where the method is
    significantly faster / slower (Welch, p < alpha), or, with 1 trial per world, simply faster / slower."""
    diff = per_world_difference(rows, method, baseline, alpha)
    ws = diff["worlds"]
    if worlds is not None:
        keep = set(worlds)
        ws = [w for w in ws if w["world_index"] in keep]
    n = len(ws)
    tm = np.array([w["method_mean"] for w in ws])
    tb = np.array([w["baseline_mean"] for w in ws])
    t_m = float(tm.mean()) if n else math.nan
    t_b = float(tb.mean()) if n else math.nan
    _, p = paired_t(tm, tb)
    better = sum(1 for w in ws if w["sig"] == "better")
    worse = sum(1 for w in ws if w["sig"] == "worse")
    note = "" if diff["test"] == "welch" else ONE_TRIAL_RULE
    return {"method": method, "baseline": baseline, "n_worlds": n, "method_time": t_m, "baseline_time": t_b,
            "method_se": float(tm.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
            "baseline_se": float(tb.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
            "improvement": t_b - t_m if n else math.nan,
            "relative": (t_b - t_m) / t_b if n and t_b > 0 else math.nan, "p_value": p,
            "better": better, "worse": worse,
            "better_pct": 100.0 * better / n if n else math.nan, "worse_pct": 100.0 * worse / n if n else math.nan,
            "per_world_test": diff["test"], "note": note}


# ---------------------------------------------------------------------------------------------- summary
def clean(obj: Any) -> Any:
    """NaN / inf -> None, numpy scalars -> Python, recursively (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def default_baseline(policies: Sequence[str]) -> str:
    return "default" if "default" in policies else policies[0]


def summarize(rows: Sequence[Row], policies: Sequence[str] | None = None, baseline: str | None = None,
              alpha: float = 0.05) -> dict[str, Any]:
    """Everything the report shows, JSON-clean. `policies` gives the display order; the baseline defaults to
    'default' when present, else the first policy."""
    if not rows:
        raise EvalError("no rows to summarise; run the evaluation first")
    order = _order(rows, policies)
    baseline = baseline or default_baseline(order)
    if baseline not in order:
        raise EvalError(f"baseline {baseline!r} is not among the evaluated policies: {', '.join(order)}")
    names = world_names(rows)
    splits: dict[str, list[int]] = {}
    for w, name in names.items():
        s = world_split(name)
        if s is not None:
            splits.setdefault(s, []).append(w)
    rel: dict[str, dict[str, Any]] = {}
    for m in order:
        if m == baseline:
            continue
        rel[m] = {"all": relative_improvement(rows, m, baseline, alpha)}
        if len(splits) > 1:  # the seed reports training and test worlds separately
            for s in ("train", "test"):
                if s in splits:
                    rel[m][s] = relative_improvement(rows, m, baseline, alpha, splits[s])
    out = {"policies": order, "baseline": baseline, "alpha": alpha, "n_rows": len(rows), "n_worlds": len(names),
           "policy_table": policy_table(rows, order), "normalised_time": normalised_times(rows, baseline, order),
           "worse_matrix": worse_matrix(rows, alpha, order), "relative_improvement": rel,
           "per_world": per_world(rows, order)}
    return clean(out)
