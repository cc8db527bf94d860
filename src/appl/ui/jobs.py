"""Background work of the browser interface: learning a policy from what was recorded, and comparing two
policies on the same world, each in its own process (the live view keeps its core; cancel ends the process).

The learn panel lists `LEARNERS`, a table of name -> `Learner` (which segments it reads and a function that
learns from them). A learner added to the table appears in the page. `BUDGETS` are the search and training
budgets the page offers: "full" runs the learner's own defaults (the paper's), "quick" and "tiny" are smaller
for trying the loop in minutes or seconds (the learned sets are then rougher).
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import re
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from appl.errors import ApplError

#: budget name -> CMA-ES (popsize, maxiter) and classifier epochs; None = the learner's defaults
BUDGETS: dict[str, dict | None] = {
    "tiny": {"popsize": 4, "maxiter": 2, "epochs": 5},
    "quick": {"popsize": 8, "maxiter": 10, "epochs": 40},
    "full": None,
}


@dataclass(frozen=True)
class Learner:
    """One row of the learn panel.

    label: what the button says. kinds: the segment kinds it learns from (it needs at least one segment of the
    first). learn: (segments by kind, budget, seed, log) -> (policy with .save(path), summary dict)."""

    label: str
    kinds: tuple[str, ...]
    learn: Callable


def _cma(budget: dict | None):
    from appl.learners.bc import CMAConfig

    if budget is None:
        return CMAConfig(workers=1)
    return CMAConfig(popsize=budget["popsize"], maxiter=budget["maxiter"], workers=1)


def _learn_appld(segs: dict, budget: dict | None, seed: int, log) -> tuple:
    from appl.learners.appld import APPLDConfig, learn_appld

    cfg = APPLDConfig(cma=_cma(budget), seed=seed)
    if budget is not None:
        cfg.classifier_epochs = budget["epochs"]
    demo = segs["demonstration"][-1]  # the latest demonstration (APPLD learns from one)
    policy, info = learn_appld(demo, cfg, log=log)
    return policy, {"contexts": len(info["contexts"]), "seconds": round(info["seconds"]["total"], 1)}


def _learn_appli(segs: dict, budget: dict | None, seed: int, log) -> tuple:
    from appl.learners.appli import APPLIConfig, learn_appli

    cfg = APPLIConfig(cma=_cma(budget), seed=seed)
    if budget is not None:
        cfg.classifier_epochs = budget["epochs"]
        cfg.classifier_max_factor = 1.0
    # watched without intervening: observations and feedback stretches, not those cut off at a takeover
    watched = [s for s in segs.get("observation", []) if not s.meta.get("before_takeover")]
    policy, info = learn_appli(segs["intervention"], cfg, log=log, observations=watched)
    return policy, {"contexts": len(segs["intervention"]), "seconds": round(float(info.get("seconds", 0.0)), 1)}


def apple_data(segments: list) -> tuple[list, bool]:
    """The feedback segments APPLE learns from here, and whether discrete: those of the latest segment's feedback
    type and, when the latest was recorded under a parameter library, the ones with that same library (the
    discrete policy chooses among its sets); else the continuous policy over Theta."""
    import numpy as np

    last = segments[-1]
    same = [s for s in segments if s.meta.get("feedback_type") == last.meta.get("feedback_type")
            and s.meta.get("space") == last.meta.get("space")]
    lib = last.meta.get("library")
    if lib and np.all(last.arm >= 0):
        return [s for s in same if s.meta.get("library") == lib and np.all(s.arm >= 0)], True
    return same, False


def _learn_apple(segs: dict, budget: dict | None, seed: int, log) -> tuple:
    from appl.learners.apple import APPLEConfig, learn

    data, discrete = apple_data(segs["feedback"])
    cfg = APPLEConfig(continuous=not discrete, library="data" if discrete else None, seed=seed)
    if budget is not None:
        cfg.epochs = budget["epochs"]
        cfg.actor_steps = 10 * budget["epochs"]
    log(f"APPLE ({'discrete, over the library the robot drove with' if discrete else 'continuous'}): "
        f"{len(data)} of {len(segs['feedback'])} feedback segments")
    policy = learn(data, cfg, log=log)
    return policy, {"variant": policy.variant, "signals": policy.meta["signals"],
                    "seconds": round(float(policy.meta["seconds"]), 1)}


#: the learn panel's table (name -> Learner)
LEARNERS: dict[str, Learner] = {
    "appld": Learner("APPLD (demonstration)", ("demonstration",), _learn_appld),
    "appli": Learner("APPLI (interventions)", ("intervention", "observation"), _learn_appli),
    "apple": Learner("APPLE (feedback)", ("feedback",), _learn_apple),
}


def make_policy(arg: str | None):
    """A policy from --policy: a policy file (.pt), any `--policy` spec of `appl evaluate`, or None (defaults)."""
    from appl.policies.base import FixedPolicy

    if not arg:
        return FixedPolicy(name="default")
    if arg.endswith(".pt"):
        from appl.policies.files import load_policy

        return load_policy(arg)
    from appl.policies.registry import build_policy, parse_policy_arg

    return build_policy(parse_policy_arg(arg))


def learn_job(out, dataset: str, learner: str, budget: str, policy_path: str, seed: int = 0) -> None:
    """Child process: read the dataset, learn, save the policy atomically; report through the queue `out`."""
    try:
        from appl.datasets.interaction import InteractionDataset

        spec = LEARNERS[learner]
        ds = InteractionDataset(dataset)
        segs = {k: ds.segments(k) for k in spec.kinds}
        out.put(("log", f"{learner}: {', '.join(f'{len(v)} {k}' for k, v in segs.items())} segments"))
        total = [len(segs.get("intervention", [])) if learner == "appli" else 0]

        def log(m) -> None:  # the log line, and how many of the parameter sets are cloned (the long part)
            m = str(m)
            out.put(("log", m))
            found = re.match(r"APPLD: (\d+) contexts", m)
            if found:
                total[0] = int(found.group(1))
            step = re.match(r"\s*context (\d+):|APPLI: intervention (\d+) ", m)
            if step and total[0]:
                out.put(("progress", [int(step.group(1) or step.group(2)), total[0]]))

        policy, summary = spec.learn(segs, BUDGETS[budget], seed, log)
        policy.save(policy_path)
        out.put(("done", {"path": policy_path, "learner": learner, **summary}))
    except ApplError as exc:  # data the learner refuses: its one-line message is the whole story
        out.put(("error", f"{learner}: {exc}"))
    except Exception as exc:  # reported in the page as one line; the traceback goes to the server's log
        traceback.print_exc()
        out.put(("error", f"{learner}: {type(exc).__name__}: {exc}"))


def compare_job(out, world_spec: str, barn: str | None, policies: dict, seed: int, time_limit: float) -> None:
    """Child process: run each policy (label -> `make_policy` argument) once on the same world with
    the same seed; report outcome, traversal time and the trajectory."""
    try:
        import numpy as np

        from appl.episode.runner import EpisodeConfig, run_episode
        from appl.world.registry import resolve_worlds

        world = resolve_worlds(world_spec, barn_root=barn)[0]
        runs = {}
        for label, path in policies.items():
            out.put(("log", f"compare: running {label} on {world.name} (seed {seed})"))
            policy = make_policy(path)
            res = run_episode(world, policy, seed=seed, config=EpisodeConfig(time_limit=time_limit))
            lg = res.log
            step = max(1, len(lg["x"]) // 400)
            runs[label] = {"outcome": res.outcome, "time": round(float(res.time), 2),
                           "path": np.round(np.column_stack([lg["x"], lg["y"], lg["v"]])[::step], 3).tolist()}
            out.put(("log", f"compare: {label}: {res.outcome} in {res.time:.1f} s"))
        out.put(("done", {"world": world.name, "seed": seed, "runs": runs}))
    except Exception as exc:
        traceback.print_exc()
        out.put(("error", f"compare: {type(exc).__name__}: {exc}"))


class Job:
    """One background process with a message queue: log lines, then done (a result) or error; `cancel` ends it.

    kind: "learn" or "compare". target: a module-level function taking (queue, *args). args: its arguments."""

    def __init__(self, kind: str, target, args: tuple, label: str):
        ctx = mp.get_context("spawn")
        self.kind, self.label = kind, label
        self.queue = ctx.Queue()
        self.proc = ctx.Process(target=target, args=(self.queue, *args), daemon=False)
        self.t0 = time.monotonic()
        self.state = "running"  # running | done | error | cancelled
        self.log: list[str] = []
        self.result: dict | None = None
        self.progress: list[int] | None = None  # [parameter sets cloned, of how many] while learning
        self.error = ""
        self.proc.start()

    def poll(self) -> bool:
        """Drain the queue; True when something changed."""
        changed = False
        while True:
            try:
                what, payload = self.queue.get_nowait()
            except queue.Empty:
                break
            changed = True
            if what == "log":
                self.log.append(payload)
                del self.log[:-50]
            elif what == "progress":
                self.progress = payload
            elif what == "done":
                self.state, self.result = "done", payload
            elif what == "error":
                self.state, self.error = "error", payload
        if self.state == "running" and not self.proc.is_alive():
            self.proc.join(timeout=0.1)
            try:  # the last messages may land after the process ended
                what, payload = self.queue.get(timeout=0.5)
                if what == "done":
                    self.state, self.result = "done", payload
                elif what == "error":
                    self.state, self.error = "error", payload
            except queue.Empty:
                self.state, self.error = "error", f"{self.label}: the process ended (exit code {self.proc.exitcode})"
            changed = True
        return changed

    def cancel(self) -> None:
        if self.state == "running":
            self.proc.terminate()
            self.proc.join(timeout=5)
            if self.proc.is_alive():
                self.proc.kill()
                self.proc.join(timeout=5)
            self.state = "cancelled"

    def status(self) -> dict:
        return {"kind": self.kind, "label": self.label, "state": self.state, "log": self.log[-8:],
                "progress": self.progress,
                "elapsed": round(time.monotonic() - self.t0, 1), "result": self.result, "error": self.error}


def next_policy_path(folder: Path, learner: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    k = 1
    while (folder / f"{learner}-{k}.pt").exists():
        k += 1
    return folder / f"{learner}-{k}.pt"
