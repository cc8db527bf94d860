"""A simulated human who intervenes (APPLI, seed Sec. 5.1): watches the robot under a parameter policy,
takes over when it fails or is clearly suboptimal, resets it to where the problem began and drives a short
teleoperated segment, which is recorded as an intervention.

Triggers (all configurable):
  Type A, failure: the real footprint nearly touches an obstacle (clearance < `collision_margin`), the robot is
  stuck (less than `stuck_progress` m of progress along the person's path in `stuck_seconds`), or a move_base
  recovery behaviour runs.
  Type B, suboptimal: the robot is much slower than the clearance allows (below `slow_ratio` of the speed the
  person would drive there, for `slow_seconds`), or its motion is jerky (`jerk_flips` sign changes of the
  angular command within 2 s).
On a trigger the robot is put back where it was `lookback` seconds before the problem began (standing still;
seed Sec. 5.2: the intervener "drives it back to where they deem the failure or suboptimal behavior to have
begun"), the person drives `segment_seconds` and on until it is `pass_margin` m past where the robot was when the
trigger fired (at most `max_segment_seconds`), then control returns to the policy. The problem begins at the
trigger for a near-collision or a recovery, when progress stalled for "stuck", when the robot became too slow,
and at the start of the 2 s window of a jerky one. `reset_from="trigger", lookback=3` is the other rule
(3 s before the trigger, exactly `segment_seconds`): for a stuck robot that reset it into the stall, so the
intervention never showed the approach to the problem and the approach was watched as fine.

`watch(..., observed=[])` also records the stretches the person watched without intervening, as "observation"
segments (the policy's own driving), minus everything from each intervention's reset point on (at least the
`quiet_margin()` seconds before the trigger), when the problem was already building up.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from appl.datasets.interaction import Segment, SegmentRecorder, sub_segment
from appl.episode.runner import EpisodeConfig, Simulation
from appl.humans.record import record_tick
from appl.humans.teleop import HumanTraits, SimulatedTeleoperator
from appl.policies.base import ParameterPolicy
from appl.world.world import World


@dataclass
class InterventionRules:
    collision_margin: float = 0.03
    stuck_progress: float = 0.3
    stuck_seconds: float = 6.0
    slow_ratio: float = 0.4
    slow_seconds: float = 4.0
    jerk_flips: int = 6
    lookback: float = 2.0
    segment_seconds: float = 6.0
    pass_margin: float = 0.5
    max_segment_seconds: float = 15.0
    reset_from: str = "onset"  # "onset": before the problem began; "trigger": `lookback` s before the trigger
    type_b: bool = True  # False: only imperative (Type A) interventions
    max_interventions: int = 10

    def __post_init__(self) -> None:
        if self.reset_from not in ("onset", "trigger"):
            raise ValueError(f"reset_from must be 'onset' or 'trigger' (got {self.reset_from!r})")

    def window(self) -> float:
        """The longest trigger window: how long before a trigger the problem may have begun."""
        return max(self.stuck_seconds, self.slow_seconds, JERK_WINDOW)

    def quiet_margin(self) -> float:
        """Seconds before a trigger that may already belong to the problem (up to the reset point)."""
        if self.reset_from == "trigger":
            return max(self.window(), self.lookback)
        return self.window() + self.lookback


JERK_WINDOW = 2.0  # seconds of angular commands in which `jerk_flips` sign changes count as jerky


class SimulatedIntervener:
    def __init__(self, world: World, traits: HumanTraits | None = None, rules: InterventionRules | None = None,
                 seed: int = 0):
        self.world = world
        self.rules = rules or InterventionRules()
        self.teleop = SimulatedTeleoperator(world, traits, seed)

    def _progress(self, x: float, y: float) -> float:
        tp = self.teleop
        i = int(np.argmin(np.hypot(tp.path[:, 0] - x, tp.path[:, 1] - y)))
        return float(tp._s[i])

    def watch(self, policy: ParameterPolicy, seed: int = 0, config: EpisodeConfig | None = None,
              observed: list[Segment] | None = None) -> tuple[list[Segment], object]:
        """Run `policy` with this person watching. Returns the recorded interventions and the episode result;
        a list passed as `observed` receives the watched stretches without intervention ("observation")."""
        r = self.rules
        cfg = config or EpisodeConfig()
        sim = Simulation(self.world, seed, cfg, policy.space)
        policy.reset()
        hl, hw = cfg.jackal.length / 2, cfg.jackal.width / 2
        history: deque[tuple[float, float, float, float, float]] = deque()  # t, x, y, yaw, progress
        cmds: deque[tuple[float, float]] = deque()
        slow_since: float | None = None
        segments: list[Segment] = []
        next_policy = 0.0
        meta = {"world": self.world.name, "nav_bounds": list(self.world.bounds), "seed": seed,
                "policy": getattr(policy, "name", type(policy).__name__)}
        watch_rec = SegmentRecorder("observation", meta) if observed is not None else None
        while not sim.done and len(segments) < r.max_interventions:
            if sim.t + 1e-9 >= next_policy:
                sim.set_params(policy(sim.observe()))
                next_policy += cfg.policy_period
            if watch_rec is not None:
                record_tick(sim, watch_rec, self.world.goal)
            else:
                sim.tick()
            if sim.done:
                break
            s = sim.robot.state
            t = sim.t
            prog = self._progress(s.x, s.y)
            history.append((t, s.x, s.y, s.yaw, prog))
            while history and history[0][0] < t - r.window() - r.lookback - 1:
                history.popleft()
            cmds.append((t, sim.cmd[1]))
            while cmds and cmds[0][0] < t - JERK_WINDOW:
                cmds.popleft()
            kind, onset = None, t
            if sim.geometry.clearance(s.x, s.y, s.yaw, hl, hw, 0.2) < r.collision_margin:
                kind = "A"
            elif sim.nav.active_recovery is not None:
                kind = "A"
            else:
                old = [h for h in history if h[0] <= t - r.stuck_seconds]
                if old and prog - old[-1][4] < r.stuck_progress:
                    kind, onset = "A", t - r.stuck_seconds
            if kind is None and r.type_b:
                want, _ = self.teleop.decide(np.array([s.x, s.y, s.yaw]))
                slow_since = (slow_since if slow_since is not None else t) if s.v < r.slow_ratio * want else None
                w = np.array([c[1] for c in cmds])
                flips = int(np.sum(np.diff(np.sign(w[np.abs(w) > 0.05])) != 0)) if len(w) > 2 else 0
                if slow_since is not None and t - slow_since >= r.slow_seconds:
                    kind, onset = "B", slow_since
                elif flips >= r.jerk_flips:
                    kind, onset = "B", t - JERK_WINDOW
            if kind is None:
                continue
            if r.reset_from == "trigger":
                onset = t
            back = [h for h in history if h[0] <= onset - r.lookback]
            reset = back[-1] if back else history[0]
            if watch_rec is not None:
                _keep_quiet(watch_rec, min(reset[0], t - r.quiet_margin()), observed)
                watch_rec = SegmentRecorder("observation", meta)
            trigger_state = [float(s.x), float(s.y), float(s.yaw)]  # `s` is the live state, reset below
            seg = self._take_over(sim, kind, reset, seed + len(segments), past=prog)
            seg.meta.update(onset=onset, reset_t=reset[0], trigger_state=trigger_state)
            segments.append(seg)
            next_policy = sim.t  # the policy is asked again at once, then every policy_period
            history.clear()
            cmds.clear()
            slow_since = None
        if watch_rec is not None:
            _keep_quiet(watch_rec, sim.t if sim.outcome == "success" else sim.t - r.quiet_margin(), observed)
        return segments, sim.result()

    def _take_over(self, sim: Simulation, kind: str, reset: tuple, seed: int, past: float) -> Segment:
        """Reset the robot to `reset` and let the person drive for `segment_seconds` and until `pass_margin` m
        beyond path progress `past` (where the robot was at the trigger); record it."""
        _, x, y, yaw, _ = reset
        st = sim.robot.state
        st.x, st.y, st.yaw, st.v, st.w = x, y, yaw, 0.0, 0.0
        sim.robot._v = sim.robot._w = 0.0
        sim.scan = None
        tp = self.teleop
        tp._progress = self._progress(x, y)
        tp._queue.clear()
        tp._current = (0.0, 0.0)
        rec = SegmentRecorder("intervention", {"type": kind, "world": self.world.name, "reset_state": [x, y, yaw],
                                               "t": sim.t, "nav_bounds": list(self.world.bounds), "seed": seed})
        r = self.rules
        t0 = sim.t
        while not sim.done and sim.t < t0 + r.segment_seconds:
            record_tick(sim, rec, self.world.goal, tp.command)
        if r.reset_from == "onset":  # on past the problem: the teleoperation "avoids the problematic behavior"
            while not sim.done and sim.t < t0 + r.max_segment_seconds and \
                    self._progress(sim.robot.state.x, sim.robot.state.y) < past + r.pass_margin:
                record_tick(sim, rec, self.world.goal, tp.command)
        return rec.segment()


def _keep_quiet(rec: SegmentRecorder, t_until: float, out: list[Segment]) -> None:
    """Append the recorder's steps before `t_until` (if any) to `out` as one observation segment."""
    if not len(rec):
        return
    seg = rec.segment()
    n = int(np.searchsorted(seg.t, t_until, side="left"))
    if n > 0:
        out.append(seg if n == len(seg) else sub_segment(seg, 0, n))


def collect_interventions(world: World, policy: ParameterPolicy, intervener: SimulatedIntervener, seed: int = 0,
                          config: EpisodeConfig | None = None) -> list[Segment]:
    segments, _ = intervener.watch(policy, seed, config)
    return segments

