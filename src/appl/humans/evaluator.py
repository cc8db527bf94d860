"""A simulated person who gives evaluative feedback (APPLE, seed Sec. 6): a bystander who will not take the
joystick, watches the robot under a parameter policy and now and then says "good job" or "bad job" (discrete,
e = 1 / 0) or gives a score in [0, 1] (continuous).

What the person judges is only what a bystander sees: how fast the robot makes progress along the course
compared with what the free space around it allows (the person's own sense of a safe speed: their
`HumanTraits` speed for that clearance, the speed they would drive), and conspicuous trouble: hesitating
(standing still), spinning in place, backing up, almost touching an obstacle. They never see costmaps, plans,
parameters or the planner's scores.

Every `look_every` seconds the person forms an impression of the last `impression` seconds:
  ratio = progress along their path / (seconds x the speed the clearance allows, averaged over the window)
  score = min(1, ratio / good_ratio), set to 0 on a near miss and capped at 0.2 when hesitating, spinning or
  backing up.
The behaviour is notably good when ratio >= good_ratio without trouble, notably bad when ratio <= bad_ratio or
on trouble. Only notable moments get a signal (continuous people also score a notable change of their score
since the last signal, >= `score_change`), at most one per `min_gap` seconds and only with probability
`attentiveness`; the signal arrives after a reaction delay drawn uniformly in reaction_delay +- delay_jitter
(clipped to 0.5-1.5 s). Mistakes: a discrete signal is the wrong button with probability `error_rate`; a
continuous score carries Gaussian noise of std `score_noise`. The first `impression` seconds (the robot has not
shown anything yet) are not judged. Signals are credited to decisions by appl.datasets.feedback.credit, whose
default window [t - 3.5 s, t - 0.5 s] spans this person's reaction delay and impression, the same rule as for
real people.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from appl.datasets.feedback import decision_meta
from appl.datasets.interaction import FEEDBACK_TYPES, Segment, SegmentRecorder
from appl.episode.runner import EpisodeConfig, EpisodeResult, Simulation
from appl.humans.teleop import HumanTraits, SimulatedTeleoperator
from appl.policies.base import ParameterPolicy
from appl.world.world import World


@dataclass
class EvaluatorTraits:
    """The simulated evaluator's traits (all seeded through the evaluator's seed).

    feedback: "discrete" (1 good / 0 bad) or "continuous" (a score in [0, 1]).
    reaction_delay: mean seconds from the end of the judged behaviour to the signal.
    delay_jitter: the delay is uniform in reaction_delay +- this, clipped to [0.5, 1.5] s.
    impression: seconds of driving one judgement is about.
    look_every: seconds between two judgements.
    min_gap: the fewest seconds between two signals.
    attentiveness: probability that a notable moment gets a signal.
    good_ratio: progress at least this share of what the clearance allows is notably good.
    bad_ratio: progress at most this share is notably bad.
    score_change: continuous: a change of the score this large since the last signal is notable too.
    error_rate: discrete: probability of pressing the wrong button.
    score_noise: continuous: std of the noise on a score.
    near_miss: footprint clearance (m) the person sees as almost touching.
    stand_speed: speed (m/s) below which the robot looks like it is hesitating.
    stand_seconds: hesitation: standing this long within the impression.
    spin_rate: spinning: |w| above this (rad/s) while standing.
    human: the person's sense of speed and their path (humans.teleop.HumanTraits).
    """

    feedback: str = "discrete"
    reaction_delay: float = 1.0
    delay_jitter: float = 0.3
    impression: float = 2.0
    look_every: float = 0.5
    min_gap: float = 2.5
    attentiveness: float = 0.8
    good_ratio: float = 0.75
    bad_ratio: float = 0.35
    score_change: float = 0.3
    error_rate: float = 0.05
    score_noise: float = 0.1
    near_miss: float = 0.05
    stand_speed: float = 0.05
    stand_seconds: float = 1.0
    spin_rate: float = 0.8
    human: HumanTraits = dataclasses.field(default_factory=HumanTraits)

    def check(self) -> None:
        if self.feedback not in FEEDBACK_TYPES:
            raise ValueError(f"feedback must be one of {FEEDBACK_TYPES}, got {self.feedback!r}")
        lo, hi = self.reaction_delay - self.delay_jitter, self.reaction_delay + self.delay_jitter
        if not (0.5 <= self.reaction_delay <= 1.5) or self.delay_jitter < 0:
            raise ValueError(f"reaction_delay {self.reaction_delay} must be in [0.5, 1.5] s with jitter >= 0 "
                             f"(the delay range is {lo:g}..{hi:g} s, clipped to 0.5..1.5)")
        if not (0 <= self.bad_ratio < self.good_ratio):
            raise ValueError(f"need 0 <= bad_ratio ({self.bad_ratio}) < good_ratio ({self.good_ratio})")
        for name in ("attentiveness", "error_rate"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be a probability in [0, 1], got {getattr(self, name)}")
        if self.min_gap <= 0 or self.impression <= 0 or self.look_every <= 0:
            raise ValueError("min_gap, impression and look_every must be positive seconds")


class SimulatedEvaluator:
    """Watches one run at a time and gives evaluative feedback; `watch` records it as a "feedback" segment."""

    def __init__(self, world: World, traits: EvaluatorTraits | None = None, seed: int = 0):
        self.world = world
        self.traits = traits or EvaluatorTraits()
        self.traits.check()
        self.seed = seed
        self.person = SimulatedTeleoperator(world, self.traits.human, seed)  # their path and sense of speed

    def _progress(self, x: float, y: float) -> float:
        p = self.person
        return float(p._s[int(np.argmin(np.hypot(p.path[:, 0] - x, p.path[:, 1] - y)))])

    def allowed_speed(self, x: float, y: float) -> float:
        """The speed the person finds right for the clearance at (x, y) (their own driving speed there)."""
        h = self.traits.human
        c = self.person.clearance(x, y)
        frac = np.clip((c - h.slow_clearance) / (h.fast_clearance - h.slow_clearance), 0.15, 1.0)
        return float(h.max_speed * h.conservative * frac)

    def judge(self, window: list[tuple]) -> tuple[float, bool, bool, dict]:
        """(score, notably good, notably bad, what was seen) for the ticks (t, x, y, v, w, clearance, progress)
        of one impression."""
        tr = self.traits
        t0, t1 = window[0][0], window[-1][0]
        span = max(t1 - t0, 1e-6)
        progress = window[-1][6] - window[0][6]
        allowed = float(np.mean([self.allowed_speed(w[1], w[2]) for w in window]))
        ratio = progress / (span * max(allowed, 1e-3))
        v = np.array([w[3] for w in window])
        om = np.array([w[4] for w in window])
        dt = span / max(len(window) - 1, 1)
        standing = np.abs(v) < tr.stand_speed
        near = min(w[5] for w in window) < tr.near_miss
        spinning = bool(np.sum(standing & (np.abs(om) > tr.spin_rate)) * dt >= tr.stand_seconds)
        hesitating = bool(np.sum(standing) * dt >= tr.stand_seconds)
        backing = bool(np.mean(v) < -tr.stand_speed)
        trouble = near or spinning or hesitating or backing
        score = float(np.clip(ratio / tr.good_ratio, 0.0, 1.0))
        if near:
            score = 0.0
        elif trouble:
            score = min(score, 0.2)
        seen = {"ratio": ratio, "near_miss": near, "spinning": spinning, "hesitating": hesitating,
                "backing_up": backing}
        return score, ratio >= tr.good_ratio and not trouble, ratio <= tr.bad_ratio or trouble, seen

    def watch(self, policy: ParameterPolicy, seed: int = 0, config: EpisodeConfig | None = None,
              meta: dict | None = None) -> tuple[Segment, EpisodeResult]:
        """Run `policy` once with this person watching. Returns the feedback segment (one row per decision
        step: the meta-observation inputs, the parameter set in force and its library index `policy.last_arm`
        if the policy has one; the signals with their arrival times) and the run's result."""
        tr = self.traits
        cfg = config or EpisodeConfig()
        rng = np.random.default_rng([self.seed, seed])
        sim = Simulation(self.world, seed, cfg, policy.space)
        policy.reset()
        hl, hw = cfg.jackal.length / 2, cfg.jackal.width / 2
        rec = SegmentRecorder("feedback", {
            "world": self.world.name, "seed": seed, "nav_bounds": list(self.world.bounds),
            "policy": getattr(policy, "name", type(policy).__name__), "feedback_type": tr.feedback,
            **decision_meta(policy, cfg.policy_period),
            "evaluator": {**dataclasses.asdict(tr), "seed": self.seed}, **(meta or {})})
        seen: deque[tuple] = deque()
        pending: deque[tuple[float, float]] = deque()
        next_policy, next_look, last_signal, last_score = 0.0, tr.impression, -math.inf, None
        while not sim.done:
            if sim.t + 1e-9 >= next_policy:
                obs = sim.observe()
                theta = sim.set_params(policy(obs))
                rec.add(sim.t, obs.scan, obs.pose, obs.velocity, sim.cmd, self.world.goal, sim.nav.plan,
                        theta=theta, arm=int(getattr(policy, "last_arm", -1)))
                next_policy += cfg.policy_period
            sim.tick()
            while pending and pending[0][0] <= sim.t + 1e-9:
                rec.signal(*pending.popleft())
            s = sim.robot.state
            t = sim.t
            seen.append((t, s.x, s.y, s.v, s.w, sim.geometry.clearance(s.x, s.y, s.yaw, hl, hw, 0.5),
                         self._progress(s.x, s.y)))
            while seen and seen[0][0] < t - tr.impression - 1e-9:
                seen.popleft()
            if sim.done or t + 1e-9 < next_look:
                continue
            next_look += tr.look_every
            score, good, bad, _ = self.judge(list(seen))
            changed = tr.feedback == "continuous" and last_score is not None and \
                abs(score - last_score) >= tr.score_change
            delay = float(np.clip(tr.reaction_delay + rng.uniform(-tr.delay_jitter, tr.delay_jitter), 0.5, 1.5))
            if not (good or bad or changed) or t + delay - last_signal < tr.min_gap:
                continue
            if rng.random() >= tr.attentiveness:
                continue
            if tr.feedback == "discrete":
                e = 1.0 if (good and not bad) else 0.0 if bad else float(score >= 0.5)
                if rng.random() < tr.error_rate:
                    e = 1.0 - e
            else:
                e = float(np.clip(score + rng.normal(0.0, tr.score_noise), 0.0, 1.0))
            pending.append((t + delay, e))
            last_signal, last_score = t + delay, score
        for te, e in pending:  # the person reacts to the end of the run too
            rec.signal(te, e)
        seg = rec.segment()
        res = sim.result()
        seg.meta.update(outcome=res.outcome, time=res.time)
        return seg, res
