"""Parameter policies: pi(s_t) -> theta_t (seed Sec. 3, Alg. 1).

A policy is asked for parameters every `period` seconds with the current meta-observation. The trivial policy
is a fixed parameter set. Whatever a policy returns passes `ParamSpace.validate(..., "clip")` in the navigation
stack, so the planner only ever sees parameters inside Theta.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from appl.nav.params import APPL_SPACE, ParamSpace


@dataclass
class MetaObservation:
    """What a parameter policy sees at a decision point: x_t (sensor reading and goal) and theta_{t-1}."""

    t: float
    scan: np.ndarray  # laser ranges (inf = no return)
    scan_angles: np.ndarray
    pose: np.ndarray  # (x, y, yaw), odometry
    velocity: np.ndarray  # (v, w), odometry
    goal: np.ndarray  # (x, y)
    local_goal_angle: float  # angle of the local goal (1 m ahead on the global plan) in the robot frame
    prev_theta: np.ndarray
    # the global plan ahead in the robot frame, resampled 0.2 m apart from the closest plan point (10 points, fewer
    # near the goal); None when there is no plan
    plan_ahead: np.ndarray | None = None


@runtime_checkable
class ParameterPolicy(Protocol):
    space: ParamSpace

    def reset(self) -> None: ...

    def __call__(self, obs: MetaObservation) -> np.ndarray: ...


class FixedPolicy:
    """The trivial policy: the same parameter set everywhere (e.g. the Jackal defaults)."""

    def __init__(self, theta: np.ndarray | dict | None = None, space: ParamSpace = APPL_SPACE, name: str = "fixed"):
        self.space = space
        self.theta = space.validate(space.default if theta is None else theta, "raise")
        self.name = name

    def reset(self) -> None:
        pass

    def __call__(self, obs: MetaObservation) -> np.ndarray:
        return self.theta.copy()

    def __repr__(self) -> str:
        return f"FixedPolicy({self.space.as_dict(self.theta)})"
