"""Evaluation protocols: which worlds, which start/goal, when a trial ends, and how a trial is scored.

Each protocol is taken from the papers or the benchmark code (sources in the descriptions):

* barn-challenge: the BARN Challenge harness (the-barn-challenge run.py): 100 s timeout, success within 1 m of
  the goal, any contact ends the trial, score = success * OT / clip(AT, 2 OT, 8 OT), OT = reference path / 2 m/s.
* applr-paper: the seed paper, Sec. 7 (APPLR): traversal time with a 50 s limit; a failed trial counts 50 + 20 s;
  40 trials per world. Success is the APPLR code's finish line y > 10 m (Daffan/APPLR wrappers, the paper's era;
  appl_reference Part B 1.3), not a radius around the APPLR goal: that goal lies 5 m beyond the last path cell
  (y = 14.5) as a direction for the planner, and the line y = 10 is just past the obstacle grid (ends at y = 9.5).
* physical-course: the seed paper, Sec. 5 (APPLI physical runs): five trials on a course; a robot that gets stuck
  counts 200 s. Here the time limit is 200 s and a failure counts exactly 200 s (penalty 0 s on top).
* barn-timing: BARN's original benchmark runner (odometry navigation, issue 19): start and goal from the world's
  A* path in the runner's cell conversion (`appl.world.barn.protocol_start_goal`), success within 0.387 m of the
  goal, a movement-start timer that restarts whenever the robot is within 0.316 m of its start, a 50 s cap on that
  timer (a failure counts 50 s), no collision check (contact blocks the base instead of ending the trial).
* ros-jackal: the APPLR code's BARN environment: start from the A* path (not clamped), the planner's goal 5 m past
  the path's end, success past y = 11 m, parameters set once per environment step of 1.13 s of simulated time
  (1 s sleep plus the time the step takes), each setting modelled as ROS's dynamic_reconfigure callbacks, 100 steps
  cap (113 s), no collision check.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from appl.episode.runner import EpisodeConfig
from appl.errors import ApplError

START_GOALS = ("challenge", "applr", "barn-timing", "ros-jackal")
RUNNER_START_GOALS = ("barn-timing", "ros-jackal")  # applied by the harness to worlds loaded with @challenge
CONTACTS = ("end", "block")
OUTCOMES = ("success", "collision", "timeout")


class EvalError(ApplError):
    """Bad input to the evaluation harness. The message names the problem and the fix."""


class RunMismatchError(EvalError):
    """The output folder holds rows of a different evaluation (other policies, worlds, trials or protocol).
    `differs`: the parts of the run's identity that differ ("protocol", "policies", "worlds", ...)."""

    def __init__(self, message: str, differs: tuple[str, ...] = ()):
        super().__init__(message)
        self.differs = tuple(differs)


@dataclass(frozen=True)
class Protocol:
    name: str
    worlds: str  # default world spec
    start_goal: str = "challenge"  # "challenge": the worlds' own start/goal (BARN Challenge); "applr": APPLR's
    time_limit: float = 100.0
    goal_radius: float = 1.0
    success_y: float | None = None  # success when the robot's y passes this line (APPLR); else the goal radius
    failure_penalty: float | None = None  # failed trial time = time_limit + penalty; None: the raw time
    trials: int = 1
    seed: int = 0
    policy_period: float = 1.0  # s between parameter decisions (released APPLR code: 1 s)
    description: str = ""
    # "end": contact ends the trial (collision); "block": no collision check, the obstacle stops the base
    contact: str = "end"
    start_timer_radius: float | None = None  # movement-start timer radius (m); None: the clock starts at t = 0
    reconfigure_on_update: bool = False  # model each parameter update as ROS's dynamic_reconfigure callbacks
    # the goal radius and the movement-start timer read the robot's odometry, not its true pose (BARN's timing
    # runner subscribes to odometry/filtered: dperille/jackal_timer scripts/traversal_timer.py)
    judged_on_odometry: bool = False

    def __post_init__(self) -> None:
        if not self.name or not isinstance(self.name, str):
            raise EvalError("a protocol needs a non-empty name")
        if self.start_goal not in START_GOALS:
            raise EvalError(f"protocol {self.name!r}: start_goal must be one of {START_GOALS}, got {self.start_goal!r}")
        for field_name in ("time_limit", "goal_radius", "policy_period"):
            v = getattr(self, field_name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise EvalError(f"protocol {self.name!r}: {field_name} must be a positive number, got {v!r}")
        pen = self.failure_penalty
        if pen is not None and not (math.isfinite(pen) and pen >= 0):
            raise EvalError(f"protocol {self.name!r}: failure_penalty must be >= 0 or None, got {pen!r}")
        if self.success_y is not None and not math.isfinite(self.success_y):
            raise EvalError(f"protocol {self.name!r}: success_y must be a finite number or None")
        if isinstance(self.trials, bool) or not isinstance(self.trials, int) or self.trials < 1:
            raise EvalError(f"protocol {self.name!r}: trials must be an integer >= 1, got {self.trials!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise EvalError(f"protocol {self.name!r}: seed must be an integer, got {self.seed!r}")
        if self.contact not in CONTACTS:
            raise EvalError(f"protocol {self.name!r}: contact must be one of {CONTACTS}, got {self.contact!r}")
        r = self.start_timer_radius
        if r is not None and not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise EvalError(f"protocol {self.name!r}: start_timer_radius must be a positive number or None, got {r!r}")

    def to_dict(self) -> dict[str, Any]:
        """The protocol's fields; the fields added for the runner protocols are left out at their defaults, so the
        records (and resumable run folders) of the other protocols stay as they were."""
        data = dataclasses.asdict(self)
        for name, default in _LATER_FIELDS.items():
            if data[name] == default:
                del data[name]
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Protocol:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise EvalError(f"protocol record has unknown fields {sorted(unknown)}; it was written by another version")
        return cls(**data)


_LATER_FIELDS: dict[str, Any] = {"contact": "end", "start_timer_radius": None, "reconfigure_on_update": False,
                                 "judged_on_odometry": False}

PROTOCOLS: dict[str, Protocol] = {
    p.name: p
    for p in (
        Protocol(
            "barn-challenge", "barn:all", "challenge", time_limit=100.0, goal_radius=1.0, trials=1,
            description="BARN Challenge: start (-2.25, 3) in the enclosure, goal 10 m ahead, success within 1 m, "
                        "collision ends the trial, 100 s timeout; score = success * OT / clip(AT, 2 OT, 8 OT)"),
        Protocol(
            "applr-paper", "barn:all@applr", "applr", time_limit=50.0, goal_radius=1.0, success_y=10.0,
            failure_penalty=20.0, trials=40,
            description="APPLR paper (seed Sec. 7): APPLR start/goal, success past y = 10 m, 50 s limit, a failed "
                        "trial counts 50 + 20 s, 40 trials per world (use --trials for a quicker look)"),
        Protocol(
            "physical-course", "course:appld", "challenge", time_limit=200.0, goal_radius=1.0,
            failure_penalty=0.0, trials=5,
            description="physical course (seed Sec. 5): five trials on a hand-built course, a failed trial "
                        "(stuck, collision) counts 200 s"),
        Protocol(
            "barn-timing", "barn:all", "barn-timing", time_limit=50.0, goal_radius=0.387, failure_penalty=0.0,
            trials=1, contact="block", start_timer_radius=0.316, judged_on_odometry=True,
            description="BARN's timing runner: start/goal from the A* path (runner cell conversion, start y - 1 m, "
                        "x clamped to [-3.9, -0.5]; goal y + 0.3 m), success within 0.387 m of the goal, the timer "
                        "restarts whenever the robot is within 0.316 m of its start, 50 s cap (a failure counts "
                        "50 s), no collision check (contact blocks), both judged on the odometry"),
        Protocol(
            "ros-jackal", "barn:all", "ros-jackal", time_limit=113.0, goal_radius=1.0, success_y=11.0,
            failure_penalty=0.0, trials=1, policy_period=1.13, contact="block", reconfigure_on_update=True,
            description="the APPLR code's BARN environment: start from the A* path (y - 1 m, not clamped), goal 5 m "
                        "past the path end as a direction, success past y = 11 m, parameters set (as dynamic_"
                        "reconfigure calls) once per 1.13 s step, 100 steps (113 s), no collision check"),
    )
}


def get_protocol(name: str) -> Protocol:
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise EvalError(f"unknown protocol {name!r}; known protocols: {', '.join(PROTOCOLS)}") from None


def list_protocols() -> str:
    """Help text: one protocol per line with its description."""
    import textwrap

    width = max(len(n) for n in PROTOCOLS)
    return "\n".join(textwrap.fill(f"{p.description} [worlds {p.worlds}]", 110, initial_indent=f"  {p.name:<{width}}  ",
                                    subsequent_indent=" " * (width + 4)) for p in PROTOCOLS.values())


def episode_config(protocol: Protocol) -> EpisodeConfig:
    return EpisodeConfig(time_limit=float(protocol.time_limit), goal_radius=float(protocol.goal_radius),
                         success_y=None if protocol.success_y is None else float(protocol.success_y),
                         policy_period=float(protocol.policy_period), contact=protocol.contact,
                         start_timer_radius=None if protocol.start_timer_radius is None
                         else float(protocol.start_timer_radius),
                         reconfigure_on_update=bool(protocol.reconfigure_on_update),
                         judged_on_odometry=bool(protocol.judged_on_odometry))


def worlds_for(protocol: Protocol, spec: str | None = None) -> str:
    """The world spec to evaluate: `spec` (or the protocol's), with the protocol's start/goal applied to BARN and
    generated worlds. An explicit, different @mode in `spec` is an error: the success rule depends on it."""
    spec = (spec or protocol.worlds).strip()
    prefix = spec.partition(":")[0].strip().lower()
    if prefix not in ("barn", "gen"):
        return spec
    body, at, mode = spec.partition("@")
    mode = mode.strip().lower()
    if protocol.start_goal in RUNNER_START_GOALS:  # loaded as @challenge, then moved by `apply_start_goal`
        if at and mode not in ("", "challenge"):
            raise EvalError(f"world spec {spec!r} asks for the @{mode} start/goal but protocol {protocol.name!r} "
                            f"computes its own ({protocol.start_goal}); drop the @ suffix")
        return body.strip()
    if at and mode != protocol.start_goal:
        raise EvalError(f"world spec {spec!r} asks for the @{mode} start/goal but protocol {protocol.name!r} uses "
                        f"@{protocol.start_goal}; drop the @ suffix or choose a protocol with that start/goal")
    return f"{body.strip()}@{protocol.start_goal}" if protocol.start_goal != "challenge" else body.strip()


def apply_start_goal(worlds: list, protocol: Protocol) -> list:
    """The resolved worlds with the protocol's start/goal: the runner protocols move BARN-format worlds to their
    runner's start and goal (`appl.world.barn.protocol_start_goal`); other worlds are an error for them."""
    if protocol.start_goal not in RUNNER_START_GOALS:
        return worlds
    from appl.world.barn import protocol_start_goal
    from appl.world.world import WorldError

    out = []
    for w in worlds:
        try:
            out.append(protocol_start_goal(w, protocol.start_goal))
        except WorldError as exc:
            raise EvalError(f"protocol {protocol.name!r}: {exc}") from None
    return out


def trial_time(row: dict[str, Any], protocol: Protocol) -> float:
    """Traversal time with the protocol's failure rule: a success counts its time; a failure counts
    time_limit + failure_penalty, or its raw time when the protocol has no penalty."""
    outcome = row["outcome"]
    if outcome not in OUTCOMES:
        raise EvalError(f"unknown outcome {outcome!r}; expected one of {OUTCOMES}")
    if outcome == "success" or protocol.failure_penalty is None:
        return float(row["time"])
    return float(protocol.time_limit) + float(protocol.failure_penalty)


def barn_score(success: bool, actual_time: float, optimal_time: float) -> float:
    """BARN Challenge per-trial score: success * OT / clip(AT, 2 OT, 8 OT) (at most 0.5)."""
    if not (optimal_time > 0 and math.isfinite(optimal_time)):
        raise EvalError(f"the optimal time must be a positive number, got {optimal_time!r}")
    if not success:
        return 0.0
    return float(optimal_time / min(max(actual_time, 2.0 * optimal_time), 8.0 * optimal_time))
