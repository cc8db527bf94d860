"""`appl experiment appli`: the seed's APPLI experiments (Sec. 5.2).

1. Interaction on the training course. A simulated person watches the default planner and intervenes only
   imperatively (Type A), or also when it is clearly suboptimal (Type A + B); the same person also drives the
   whole course once (the full demonstration D), which is segmented manually: one context per course region,
   as the seed's "APPLI learned with a full demonstration (basically APPLD enhanced by manual context
   segmentation and the confidence measure)".
2. Learning. APPLI on each data set: one context per intervention (per region for D), BC per context (CMA-ES),
   the EDL classifier. Each library is saved twice: with the confidence rule (epsilon_u = 0.8, "+c") and
   without it (epsilon_u = 0 and no path-bearing test: the classifier's context is always used, the default
   never comes back).
3. The seed's Table "APPLI Traversal Time": Default, Type A, Type A+B, Full Demo (all with confidence), under
   the physical-course protocol on the training course and on an unseen course with the same kinds of region in
   another order; mean +- std over trials and Welch t-tests against the default.
4. The seed's BARN study (Fig. "Normalized Performance" and the 7-variant table): (A), DWA, (A+c), (A+B+D+c),
   (A+B+D), (A+B+c), (A+B) on BARN worlds under the applr-paper protocol, the % of worlds where method 1 is
   significantly worse than method 2 (per-world Welch, p < 0.05), normalised times, improvements over DWA.
   The seed ran all 300 worlds x 12 trials; `--barn-worlds` / `--barn-trials` set a smaller budget.

Learned libraries are kept in the output folder and reused when the experiment is run again (delete them to
learn anew); every evaluation resumes from its rows.csv.

--quick: short courses, tiny CMA-ES budgets, two trials, two BARN (or generated) worlds: exercises the whole
pipeline for CI, it does not reproduce the numbers.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from appl.config import ConfigError
from appl.datasets.interaction import InteractionDataset, Segment, sub_segment
from appl.episode.runner import EpisodeConfig
from appl.eval.protocols import get_protocol
from appl.eval.report import course_table, write_report
from appl.eval.runner import evaluate_or_set_aside
from appl.eval.stats import clean
from appl.humans.intervener import InterventionRules, SimulatedIntervener
from appl.humans.record import record_drive
from appl.humans.teleop import SimulatedTeleoperator
from appl.learners.appli import APPLIConfig, bc_key, learn_appli
from appl.learners.bc import EXPERIMENT_CMA_ITERS, CMAConfig, saved_settings
from appl.meta import run_record, write_json_atomic
from appl.policies.base import FixedPolicy
from appl.policies.library import ParameterLibraryPolicy
from appl.policies.registry import PolicySpec, file_spec, fixed_spec
from appl.world.courses import COURSES, make_course, region_track
from appl.world.registry import resolve_worlds
from appl.world.world import World, WorldError

# the seed's column order of the BARN table; DWA is the default planner
BARN_ORDER = ["A", "dwa", "A+c", "A+B+D+c", "A+B+D", "A+B+c", "A+B"]


def segment_by_region(demo: Segment, world: World, min_steps: int = 20) -> list[Segment]:
    """The manual segmentation of a full demonstration: one segment per contiguous stay in a course region.

    Steps outside every region keep the previous region's label; stays shorter than `min_steps` are merged
    into the segment before them (a person would not mark a context for a fraction of a second)."""
    kinds = [str(r["kind"]) for r in world.meta.get("regions", [])]
    labels = [kinds[i] if i >= 0 else "start" for i in region_track(world, demo.pose[:, 0], demo.pose[:, 1])]
    bounds: list[list] = []
    for i, lab in enumerate(labels):
        if not bounds or bounds[-1][2] != lab:
            bounds.append([i, i + 1, lab])
        else:
            bounds[-1][1] = i + 1
    merged: list[list] = []
    for b in bounds:
        if merged and (b[1] - b[0] < min_steps or merged[-1][1] - merged[-1][0] < min_steps):
            merged[-1][1] = b[1]
        else:
            merged.append(list(b))
    out = []
    for a, b, lab in merged:
        seg = sub_segment(demo, a, b)
        seg.meta.update({"type": "D", "region": lab, "steps": [a, b]})
        out.append(seg)
    return out


def _library_spec(name: str, path: Path) -> PolicySpec:
    return file_spec(name, "library", path)


def _learn(label: str, segments: list[Segment], cfg: APPLIConfig, out: Path,
           observations: list[Segment] | None = None) -> tuple[Path, Path, dict]:
    """APPLI on `segments`; saves <label>.pt (with confidence) and <label>_noconf.pt (epsilon_u = 0)."""
    slug = label.replace("+", "")
    with_c, without_c = out / f"appli_{slug}.pt", out / f"appli_{slug}_noconf.pt"
    cloned = None
    # what the library was learned from: the segments with the BC budget, and the observed stretches
    data_key = [bc_key(segments, cfg.cma, cfg.h, cfg.bc_space),
                bc_key(list(observations or []), cfg.cma, cfg.h, cfg.bc_space)]
    if with_c.exists() and without_c.exists():
        old = ParameterLibraryPolicy.load(with_c)
        meta = old.meta
        same_settings = (saved_settings(json.loads(json.dumps(meta.get("config"))))
                         == json.loads(json.dumps(cfg.settings())))
        if same_settings and meta.get("data_key") == data_key:
            print(f"APPLI ({label}): reusing {with_c}")
            return with_c, without_c, meta
        why = "other APPLI settings" if not same_settings else "other interaction data"
        print(f"APPLI ({label}): {with_c} was learned with {why}; learning again")
        cloned = {**meta, "library": old.library}  # learn_appli reuses its sets if the segments and BC match
    data_dir = out / "interactions" / slug
    if data_dir.exists():
        shutil.rmtree(data_dir)  # a fresh learning run keeps only its own data
    data = InteractionDataset(data_dir, laser={"beams": int(segments[0].scan.shape[1])}, create=True)
    for seg in segments + list(observations or []):
        data.append(seg)
    policy, info = learn_appli(segments, cfg, observations=observations, cloned=cloned)
    info = {**info, "data": str(data_dir), "data_key": data_key,
            "segments": [{"type": s.meta.get("type"), "steps": len(s), "region": s.meta.get("region"),
                          "reset_state": s.meta.get("reset_state")} for s in segments]}
    policy.meta = info
    # without the confidence measure (never the default) first: the reuse test reads `with_c`, so it is
    # written last and marks a complete pair
    confidence = policy.epsilon_u, policy.path_check
    policy.epsilon_u, policy.path_check = 0.0, False
    policy.save(without_c)
    policy.epsilon_u, policy.path_check = confidence
    policy.save(with_c)
    return with_c, without_c, info


def _barn_worlds(spec: str | None, quick: bool, barn_root) -> str:
    from appl.world.barn import find_barn_root

    try:
        find_barn_root(barn_root)
        have_barn = True
    except WorldError:
        have_barn = False
    if spec:
        return spec
    if quick:
        return "barn:0,150@applr" if have_barn else "gen:0-1"
    if not have_barn:
        print("APPLI BARN study: the BARN dataset was not found; using 50 generated BARN-like worlds instead")
        return "gen:0-49"
    return "barn:all"


@dataclass
class APPLIExperimentConfig:
    """`appl experiment appli` (seed Sec. 5.2); any field can be set with `--set section.field=value`.

    quick: short courses, tiny budgets, two trials, two BARN (or generated) worlds (CI).
    seed: the courses, the simulated person, the learning and the evaluation.
    trials: trials per course and method (None = the physical-course protocol's five).
    workers: processes for CMA-ES and the evaluations (None = all cores).
    barn: run the BARN study; barn_worlds: its world spec (None = all 300, as the seed);
    barn_trials: trials per BARN world (None = 12, as the seed).
    appli: APPLI's settings (learners.appli.APPLIConfig); rules: the simulated intervener's rules.
    """

    quick: bool = False
    seed: int = 0
    trials: int | None = None
    workers: int | None = None
    barn: bool = True
    barn_worlds: str | None = None
    barn_trials: int | None = None
    appli: APPLIConfig = field(default_factory=lambda: APPLIConfig(cma=CMAConfig(maxiter=EXPERIMENT_CMA_ITERS)))
    rules: InterventionRules = field(default_factory=InterventionRules)

    @classmethod
    def preset(cls, quick: bool = False) -> APPLIExperimentConfig:
        if not quick:
            return cls()
        return cls(quick=True, appli=APPLIConfig(cma=CMAConfig(popsize=4, maxiter=2, workers=1),
                                                 classifier_epochs=20, lr=1e-3),
                   rules=InterventionRules(max_interventions=3))

    def check(self, barn_root=None) -> str | None:
        """Every input before any work: the settings, and the BARN world spec (returned, resolved to a spec)."""
        try:
            self.appli.check()
        except ValueError as exc:
            raise ConfigError(f"appli: {exc}") from None
        if self.trials is not None and self.trials < 1:
            raise ConfigError(f"trials must be >= 1 (got {self.trials})")
        if self.appli.cma.maxiter < 1:
            raise ConfigError(f"appli.cma.maxiter {self.appli.cma.maxiter}: give at least 1 CMA-ES generation "
                              f"per context (default {EXPERIMENT_CMA_ITERS})")
        if not self.barn:
            return None
        spec = _barn_worlds(self.barn_worlds, self.quick, barn_root)
        resolve_worlds(spec, barn_root)
        return spec


def run_appli_experiment(out: Path, cfg: APPLIExperimentConfig | None = None, barn_root=None) -> dict[str, Path]:
    """The experiment of the module docstring with the settings `cfg` (default: the full experiment)."""
    cfg = cfg or APPLIExperimentConfig()
    barn_spec = cfg.check(barn_root)  # a bad setting or BARN spec fails now, not after the learning
    quick, seed, workers = cfg.quick, cfg.seed, cfg.workers
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "config.json", run_record(cfg, {"seed": seed}))
    t_start = time.perf_counter()
    train_kinds = ["open", "corridor", "gap"] if quick else COURSES["appli-train"]
    unseen_kinds = ["gap", "open", "corridor"] if quick else COURSES["appli-unseen"]
    train = make_course(train_kinds, seed=seed)
    ep = EpisodeConfig(time_limit=200.0)
    acfg = dataclasses.replace(cfg.appli, seed=seed, cma=dataclasses.replace(
        cfg.appli.cma, seed=seed, workers=1 if quick else (workers or 0)))
    rules = cfg.rules

    # 1-2. interaction and learning
    libs: dict[str, tuple[Path, Path]] = {}
    record: dict[str, dict] = {}
    for label, type_b in (("A", False), ("A+B", True)):
        person = SimulatedIntervener(train, rules=dataclasses.replace(rules, type_b=type_b), seed=seed)
        observed: list[Segment] = []
        segs, _ = person.watch(FixedPolicy(), seed=seed, config=ep, observed=observed)
        if not segs:
            print(f"APPLI ({label}): the person never intervened; skipped")
            continue
        print(f"APPLI ({label}): {len(segs)} interventions ({', '.join(s.meta['type'] for s in segs)})")
        t0 = time.perf_counter()
        c, nc, info = _learn(label, segs, acfg, out, observed)
        libs[label] = (c, nc)
        record[label] = {"interventions": [s.meta["type"] for s in segs], "learning_seconds":
                         info.get("seconds", time.perf_counter() - t0), "bc_loss": info.get("bc_loss")}
    demo, outcome = record_drive(train, SimulatedTeleoperator(train, seed=seed).command, seed, ep)
    if outcome != "success":
        raise RuntimeError(f"the simulated demonstrator did not finish the training course ({outcome})")
    regions = segment_by_region(demo, train)
    print(f"APPLI (A+B+D): full demonstration of {demo.meta['time']:.1f} s, {len(regions)} region contexts "
          f"({', '.join(s.meta['region'] for s in regions)})")
    t0 = time.perf_counter()
    c, nc, info = _learn("A+B+D", regions, acfg, out)
    libs["A+B+D"] = (c, nc)
    record["A+B+D"] = {"regions": [s.meta["region"] for s in regions], "demo_time": demo.meta["time"],
                       "learning_seconds": info.get("seconds", time.perf_counter() - t0),  # also when reused
                       "bc_loss": info.get("bc_loss")}

    # 3. the physical-course table
    course_policies = [fixed_spec("default")]
    for label, name in (("A", "type-a"), ("A+B", "type-a+b"), ("A+B+D", "full-demo")):
        if label in libs:
            course_policies.append(_library_spec(name, libs[label][0]))
    names = [p.name for p in course_policies]
    protocol = dataclasses.replace(get_protocol("physical-course"), seed=seed)
    n_trials = cfg.trials or (2 if quick else protocol.trials)
    reports: dict[str, Path] = {}
    tables: dict[str, dict] = {}
    for name, kinds in (("training", train_kinds), ("unseen", unseen_kinds)):
        spec = "course:" + "+".join(kinds) + f",seed={seed}"
        run = evaluate_or_set_aside(out / name, course_policies, protocol, worlds_spec=spec, trials=n_trials,
                                    workers=workers)
        reports[name] = write_report(run, baseline="default", gallery=0)
        tables[name] = course_table(run, names)[0]

    # 4. the BARN study
    barn_result = None
    if cfg.barn:
        variants = {"dwa": fixed_spec("dwa")}
        for label, (c, nc) in libs.items():
            variants[label + "+c"] = _library_spec(label + "+c", c)
            variants[label] = _library_spec(label, nc)
        barn_policies = [variants[n] for n in BARN_ORDER if n in variants]
        bprotocol = dataclasses.replace(get_protocol("applr-paper"), seed=seed)
        if quick:
            bprotocol = dataclasses.replace(bprotocol, time_limit=20.0)
        btrials = cfg.barn_trials or (2 if quick else 12)
        run = evaluate_or_set_aside(out / "barn", barn_policies, bprotocol, worlds_spec=barn_spec, trials=btrials,
                                    workers=workers, barn_root=barn_root)
        reports["barn"] = write_report(run, baseline="dwa", gallery=0 if quick else 2, barn_root=barn_root)
        s = json.loads((run / "summary.json").read_text())
        barn_result = {"worlds": barn_spec, "trials": btrials, "worse_matrix": s["worse_matrix"]["percent"],
                       "normalised_time": s["normalised_time"],
                       "vs_dwa": {m: s["relative_improvement"][m]["all"] for m in s["relative_improvement"]}}

    result = {"seed": seed, "quick": quick, "intervention_rules": dataclasses.asdict(rules), "learning": record,
              "course_tables": tables, "barn": barn_result,
              "reports": {k: str(v) for k, v in reports.items()}, "seconds": time.perf_counter() - t_start}
    write_json_atomic(out / "appli_experiment.json", clean(result))
    for name, table in tables.items():
        print(f"APPLI traversal time, {name} course ({n_trials} trials):")
        for pol, e in table.items():
            p = "" if e["p_vs_default"] is None else f"  p vs default {e['p_vs_default']:.3g}"
            print(f"  {pol:10s} {e['mean']:6.1f} +- {e['std']:4.1f} s{p}")
    if barn_result:
        print(f"APPLI on {barn_result['worlds']} x {barn_result['trials']} trials (applr-paper), vs DWA:")
        for m, r in barn_result["vs_dwa"].items():
            if r["relative"] is not None:
                word = "faster" if r["relative"] >= 0 else "slower"
                print(f"  {m:8s} {abs(100 * r['relative']):5.1f}% {word}, significantly worse in "
                      f"{r['worse_pct']:.1f}% of worlds, better in {r['better_pct']:.1f}%")
    for k, v in reports.items():
        print(f"report ({k}): {v}")
    return reports
