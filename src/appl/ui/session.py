"""The live session behind the browser interface: one simulation advanced in real time (x speed) by its own
thread, driven by the policy or by a person, and everything recorded in the interaction format as it happens.

Modes: "idle" (nothing runs), "auto" (the policy drives, the person watches: an "observation" segment, with
meta ui_feedback when thumbs or the slider were used, and then APPLE's "feedback" segments too), "drive" (the
person drives from the start: a "demonstration"), "takeover" (the person took over from the policy, seed
Sec. 5: an "intervention" of type A or B; the robot is put back `rewind` seconds, standing still, to where the
person says the problem began, and the watched stretch before that point is kept as observation). Every page
that is connected sees and drives the same session.
"""

from __future__ import annotations

import base64
import math
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from appl.datasets.feedback import decision_meta
from appl.datasets.interaction import InteractionDataset
from appl.episode.runner import EpisodeConfig, Simulation
from appl.errors import ApplError
from appl.robot.laser import scan_points
from appl.ui.jobs import BUDGETS, LEARNERS, Job, compare_job, learn_job, make_policy, next_policy_path
from appl.ui.protocol import ProtocolError
from appl.ui.recording import FeedbackRecording, LiveRecording, recover_journal
from appl.world.registry import resolve_worlds

HISTORY_SECONDS = 6.0  # how far back a takeover can rewind (the protocol allows 5 s)
DRIVE_HOLD = 0.5  # s of wall time a drive command holds; then the person's command is zero (a dropped page)


def check_world_spec(spec: str, root: Path) -> str:
    """A world spec the page may ask for: a barn:/gen:/course: spec, or a world file under `root`."""
    spec = spec.strip()
    if not spec:
        raise ProtocolError("world.spec is empty; e.g. gen:seed=3 or course:appld")
    if spec.split(":", 1)[0] in ("barn", "gen", "course"):
        return spec
    if "/" not in spec and "\\" not in spec and not spec.lower().endswith((".yaml", ".yml", ".json")):
        return spec  # not a path: resolve_worlds refuses it with the list of accepted forms
    path = (root / spec).resolve()
    if not path.is_relative_to(root.resolve()):
        raise ProtocolError(f"world file {spec!r} is outside {root}; the page may open world files under it only")
    return str(path)


class Session:
    """The one simulation the pages watch and drive.

    world: the first world spec. out: the dataset folder (created, appended to). policy: --policy (see
    `make_policy`). seed: the first trial's seed (each new trial adds one). barn: the BARN folder. speed: the
    first speed factor. time_limit: seconds of simulated time per trial. root: the folder world files may be
    opened from."""

    def __init__(self, world: str, out: str | Path, policy: str | None = None, seed: int = 0,
                 barn: str | None = None, speed: float = 1.0, time_limit: float = 100.0, root: str | Path = "."):
        self.lock = threading.RLock()
        self.barn = barn
        self.root = Path(root)
        self.cfg = EpisodeConfig(time_limit=time_limit)
        self.ds = InteractionDataset(out, laser={"beams": self.cfg.laser.beams}, create=True)
        self.recovered = recover_journal(self.ds)
        self.policy_arg = policy
        self.policy = make_policy(policy)
        self.policy_label = Path(policy).name if policy else "default"
        self.seed0 = seed
        self.n_trials = 0
        self.speed = float(speed)
        self.paused = False
        self.mode = "idle"
        self.rec: LiveRecording | None = None  # demonstration / intervention in progress
        self.watch: LiveRecording | None = None  # observation in progress (kept open during a takeover)
        self.fbrec: FeedbackRecording | None = None  # APPLE's decision steps and signals while the policy drives
        self.message = f"recovered {len(self.recovered)} recording(s) of a killed session" if self.recovered else ""
        self.job: Job | None = None
        self.job_version = 0
        self.compare: dict | None = None
        self.learned: str | None = None
        self.last_outcome: dict | None = None
        self.tick_ms = deque(maxlen=100)
        self.rtf = 0.0
        self._rtf_window: deque = deque()
        self.drive = (0.0, 0.0, 0.0, 0)  # the person's (v, w), when it arrived (monotonic), its sequence number
        self.pending_feedback = 0
        self.feedback_count = {"up": 0, "down": 0, "scores": 0, "last_score": None}
        self.running = False
        self._thread: threading.Thread | None = None
        self.set_world(world, trusted=True)

    # ------------------------------------------------------------------------------------------- world, trials
    def set_world(self, spec: str, trusted: bool = False) -> None:
        """Load a world; `trusted` (the command line's) may be a world file anywhere, a page's only under root."""
        spec = spec.strip() if trusted else check_world_spec(spec, self.root)
        worlds = resolve_worlds(spec, barn_root=self.barn)
        if len(worlds) != 1:
            raise ProtocolError(f"world {spec!r} gives {len(worlds)} worlds; pick one (e.g. gen:seed=3, barn:12)")
        with self.lock:
            self._end_recordings("world changed")
            self.world_spec, self.world = spec, worlds[0]
            self.world_epoch = getattr(self, "world_epoch", 0) + 1
            self.mode = "idle"
            self._new_sim()

    def _new_sim(self, trial: bool = False) -> None:
        """A fresh simulation of the current world; `trial`: a new trial (the next seed), else the view only."""
        if trial:
            self.n_trials += 1
        self.sim = Simulation(self.world, self.seed0 + max(0, self.n_trials - 1), self.cfg, self.policy.space)
        self.trail: list[tuple[float, float, float]] = []
        self.trail_epoch = getattr(self, "trail_epoch", 0) + 1
        self.thetas: list[list[float]] = [[0.0, *map(float, self.sim.theta)]]
        self.history: deque = deque()
        self.next_policy = 0.0
        self.wall_anchor, self.sim_anchor = time.monotonic(), 0.0
        self.scan = self.sim.sense().copy()
        self.tick_index = 0
        self.policy.reset()

    def _meta(self) -> dict:
        return {"world": self.world.name, "world_spec": self.world_spec, "seed": self.sim.seed,
                "nav_bounds": list(self.world.bounds), "policy": self.policy_label}

    def start(self, mode: str) -> None:
        with self.lock:
            self._end_recordings("new trial")
            self._new_sim(trial=True)
            self.mode = mode
            self.last_outcome = None
            if mode == "auto":
                self._start_watch()
            else:
                self.rec = LiveRecording("demonstration", {**self._meta(), "driver": "browser"}, self.ds.root)
            self.paused = False
            self._anchor()

    def _start_watch(self) -> None:
        meta = self._meta()
        self.watch = LiveRecording("observation", meta, self.ds.root)
        self.fbrec = FeedbackRecording({**meta, **decision_meta(self.policy, self.cfg.policy_period),
                                        "driver": "browser"}, self.ds.root)

    def _end_feedback(self, **meta) -> None:
        if self.fbrec is not None:
            saved = self.fbrec.close(self.ds, **meta)
            if saved:
                self.message = f"saved feedback segment(s) {', '.join(map(str, saved))}; " + self.message
            self.fbrec = None

    def _anchor(self) -> None:
        self.wall_anchor, self.sim_anchor = time.monotonic(), self.sim.t

    def _end_recordings(self, why: str) -> None:
        sim = getattr(self, "sim", None)
        outcome = (sim.outcome or why) if sim is not None else why
        t = sim.t if sim is not None else 0.0
        if self.rec is not None:
            i = self.rec.close(self.ds, outcome=outcome, time=t)
            if i is not None:
                self.message = f"saved {self.ds.index['segments'][i]['kind']} segment {i}"
            self.rec = None
        if self.watch is not None:
            if self.mode == "takeover":
                self.watch.close_at_takeover(self.ds, self.takeover_reset_t)
            else:
                i = self.watch.close(self.ds, outcome=outcome, time=t)
                if i is not None and not self.message.startswith("saved"):
                    self.message = f"saved {self.ds.index['segments'][i]['kind']} segment {i}"
            self.watch = None
        self._end_feedback(outcome=outcome, time=t)
        self.mode = "idle"

    def stop(self) -> None:
        with self.lock:
            self.message = ""
            self._end_recordings("stopped")

    # ------------------------------------------------------------------------------------------- the loop
    def _person_command(self) -> tuple[float, float]:
        v, w, wall, _ = self.drive
        if time.monotonic() - wall > DRIVE_HOLD:
            return (0.0, 0.0)
        return (v, w)

    def step(self) -> None:
        """One controller tick of the current mode, recorded (call with the lock held)."""
        sim = self.sim
        t0 = time.perf_counter()
        if self.mode == "auto" and sim.t + 1e-9 >= self.next_policy:
            obs = sim.observe()
            theta = sim.set_params(self.policy(obs))
            self.next_policy += self.cfg.policy_period
            if self.fbrec is not None:
                self.fbrec.add(sim.t, obs.scan, obs.pose, obs.velocity, sim.cmd, self.world.goal, sim.nav.plan,
                               theta=theta, arm=int(getattr(self.policy, "last_arm", -1)))
            if np.any(theta != self.thetas[-1][1:]):
                self.thetas.append([sim.t, *map(float, theta)])
        scan = sim.sense().copy()
        pose, vel = sim.odometry()
        vel = np.array(vel)
        t = sim.t
        cmd = None if self.mode == "auto" else self._person_command()
        self.applied_seq = self.drive[3] if cmd is not None else 0
        sim.tick(cmd)
        fb, self.pending_feedback = self.pending_feedback, 0
        target = self.rec if self.mode in ("drive", "takeover") else self.watch
        if target is not None:
            target.add(t, scan, pose, vel, sim.cmd, self.world.goal, sim.nav.plan, fb)
        self.scan = scan
        s = sim.robot.state
        self.trail.append((round(s.x, 3), round(s.y, 3), round(s.v, 2)))
        self.history.append((sim.t, s.x, s.y, s.yaw, len(self.trail)))
        while self.history and self.history[0][0] < sim.t - HISTORY_SECONDS:
            self.history.popleft()
        self.tick_index += 1
        self.tick_ms.append((time.perf_counter() - t0) * 1e3)
        if sim.done:
            self.last_outcome = {"outcome": sim.outcome, "time": round(sim.t_end, 2), "mode": self.mode}
            self._end_recordings(sim.outcome)
            self.message = f"{sim.outcome} after {sim.t_end:.1f} s; " + self.message

    def run(self, stop: threading.Event) -> None:
        """The simulation thread: keeps simulated time at speed x wall time while a trial runs."""
        dt = self.sim.ctrl_dt
        while not stop.is_set():
            with self.lock:
                active = self.mode != "idle" and not self.paused and not self.sim.done
                if not active:
                    self._anchor()
                    wait = 0.02
                else:
                    now = time.monotonic()
                    target = self.sim_anchor + (now - self.wall_anchor) * self.speed
                    if self.mode != "idle" and self.sim.t + 1e-9 < target:
                        self.step()  # one tick per hold of the lock: the pages can see every tick
                    if self.mode != "idle" and self.sim.t + 1e-9 < target - 0.5:  # too far behind: drop the debt
                        self._anchor()
                    w = self._rtf_window
                    w.append((now, self.sim.t))
                    while w and w[0][0] < now - 3.0:  # the last 3 s of wall time
                        w.popleft()
                    if len(w) > 10 and w[-1][0] > w[0][0] + 0.5:
                        self.rtf = (w[-1][1] - w[0][1]) / (w[-1][0] - w[0][0])
                    wait = max(0.0, (self.sim.t - self.sim_anchor) / self.speed + self.wall_anchor - time.monotonic())
                    wait = min(wait, dt)
                if self.job is not None and self.job.poll():
                    self._job_changed()
            stop.wait(max(wait, 0.001))  # behind or not, let the message and frame threads take the lock

    def start_thread(self) -> None:
        # torch for a later Deploy, imported now in the background (it takes seconds on a loaded machine)
        threading.Thread(target=lambda: __import__("appl.policies.files"), name="appl-ui-warm", daemon=True).start()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.run, args=(self._stop,), name="appl-ui-sim", daemon=True)
        self._thread.start()

    def shutdown(self) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=5)
        with self.lock:
            if self.job is not None:
                self.job.cancel()
            self._end_recordings("server stopped")

    # ------------------------------------------------------------------------------------------- messages
    def handle(self, msg: dict) -> None:
        """Act on one checked message (protocol.parse_message); ApplError for one that does not apply now."""
        kind = msg["type"]
        if kind == "drive":  # one atomic assignment, no lock: a busy simulation thread cannot delay it
            self.drive = (float(msg["v"]), float(msg["w"]), time.monotonic(), int(msg.get("seq", 0)))
            return
        if kind == "deploy":  # reading the policy file (torch) must not stop the simulation thread
            self.deploy(msg.get("path") or self.learned)
            return
        with self.lock:
            if kind == "pause":
                self.paused = bool(msg["paused"])
                self._anchor()
            elif kind == "speed":
                self.speed = float(msg["value"])
                self._anchor()
            elif kind == "world":
                self.set_world(msg["spec"])
                self.message = f"world {self.world.name}"
            elif kind == "start":
                self.message = ""
                self.start(msg["mode"])
            elif kind == "stop":
                self.stop()
            elif kind == "takeover":
                self.takeover(msg["kind"], float(msg.get("rewind", 0.0)))
            elif kind == "rewind":
                self.rewind(float(msg["seconds"]))
            elif kind == "handback":
                self.handback()
            elif kind == "feedback":
                self.feedback(int(msg["value"]))
            elif kind == "score":
                self.score(float(msg["value"]))
            elif kind == "learn":
                self.learn(msg["learner"], msg.get("budget", "full"))
            elif kind == "cancel":
                if self.job is None or self.job.state != "running":
                    raise ProtocolError("nothing to cancel: no learning or comparison is running")
                self.job.cancel()
                self.job_version += 1
                self.message = f"{self.job.label} cancelled"

    def takeover(self, kind: str, rewind: float) -> None:
        if self.mode != "auto" or self.sim.done:
            raise ProtocolError("take over works while the robot drives itself: press Watch first")
        self.takeover_kind = kind
        self.takeover_t = self.sim.t
        self.takeover_history = list(self.history)
        s = self.sim.robot.state
        self.takeover_state = [float(s.x), float(s.y), float(s.yaw)]
        self._end_feedback(ended="takeover")  # what the policy did until now; the person drives from here
        self.mode = "takeover"
        self._reset_to(rewind)
        self.message = f"you drive (type {kind}); hand back with H"

    def _reset_to(self, rewind: float) -> None:
        """Put the robot back `rewind` s before the takeover (standing still), start the intervention anew."""
        hist = self.takeover_history
        back = [h for h in hist if h[0] <= self.takeover_t - rewind + 1e-9]
        t_r, x, y, yaw, n_trail = back[-1] if back else (hist[0] if hist else
                                                          (self.sim.t, *self.takeover_state, len(self.trail)))
        sim = self.sim
        st = sim.robot.state
        st.x, st.y, st.yaw, st.v, st.w = x, y, yaw, 0.0, 0.0
        sim.robot._v = sim.robot._w = 0.0
        sim.scan = None
        self.scan = sim.sense().copy()
        del self.trail[n_trail:]
        self.trail_epoch += 1
        self.takeover_reset_t = t_r
        if self.rec is not None:
            self.rec.discard()
        self.rec = LiveRecording("intervention", {
            **self._meta(), "type": self.takeover_kind, "reset_state": [x, y, yaw], "t": sim.t,
            "trigger_state": self.takeover_state, "onset": t_r, "reset_t": t_r, "rewind": rewind,
            "driver": "browser"}, self.ds.root)
        self.drive = (0.0, 0.0, 0.0, 0)
        self._anchor()

    def rewind(self, seconds: float) -> None:
        if self.mode != "takeover":
            raise ProtocolError("rewind works during a takeover (press A or B while the robot drives itself)")
        self._reset_to(seconds)

    def handback(self) -> None:
        if self.mode != "takeover":
            raise ProtocolError("nothing to hand back: you are not driving a takeover")
        rec, self.rec = self.rec, None
        i = rec.close(self.ds) if rec is not None else None
        if self.watch is not None:
            self.watch.close_at_takeover(self.ds, self.takeover_reset_t)
        self._start_watch()
        self.mode = "auto"
        self.next_policy = self.sim.t
        self.message = f"handed back; intervention saved as segment {i}" if i is not None else \
            "handed back; the takeover had no steps, nothing saved"
        self._anchor()

    def feedback(self, value: int) -> None:
        if value == 0:
            raise ProtocolError("feedback.value must be -1 (thumbs down) or +1 (thumbs up)")
        if self.mode == "idle":
            raise ProtocolError("feedback needs a running trial: press Watch first")
        self.pending_feedback = value
        self.feedback_count["up" if value > 0 else "down"] += 1
        if self.mode == "auto" and self.fbrec is not None:
            self.fbrec.signal(self.sim.t, "discrete", 1.0 if value > 0 else 0.0)

    def score(self, value: float) -> None:
        target = self.rec if self.mode in ("drive", "takeover") else self.watch
        if target is None:
            raise ProtocolError("the score slider needs a running trial: press Watch first")
        target.score(self.sim.t, value)
        if self.mode == "auto" and self.fbrec is not None:
            self.fbrec.signal(self.sim.t, "continuous", (value + 1.0) / 2.0)  # APPLE's scores are in [0, 1]
        self.feedback_count["scores"] += 1
        self.feedback_count["last_score"] = value

    # ------------------------------------------------------------------------------------------- jobs
    def _check_idle_job(self) -> None:
        if self.job is not None and self.job.state == "running":
            raise ProtocolError(f"{self.job.label} is still running; wait for it or cancel it")

    def learn(self, learner: str, budget: str) -> None:
        if learner not in LEARNERS:
            raise ProtocolError(f"unknown learner {learner!r}; this server has {', '.join(LEARNERS)}")
        if budget not in BUDGETS:
            raise ProtocolError(f"unknown budget {budget!r}; use {', '.join(BUDGETS)}")
        self._check_idle_job()
        spec = LEARNERS[learner]
        have = sum(1 for e in self.ds.index["segments"] if e["kind"] == spec.kinds[0])
        if not have:
            raise ProtocolError(f"{spec.label} needs at least one {spec.kinds[0]} segment; record one first")
        path = next_policy_path(self.ds.root / "policies", learner)
        self.job = Job("learn", learn_job, (str(self.ds.root), learner, budget, str(path), self.seed0),
                       f"{learner} ({budget})")
        self.job_version += 1
        self.message = f"learning {spec.label}..."

    def deploy(self, path: str | None) -> None:
        """Load a learned policy (without the lock), then let it drive and compare it with the old one."""
        if not path:
            raise ProtocolError("nothing to deploy: learn a policy first")
        p = Path(path)
        if not p.resolve().is_relative_to(self.ds.root.resolve()):
            raise ProtocolError(f"deploy: {path!r} is not a policy learned in this dataset")
        from appl.policies.files import load_policy

        new = load_policy(p)
        with self.lock:
            self._deploy(new, p)

    def _deploy(self, new, p: Path) -> None:
        self._check_idle_job()
        old_arg = self.policy_arg
        self.policy, self.policy_arg, self.policy_label = new, str(p), p.name
        self.job = Job("compare", compare_job, (self.world_spec, self.barn, {
            f"old: {Path(old_arg).name if old_arg else 'default'}": old_arg, f"new: {p.name}": str(p)},
            self.sim.seed, self.cfg.time_limit), "compare old vs new")
        self.job_version += 1
        self.compare = None
        self.start("auto")
        self.message = f"deployed {p.name}; it drives now, old vs new runs in the background"

    def _job_changed(self) -> None:
        job = self.job
        self.job_version += 1
        if job.state == "done" and job.kind == "learn":
            self.learned = job.result["path"]
            self.message = f"learned {Path(self.learned).name}: press Deploy"
        elif job.state == "done" and job.kind == "compare":
            self.compare = job.result
            self.message = "old vs new: " + ", ".join(f"{k} {v['outcome']} {v['time']:.1f} s"
                                                       for k, v in job.result["runs"].items())
        elif job.state == "error":
            self.message = job.error

    # ------------------------------------------------------------------------------------------- the view
    def world_message(self) -> dict:
        w = self.world
        from appl.world.courses import COURSES

        picks = [f"gen:seed={k}" for k in range(5)] + [f"course:{c}" for c in COURSES]
        try:
            from appl.world.barn import find_barn_root

            find_barn_root(self.barn)
            picks += [f"barn:{k}" for k in (0, 50, 100, 150, 200, 250, 299)]
        except ApplError:
            pass
        space = self.policy.space
        return {"type": "world", "epoch": self.world_epoch, "spec": self.world_spec, "name": w.name,
                "circles": np.round(w.circles, 3).tolist(), "segments": np.round(w.segments, 3).tolist(),
                "bounds": list(w.bounds), "start": [w.start.x, w.start.y, w.start.yaw], "goal": list(w.goal),
                "footprint": [self.cfg.jackal.length, self.cfg.jackal.width], "picks": picks,
                "params": [{"name": p.name, "low": p.low, "high": p.high} for p in space.params],
                "learners": {k: v.label for k, v in LEARNERS.items()}, "budgets": list(BUDGETS),
                "limits": {"v": self.cfg.jackal.max_v, "w": self.cfg.jackal.max_w}}

    def frame(self, view: dict) -> dict:
        """The state for one page; `view` remembers what that page already has (trail, thetas, costmap)."""
        sim = self.sim
        s = sim.robot.state
        out = {"type": "frame", "tick": self.tick_index, "t": round(sim.t, 3), "pose": [s.x, s.y, s.yaw],
               "vel": [round(s.v, 3), round(s.w, 3)], "cmd": [round(sim.cmd[0], 3), round(sim.cmd[1], 3)],
               "mode": self.mode, "paused": self.paused, "speed": self.speed, "policy": self.policy_label,
               "theta": [round(float(x), 4) for x in sim.theta], "message": self.message,
               "drive_seq": getattr(self, "applied_seq", 0), "outcome": self.last_outcome,
               "stats": {"rtf": round(self.rtf, 3), "tick_ms": round(float(np.median(self.tick_ms)), 2)
                         if self.tick_ms else 0.0},
               "feedback": self.feedback_count}
        if view.get("world_epoch") != self.world_epoch:
            view.clear()
            view["world_epoch"] = self.world_epoch
            out["world"] = self.world_message()
        _, hits = scan_points(self.cfg.laser, self.scan, s.x, s.y, s.yaw)
        hits = hits[::3]
        hits = hits[np.all(np.isfinite(hits), axis=1)]
        out["laser"] = np.round(hits, 2).tolist()
        plan = sim.nav.plan
        out["plan"] = [] if plan is None else np.round(plan[::3], 2).tolist()
        if view.get("trail_epoch") != self.trail_epoch:
            view["trail_epoch"], view["trail_n"], view["theta_n"] = self.trail_epoch, 0, 0
            out["trail_reset"] = True
        out["trail"] = self.trail[view["trail_n"]:]
        view["trail_n"] = len(self.trail)
        out["thetas"] = self.thetas[view["theta_n"]:]
        view["theta_n"] = len(self.thetas)
        local = sim.nav.local
        now = time.monotonic()
        if view.get("cm_version") != local.version and now - view.get("cm_wall", 0.0) > 0.2:
            view["cm_version"], view["cm_wall"] = local.version, now
            c = local.costs[::2, ::2]  # (x, y) cells at 2x the resolution
            out["costmap"] = {"ox": local.ox, "oy": local.oy, "res": local.res * 2, "nx": c.shape[0],
                              "ny": c.shape[1], "data": base64.b64encode(np.ascontiguousarray(c.T).tobytes()).decode()}
        rec = self.rec if self.mode in ("drive", "takeover") else self.watch
        out["rec"] = {"kind": rec.kind if rec else None, "steps": len(rec) if rec else 0,
                      "type": getattr(self, "takeover_kind", None) if self.mode == "takeover" else None}
        counts: dict[str, int] = {}
        for e in self.ds.index["segments"]:
            counts[e["kind"]] = counts.get(e["kind"], 0) + 1
        out["dataset"] = {"path": str(self.ds.root), "counts": counts, "n": len(self.ds)}
        if view.get("job_version") != self.job_version:
            view["job_version"] = self.job_version
            out["job"] = self.job.status() if self.job else None
            out["compare"] = self.compare
            out["learned"] = self.learned
        elif self.job is not None and self.job.state == "running" and now - view.get("job_wall", 0.0) > 0.5:
            view["job_wall"] = now
            out["job"] = self.job.status()
        if not math.isfinite(out["stats"]["rtf"]):
            out["stats"]["rtf"] = 0.0
        return out
