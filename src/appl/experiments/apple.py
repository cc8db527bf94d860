"""`appl experiment apple`: the seed's APPLE experiment (Sec. 6, Table "Traversal Time in Training and Unseen
Environment").

1. APPLI on the training course (the baseline "APPLI learned from a similar obstacle course"): a simulated person
   intervenes (Type A + B) while the default planner drives; APPLI learns a library and its EDL classifier
   (reused from the output folder, or given with `appli`).
2. APPLE online on the training course: the robot drives under the current APPLE policy, a simulated evaluator
   (humans.evaluator, one seeded person) watches and gives feedback, the policy is updated between rounds of
   runs (`round_size` runs in parallel per round). Discrete: the library is APPLI's (its default and learned
   sets), epsilon-greedy per APPLEConfig.epsilon; continuous: the actor's samples. Collection stops after `runs`
   runs or when the wall-clock `budget_seconds` (feedback collection and learning) is spent.
3. The table: Default, APPLI, APPLE (disc.) and, as an extra column, APPLE (cont.) on the training course and an
   unseen course (the physical-course protocol, 5 trials), mean +- std and Welch t-tests (vs the default, and
   APPLE vs APPLI); the feedback count, the evaluator's settings and the learning wall time; figures of the
   parameter set chosen along both courses.
4. Optionally (`barn`), all four on BARN worlds under the applr-paper protocol for generalisation.

Every step resumes: the online learning from its dataset and state, the evaluations from their rows.csv.
--quick: two short courses, a tiny APPLI, four collection runs, two trials: exercises the pipeline for CI; it
does not reproduce the numbers.
"""

from __future__ import annotations

import dataclasses
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from appl.datasets.interaction import InteractionDataset, Segment
from appl.episode.runner import EpisodeConfig, run_episode
from appl.eval.protocols import get_protocol
from appl.eval.report import course_table, write_report
from appl.eval.runner import evaluate_or_set_aside
from appl.eval.stats import clean, welch
from appl.humans.evaluator import EvaluatorTraits, SimulatedEvaluator
from appl.humans.intervener import InterventionRules, SimulatedIntervener
from appl.learners.apple import APPLEConfig, learn, load_library
from appl.learners.appli import APPLIConfig, learn_appli
from appl.learners.base import LearnerError
from appl.learners.bc import EXPERIMENT_CMA_ITERS, CMAConfig
from appl.meta import to_jsonable, write_json_atomic
from appl.policies.base import FixedPolicy
from appl.policies.feedback import Actor, FeedbackPolicy, feedback_net
from appl.policies.library import ParameterLibraryPolicy
from appl.policies.registry import file_spec, fixed_spec
from appl.world.courses import COURSES, make_course
from appl.world.world import World


@dataclass
class APPLEExperimentConfig:
    """The APPLE experiment's settings (seed Sec. 6).

    quick: the CI form (short courses, tiny budgets).
    seed: courses, people, learning and trial seeds.
    workers: processes for collection rounds and evaluations.
    trials: trials per course (the seed: 5).
    runs: collection runs per APPLE variant (the person watches this many runs at most).
    round_size: runs per policy update (run in parallel).
    budget_seconds: wall-clock learning budget per variant, feedback collection included (the issue: 15 min).
    time_limit: seconds per collection run.
    library: "appli" = the APPLI library learned here; "named" = apple.library_sets; or a policy file.
    appli: an APPLI policy file to evaluate and take the library from, instead of learning one; "none" = no
        APPLI column (then library must be "named" or a file).
    cma_iters: CMA-ES generations per APPLI context (None = bc.EXPERIMENT_CMA_ITERS).
    continuous: also learn and evaluate APPLE (cont.).
    barn, barn_worlds, barn_trials: the BARN generalisation study (applr-paper protocol).
    apple: APPLE's settings (learners.apple.APPLEConfig).
    evaluator: the simulated evaluator's traits (humans.evaluator.EvaluatorTraits); its feedback type is set per
        variant (discrete for APPLE disc., continuous for APPLE cont.).
    """

    quick: bool = False
    seed: int = 0
    workers: int = 2
    trials: int = 5
    runs: int = 12
    round_size: int = 2
    budget_seconds: float = 900.0
    time_limit: float = 200.0
    library: str = "appli"
    appli: str | None = None
    cma_iters: int | None = None
    continuous: bool = True
    barn: bool = False
    barn_worlds: str | None = None
    barn_trials: int = 4
    apple: APPLEConfig = field(default_factory=APPLEConfig)
    evaluator: EvaluatorTraits = field(default_factory=EvaluatorTraits)

    def check(self) -> None:
        """Raise ValueError naming the first bad setting (before any work)."""
        for name in ("workers", "trials", "runs", "round_size", "barn_trials"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1 (got {getattr(self, name)})")
        if self.budget_seconds <= 0 or self.time_limit <= 0:
            raise ValueError("budget_seconds and time_limit must be positive")
        if self.cma_iters is not None and self.cma_iters < 1:
            raise ValueError(f"cma_iters must be >= 1 (got {self.cma_iters})")
        if self.library not in ("appli", "named") and not Path(self.library).is_file():
            raise ValueError(f"library {self.library!r}: 'appli', 'named' or an existing policy file")
        if self.appli == "none":
            if self.library == "appli":
                raise ValueError("appli 'none' needs library 'named' or a policy file")
        elif self.appli is not None and not Path(self.appli).is_file():
            raise ValueError(f"appli {self.appli!r}: file not found ('none' = no APPLI column)")
        self.apple.check()
        self.evaluator.check()


# ------------------------------------------------------------------------------------------------ collection
def _collect(world: World, traits: EvaluatorTraits, person_seed: int, policy_path: str, epsilon: float,
             explore: bool, seed: int, time_limit: float) -> tuple[Segment, dict]:
    """One run watched by the simulated evaluator (in a worker process)."""
    import torch

    torch.set_num_threads(1)
    cpu0 = time.process_time()
    pol = FeedbackPolicy.load(policy_path)
    pol.epsilon, pol.explore = epsilon, explore
    pol.reseed(seed)
    ev = SimulatedEvaluator(world, traits, person_seed)
    seg, res = ev.watch(pol, seed=seed, config=EpisodeConfig(time_limit=time_limit), meta={"epsilon": epsilon})
    return seg, {**res.summary(), "cpu_seconds": time.process_time() - cpu0}


def initial_policy(cfg: APPLEConfig, lib: np.ndarray | None, names: list[str], space) -> FeedbackPolicy:
    import torch

    torch.manual_seed(cfg.seed)
    if cfg.continuous:
        return FeedbackPolicy("continuous", space, Actor(space.dim, cfg.hidden), hidden=cfg.hidden,
                              meta={"initial": True})
    return FeedbackPolicy("discrete", space, feedback_net(len(lib), cfg.hidden), lib, set_names=names,
                          hidden=cfg.hidden, meta={"initial": True})


def train_online(out: Path, world: World, cfg: APPLEConfig, traits: EvaluatorTraits, runs: int, round_size: int,
                 workers: int, budget_seconds: float, time_limit: float, seed: int = 0, log=print) -> dict:
    """Online APPLE: rounds of `round_size` watched runs, the policy learned again after each round from all the
    feedback so far (continuing from the last weights). Resumes from out/ (feedback.appldata, policy.pt,
    state.json). Returns the learning record; the final (greedy) policy is out/policy.pt."""
    import torch

    torch.set_num_threads(1)  # small nets; the cores run the simulations
    out.mkdir(parents=True, exist_ok=True)
    settings = to_jsonable({"apple": dataclasses.asdict(cfg), "evaluator": dataclasses.asdict(traits), "runs": runs,
                            "round_size": round_size, "seed": seed, "time_limit": time_limit, "world": world.name})
    state_path, policy_path = out / "state.json", out / "policy.pt"
    state = json.loads(state_path.read_text()) if state_path.exists() else None
    if state is not None and state.get("settings") != json.loads(json.dumps(settings)):
        raise LearnerError(f"{out} holds online learning with other settings; use another --out or delete it")
    lib, names, space = None, [], None
    if not cfg.continuous:
        lib, names, space, _ = load_library(cfg)
    else:
        from appl.nav.params import APPL_SPACE

        space = APPL_SPACE
    data = InteractionDataset(out / "feedback.appldata", laser={"beams": 720}, create=True)
    if state is None:
        state = {"settings": settings, "runs": 0, "rounds": [], "collect_seconds": 0.0, "learn_seconds": 0.0,
                 "signals": 0, "driving_seconds": 0.0, "stopped": None}
        initial_policy(cfg, lib, names, space).save(policy_path)
        write_json_atomic(state_path, state)
    if len(data) != state["runs"]:
        raise LearnerError(f"{out}: the dataset holds {len(data)} runs, the state {state['runs']}; delete the folder")
    policy = FeedbackPolicy.load(policy_path)
    pool = ProcessPoolExecutor(max_workers=min(workers, round_size)) if workers > 1 and round_size > 1 else None
    person_seed = seed + 7919
    try:
        while state["runs"] < runs:
            spent = state["collect_seconds"] + state["learn_seconds"]
            if spent >= budget_seconds:
                state["stopped"] = f"budget: {spent:.0f} s of {budget_seconds:.0f} s spent after {state['runs']} runs"
                log(f"APPLE online: {state['stopped']}")
                break
            k0 = state["runs"]
            ks = list(range(k0, min(runs, k0 + round_size)))
            eps = [0.0 if cfg.continuous else cfg.epsilon(k, runs) for k in ks]
            t0 = time.perf_counter()
            jobs = [(world, traits, person_seed, str(policy_path), e, cfg.continuous and cfg.explore_noise,
                     seed * 1000 + 101 + k, time_limit) for k, e in zip(ks, eps)]
            results = list(pool.map(_collect, *zip(*jobs))) if pool else [_collect(*j) for j in jobs]
            collect = time.perf_counter() - t0
            for seg, _ in results:
                data.append(seg)
            t1, c1 = time.perf_counter(), time.process_time()
            segs = data.segments("feedback")
            policy = learn(segs, cfg, log=lambda m: None, init=policy)
            learn_s = time.perf_counter() - t1
            cpu = sum(r.get("cpu_seconds", 0.0) for _, r in results) + time.process_time() - c1
            policy.meta.update(online={"runs": len(segs), "world": world.name})
            policy.save(policy_path)
            rnd = {"runs": ks, "epsilon": eps, "outcomes": [r["outcome"] for _, r in results],
                   "times": [r["time"] for _, r in results], "signals": [len(s.feedback_t) for s, _ in results],
                   "good": [int(np.sum(s.feedback_value >= 0.5)) for s, _ in results],
                   "collect_seconds": collect, "learn_seconds": learn_s, "cpu_seconds": cpu,
                   "loss": policy.meta.get("loss_last")}
            state["rounds"].append(rnd)
            state["runs"] = len(segs)
            state["collect_seconds"] += collect
            state["learn_seconds"] += learn_s
            state["cpu_seconds"] = state.get("cpu_seconds", 0.0) + cpu
            state["signals"] = int(sum(len(s.feedback_t) for s in segs))
            state["driving_seconds"] = float(sum(s.meta.get("time", 0.0) for s in segs))
            write_json_atomic(state_path, state)
            log(f"APPLE online ({'cont.' if cfg.continuous else 'disc.'}): runs {ks} eps {[round(e, 2) for e in eps]}"
                f" -> {rnd['outcomes']} {[round(t, 1) for t in rnd['times']]} s, {sum(rnd['signals'])} signals "
                f"({sum(rnd['good'])} good), collect {collect:.0f} s, learn {learn_s:.1f} s")
    finally:
        if pool is not None:
            pool.shutdown()
    write_json_atomic(state_path, state)
    return state


# ------------------------------------------------------------------------------------------------ APPLI
def _appli(out: Path, train: World, cfg: APPLEExperimentConfig, ecfg: EpisodeConfig) -> tuple[Path, dict]:
    path = out / "appli_AB.pt"
    if cfg.appli is not None:
        return Path(cfg.appli), {"given": str(cfg.appli)}
    if path.exists():
        pol = ParameterLibraryPolicy.load(path)
        print(f"APPLI: reusing {path}")
        return path, pol.meta.get("experiment", {})
    iters = EXPERIMENT_CMA_ITERS if cfg.cma_iters is None else cfg.cma_iters
    cma = CMAConfig(popsize=4, maxiter=2, workers=1, seed=cfg.seed) if cfg.quick else \
        CMAConfig(maxiter=iters, workers=cfg.workers, seed=cfg.seed)
    acfg = APPLIConfig(cma=cma, classifier_epochs=20 if cfg.quick else 500, lr=1e-3 if cfg.quick else 3e-4,
                       seed=cfg.seed)
    rules = InterventionRules(max_interventions=3 if cfg.quick else 10)
    person = SimulatedIntervener(train, rules=rules, seed=cfg.seed)
    observed: list[Segment] = []
    t0 = time.perf_counter()
    segs, _ = person.watch(FixedPolicy(), seed=cfg.seed, config=ecfg, observed=observed)
    if not segs:
        raise RuntimeError("the simulated intervener never intervened on the training course; no APPLI library")
    policy, info = learn_appli(segs, acfg, observations=observed)
    rec = {"interventions": [s.meta["type"] for s in segs], "learning_seconds": time.perf_counter() - t0,
           "cma_iters": cma.maxiter, "bc_loss": info.get("bc_loss")}
    policy.meta = {**info, "experiment": rec}
    policy.save(path)
    return path, rec


# ------------------------------------------------------------------------------------------------ figures
def plot_choices(path: Path, runs: list[tuple[str, World, object, FeedbackPolicy]]) -> Path:
    """The parameter set chosen along each course (discrete: the library arm on the path and over time;
    continuous: max_vel_x and inflation_radius over time)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from appl.episode.render import _atomic_savefig, draw_world

    fig, axes = plt.subplots(len(runs), 2, figsize=(13, 4.2 * len(runs)), squeeze=False,
                             gridspec_kw={"width_ratios": [1.4, 1]})
    for row, (title, world, res, pol) in enumerate(runs):
        ax, ax2 = axes[row]
        draw_world(ax, world)
        log = res.log
        tt, th = np.asarray(log["theta_t"]), np.asarray(log["theta"])
        xs, ys, ts = np.asarray(log["x"]), np.asarray(log["y"]), np.asarray(log["t"])
        if pol.variant == "discrete":
            arms = np.asarray(pol.arms)
            idx = np.clip(np.searchsorted(tt, ts, side="right") - 1, 0, len(arms) - 1)
            cmap = plt.get_cmap("tab10")
            iv, ii = pol.space.index("max_vel_x"), pol.space.index("inflation_radius")
            labels = [f"{n} (v {th[iv]:.2f}, infl. {th[ii]:.2f})" for n, th in zip(pol.set_names, pol.library)]
            for a in range(len(pol.library)):
                m = arms[idx] == a
                ax.scatter(xs[m], ys[m], s=4, color=cmap(a), label=labels[a])
            ax2.step(tt[:len(arms)], arms, where="post", color="k")
            ax2.set_yticks(range(len(pol.library)))
            ax2.set_yticklabels(labels, fontsize=7)
            ax2.set_ylabel("parameter set")
        else:
            sp = ax.scatter(xs, ys, s=4, c=np.interp(ts, tt, th[:, 0]), cmap="viridis")
            fig.colorbar(sp, ax=ax, label="max_vel_x (m/s)")
            ax2.plot(tt, th[:, 0], label="max_vel_x (m/s)")
            ax2.plot(tt, th[:, pol.space.index("inflation_radius")], label="inflation_radius (m)")
            ax2.set_ylabel("value")
        ax.legend(loc="upper right", fontsize=7, markerscale=3)
        ax.set_aspect("equal")
        ax.set_title(f"{title}: {res.outcome} in {res.time:.1f} s")
        ax2.set_xlabel("time (s)")
        ax2.legend(fontsize=7) if pol.variant != "discrete" else None
        ax2.set_title("parameter set in force")
    fig.tight_layout()
    _atomic_savefig(fig, path, 110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------------------ table
def _table(run: Path, names: list[str]) -> dict:
    """The course table, and for the APPLE rows the Welch p-value against APPLI."""
    table, times = course_table(run, names)
    for n, e in table.items():
        _, e["p_vs_appli"] = welch(times[n], times["appli"]) if n.startswith("apple") and "appli" in times \
            else (None, None)
    return table


def run_apple_experiment(out: str | Path, cfg: APPLEExperimentConfig | None = None) -> dict:
    """Run (or resume) the whole experiment into `out`; returns the result written to apple_experiment.json."""
    cfg = cfg or APPLEExperimentConfig()
    cfg.check()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    train_kinds = ["open", "corridor", "gap"] if cfg.quick else COURSES["appli-train"]
    unseen_kinds = ["gap", "open", "corridor"] if cfg.quick else COURSES["appli-unseen"]
    train, unseen = make_course(train_kinds, seed=cfg.seed), make_course(unseen_kinds, seed=cfg.seed)
    ecfg = EpisodeConfig(time_limit=cfg.time_limit)
    runs = 4 if cfg.quick else cfg.runs
    barn_spec = None
    if cfg.barn:
        from appl.experiments.appli import _barn_worlds
        from appl.world.registry import resolve_worlds

        barn_spec = _barn_worlds(cfg.barn_worlds, cfg.quick, None)
        resolve_worlds(barn_spec, None)

    # 1. APPLI
    appli_path, appli_rec = (None, None) if cfg.appli == "none" else _appli(out, train, cfg, ecfg)
    if cfg.library == "appli":
        lib_file: str | None = str(appli_path)
    elif cfg.library == "named":
        lib_file = None
    else:
        lib_file = cfg.library
    acfg = dataclasses.replace(cfg.apple, library=lib_file, seed=cfg.seed)
    if cfg.quick:
        acfg = dataclasses.replace(acfg, epochs=10, actor_steps=20)
    lib, names, _, _ = load_library(acfg)  # one-line error on a bad library before the long work
    print(f"APPLE library ({len(lib)} sets: {', '.join(names)}) from {lib_file or 'the named sets'}")

    # 2. APPLE online
    learning: dict[str, dict] = {}
    policies: dict[str, Path] = {}
    variants = [("apple-disc", False)] + ([("apple-cont", True)] if cfg.continuous else [])
    for name, cont in variants:
        vcfg = dataclasses.replace(acfg, continuous=cont)
        traits = dataclasses.replace(cfg.evaluator, feedback="continuous" if cont else "discrete")
        state = train_online(out / name, train, vcfg, traits, runs, cfg.round_size, cfg.workers,
                             cfg.budget_seconds, cfg.time_limit, cfg.seed)
        final = out / f"{name}.pt"
        pol = FeedbackPolicy.load(out / name / "policy.pt")
        pol.save(final)
        seconds = state["collect_seconds"] + state["learn_seconds"]
        learning[name] = {"runs": state["runs"], "signals": state["signals"],
                          "driving_seconds": state["driving_seconds"],
                          "signals_per_driving_second": state["signals"] / max(state["driving_seconds"], 1e-9),
                          "collect_seconds": state["collect_seconds"], "learn_seconds": state["learn_seconds"],
                          "wall_seconds": seconds, "cpu_seconds": state.get("cpu_seconds"),
                          "stopped": state["stopped"], "rounds": state["rounds"],
                          "evaluator": dataclasses.asdict(traits)}
        policies[name] = final

    # 3. the table
    specs = [fixed_spec("default")] + ([] if appli_path is None else [file_spec("appli", "library", appli_path)])
    specs += [file_spec(n, "feedback", p) for n, p in policies.items()]
    names_all = [s.name for s in specs]
    protocol = dataclasses.replace(get_protocol("physical-course"), seed=cfg.seed, time_limit=cfg.time_limit)
    n_trials = 2 if cfg.quick else cfg.trials
    tables, reports = {}, {}
    for label, kinds in (("training", train_kinds), ("unseen", unseen_kinds)):
        spec = "course:" + "+".join(kinds) + f",seed={cfg.seed}"
        run = evaluate_or_set_aside(out / label, specs, protocol, worlds_spec=spec, trials=n_trials,
                                    workers=cfg.workers)
        reports[label] = str(write_report(run, baseline="default", gallery=0))
        tables[label] = _table(run, names_all)

    # figures: the parameter set chosen along both courses (greedy policies, the first trial seed)
    figures = {}
    for name, p in policies.items():
        pol = FeedbackPolicy.load(p)
        rows = []
        for label, world in (("training", train), ("unseen", unseen)):
            res = run_episode(world, pol, seed=cfg.seed, config=ecfg)
            rows.append((f"{name}, {label} course", world, res, pol if pol.variant == "continuous" else
                         _Snapshot(pol)))
        figures[name] = str(plot_choices(out / f"{name}_choices.png", rows))

    barn_result = None
    if cfg.barn:
        bprotocol = dataclasses.replace(get_protocol("applr-paper"), seed=cfg.seed)
        if cfg.quick:
            bprotocol = dataclasses.replace(bprotocol, time_limit=20.0)
        bspecs = [fixed_spec("dwa")] + specs[1:]
        btrials = 2 if cfg.quick else cfg.barn_trials
        run = evaluate_or_set_aside(out / "barn", bspecs, bprotocol, worlds_spec=barn_spec, trials=btrials,
                                    workers=cfg.workers)
        reports["barn"] = str(write_report(run, baseline="dwa", gallery=0))
        s = json.loads((run / "summary.json").read_text())
        barn_result = {"worlds": barn_spec, "trials": btrials,
                       "vs_dwa": {m: s["relative_improvement"][m]["all"] for m in s["relative_improvement"]}}

    result = {"seed": cfg.seed, "quick": cfg.quick, "config": to_jsonable(dataclasses.asdict(cfg)),
              "appli": appli_rec, "library": {"file": lib_file, "sets": names, "theta": lib.tolist()},
              "learning": learning, "course_tables": tables, "barn": barn_result, "figures": figures,
              "reports": reports, "seconds": time.perf_counter() - t_start}
    write_json_atomic(out / "apple_experiment.json", clean(result))
    print_result(result)
    return result


class _Snapshot:
    """A discrete policy's library and the arms of its last run (kept for the figure: the next run resets them)."""

    def __init__(self, pol: FeedbackPolicy):
        self.variant, self.library, self.set_names, self.space = pol.variant, pol.library, pol.set_names, pol.space
        self.arms = list(pol.arms)


def print_result(result: dict) -> None:
    for label, table in result["course_tables"].items():
        print(f"APPLE traversal time, {label} course:")
        for pol, e in table.items():
            p = "" if e["p_vs_default"] is None else f"  p vs default {e['p_vs_default']:.3g}"
            pa = "" if e.get("p_vs_appli") is None else f"  p vs APPLI {e['p_vs_appli']:.3g}"
            print(f"  {pol:11s} {e['mean']:6.1f} +- {e['std']:4.1f} s ({e['trials']} trials){p}{pa}")
    for name, rec in result["learning"].items():
        print(f"{name}: {rec['runs']} runs, {rec['signals']} feedback signals over {rec['driving_seconds']:.0f} s of "
              f"driving ({rec['signals_per_driving_second']:.2f}/s), learning wall time {rec['wall_seconds']:.0f} s "
              f"(collection {rec['collect_seconds']:.0f} s, updates {rec['learn_seconds']:.0f} s; "
              f"CPU {rec.get('cpu_seconds') or 0:.0f} s)")
    for k, v in result["figures"].items():
        print(f"figure ({k}): {v}")
