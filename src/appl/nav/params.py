"""The planner parameter space Theta.

Seed Sec. 3: the parameter policy outputs theta in Theta, a box of planner parameters. The default space is
the 8 parameters tuned by every APPL method, with the APPLR ranges (appl_reference, Part A 3b / ros nav ref 7)
and the Jackal's shipped defaults. Users can declare their own `ParamSpace`.

Values pass the same gate as ROS's dynamic_reconfigure: integer parameters are rounded (dynamic_reconfigure's
Python client truncates; we round to the nearest sample count, which is what a normalised policy output means),
and out-of-bounds values are either clipped with a warning or rejected, by an explicit `on_out_of_bounds` choice.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from typing import Literal

import numpy as np

from appl.errors import ApplError
from appl.nav.costmap import CostmapConfig
from appl.nav.trajectory_planner import PlannerParams


class ParamError(ApplError):
    """A parameter set does not fit its space. The message names the parameter and the fix."""


class ParamClipWarning(UserWarning):
    """A parameter value was outside its bounds and was clipped."""


#: What each component of the stack lets a parameter set through dynamic_reconfigure, and the ROS namespace(s)
#: it lives in. "inflation" is the inflater_layer of both costmaps (APPL sets them together).
ROUTES: dict[str, tuple[str, ...]] = {
    "planner": tuple(f.name for f in fields(PlannerParams)),
    "inflation": ("inflation_radius", "cost_scaling_factor"),
    "local_inflation": ("inflation_radius", "cost_scaling_factor"),
    "global_inflation": ("inflation_radius", "cost_scaling_factor"),
}
ROS_NAMESPACES: dict[str, tuple[str, ...]] = {
    "planner": ("TrajectoryPlannerROS",),
    "inflation": ("local_costmap/inflater_layer", "global_costmap/inflater_layer"),
    "local_inflation": ("local_costmap/inflater_layer",),
    "global_inflation": ("global_costmap/inflater_layer",),
}


def jackal_default(name: str, component: str = "planner") -> float:
    """The Jackal's shipped value of a routable parameter: the stack's own defaults (PlannerParams for the
    planner, CostmapConfig for the inflation layers) are the one place they are written."""
    source = PlannerParams() if component == "planner" else CostmapConfig()
    return float(getattr(source, name))


def routable() -> str:
    return "; ".join(f"{c}: {', '.join(names)}" for c, names in ROUTES.items())


@dataclass(frozen=True)
class Param:
    """One tunable parameter: its bounds, the component of the stack it sets (a key of ROUTES) and its default
    (None = the Jackal's shipped value); `ros_name` is its name in ROS when it differs (pdist_scale ->
    path_distance_bias)."""

    name: str
    low: float
    high: float
    default: float | None = None
    integer: bool = False
    component: str = "planner"
    ros_name: str | None = None

    def __post_init__(self) -> None:
        if self.component not in ROUTES:
            raise ParamError(f"parameter {self.name!r}: unknown component {self.component!r}; the stack has "
                             f"{', '.join(ROUTES)}")
        if self.name not in ROUTES[self.component]:
            raise ParamError(f"parameter {self.name!r} cannot be routed to the {self.component}; routable "
                             f"parameters: {routable()}")
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low <= self.high):
            raise ParamError(f"parameter {self.name!r}: bounds must be finite with low <= high "
                             f"(got {self.low}, {self.high})")
        if self.default is None:
            object.__setattr__(self, "default", jackal_default(self.name, self.component))
        if not self.low <= self.default <= self.high:
            raise ParamError(f"parameter {self.name!r}: default {self.default} is outside [{self.low}, {self.high}]")


OutOfBounds = Literal["clip", "warn", "raise"]


@dataclass(frozen=True)
class ParamSpace:
    """An ordered box of planner parameters."""

    params: tuple[Param, ...]
    name: str = "custom"

    def __post_init__(self) -> None:
        names = [p.name for p in self.params]
        if len(set(names)) != len(names):
            raise ParamError(f"parameter space {self.name!r} declares a name twice: {names}")

    # --- basic views -------------------------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    @property
    def dim(self) -> int:
        return len(self.params)

    @property
    def low(self) -> np.ndarray:
        return np.array([p.low for p in self.params])

    @property
    def high(self) -> np.ndarray:
        return np.array([p.high for p in self.params])

    @property
    def default(self) -> np.ndarray:
        return np.array([p.default for p in self.params])

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ParamError(f"unknown parameter {name!r}; this space has {list(self.names)}") from None

    # --- validation ---------------------------------------------------------------------------------------
    def validate(self, values: Sequence[float] | np.ndarray | Mapping[str, float],
                 on_out_of_bounds: OutOfBounds = "warn") -> np.ndarray:
        """Return a clean vector: finite, inside the bounds, integer parameters rounded.

        A mapping may name a subset; missing names take the defaults. NaN/inf is always an error: no safe
        value can be derived from it. Out-of-bounds values are clipped ("clip": silently, which a learned
        policy wants; "warn": with a ParamClipWarning) or rejected ("raise").
        """
        vec = self._to_vector(values)
        bad = ~np.isfinite(vec)
        if bad.any():
            which = [self.names[i] for i in np.flatnonzero(bad)]
            raise ParamError(f"non-finite value for {which}; a parameter set needs finite numbers")
        lo, hi = self.low, self.high
        out = (vec < lo) | (vec > hi)
        if out.any():
            desc = ", ".join(f"{self.names[i]}={vec[i]:g} not in [{lo[i]:g}, {hi[i]:g}]" for i in np.flatnonzero(out))
            if on_out_of_bounds == "raise":
                raise ParamError(f"out of bounds: {desc}; pass values inside the declared space or clip them")
            if on_out_of_bounds == "warn":
                warnings.warn(f"clipped to bounds: {desc}", ParamClipWarning, stacklevel=2)
            vec = np.clip(vec, lo, hi)
        for i, p in enumerate(self.params):
            if p.integer:
                vec[i] = min(max(round(vec[i]), math.ceil(p.low)), math.floor(p.high))
        return vec

    def _to_vector(self, values: Sequence[float] | np.ndarray | Mapping[str, float]) -> np.ndarray:
        if isinstance(values, Mapping):
            unknown = set(values) - set(self.names)
            if unknown:
                raise ParamError(f"unknown parameter(s) {sorted(unknown)}; this space has {list(self.names)}")
            vec = self.default.copy()
            for k, v in values.items():
                vec[self.index(k)] = float(v)
            return vec
        try:
            vec = np.array(values, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise ParamError(f"parameter values must be numbers: {exc}") from None
        if vec.shape != (self.dim,):
            raise ParamError(f"expected {self.dim} values {list(self.names)}, got {vec.size}")
        return vec

    def as_dict(self, values: np.ndarray) -> dict[str, float]:
        vec = self.validate(values, "raise")
        return {p.name: (int(v) if p.integer else float(v)) for p, v in zip(self.params, vec)}

    # --- normalisation (policy outputs live in [-1, 1]) ---------------------------------------------------
    def normalize(self, values: np.ndarray) -> np.ndarray:
        lo, hi = self.low, self.high
        span = np.where(hi > lo, hi - lo, 1.0)
        return 2.0 * (np.asarray(values, dtype=np.float64) - lo) / span - 1.0

    def denormalize(self, action: np.ndarray) -> np.ndarray:
        """Map a raw policy action to a safe parameter vector. NaN maps to the default; +-inf and values outside
        [-1, 1] are clipped, so whatever a network outputs, the result is inside Theta."""
        a = np.array(action, dtype=np.float64).reshape(-1)
        if a.shape != (self.dim,):
            raise ParamError(f"action must have {self.dim} entries, got {a.size}")
        a = np.where(np.isnan(a), self.normalize(self.default), a)
        a = np.clip(a, -1.0, 1.0)
        vec = self.low + (a + 1.0) * 0.5 * (self.high - self.low)
        return self.validate(vec, "clip")

    # --- export ------------------------------------------------------------------------------------------
    def ros_groups(self, vec: np.ndarray) -> dict[str, dict[str, float | int]]:
        """A validated theta as ROS parameters: namespace (relative to move_base) -> {ROS name: value}, integers as
        ints; max_vel_theta also sets min_vel_theta = -max_vel_theta, as APPL does."""
        groups: dict[str, dict[str, float | int]] = {}
        for p, v in zip(self.params, vec):
            name = p.ros_name or p.name
            val: float | int = int(v) if p.integer else float(v)
            for t in ROS_NAMESPACES[p.component]:
                groups.setdefault(t, {})[name] = val
                if name == "max_vel_theta":
                    groups[t]["min_vel_theta"] = -val
        return groups

    def to_ros_yaml(self, values: np.ndarray) -> str:
        """A ROS parameter YAML for move_base (TrajectoryPlannerROS + both inflation layers)."""
        groups = self.ros_groups(self.validate(values, "raise"))
        lines = ["# move_base parameters written by appl", "move_base:"]
        for ns, kv in groups.items():
            parts = ns.split("/")
            for depth, part in enumerate(parts):
                lines.append("  " * (depth + 1) + f"{part}:")
            for k, v in kv.items():
                lines.append("  " * (len(parts) + 1) + f"{k}: {v if isinstance(v, int) else round(v, 6)}")
        return "\n".join(lines) + "\n"


#: The 8-parameter space of the APPL papers, APPLR ranges (range_dict of the released APPLR code); defaults are
#: the Jackal's shipped values.
APPL_SPACE = ParamSpace(
    (
        Param("max_vel_x", 0.2, 2.0),
        Param("max_vel_theta", 0.314, 3.14),
        Param("vx_samples", 4, 20, integer=True),
        Param("vtheta_samples", 4, 60, integer=True),
        Param("occdist_scale", 0.05, 1.0),
        Param("pdist_scale", 0.1, 1.5, ros_name="path_distance_bias"),
        Param("gdist_scale", 0.1, 2.0, ros_name="goal_distance_bias"),
        Param("inflation_radius", 0.01, 0.5, component="inflation"),
    ),
    name="appl8",
)

#: The behaviour-cloning search box of the authors' APPLD code (run.py, appl_reference Part B 2.5), also used
#: for APPLI's per-intervention cloning: the same 8 parameters with their LOWER / UPPER bounds. It is narrower
#: than APPLR's ranges in the three cost scales (at most 1) and max_vel_theta (0.7 to 2.2), wider at the low end
#: (0 for the scales and inflation_radius, 3 samples). Libraries learned in it declare it as their space, so
#: their outputs are clipped to it.
APPLD_BC_SPACE = ParamSpace(
    (
        Param("max_vel_x", 0.2, 2.0),
        Param("max_vel_theta", 0.7, 2.2),
        Param("vx_samples", 3, 20, integer=True),
        Param("vtheta_samples", 3, 60, integer=True),
        Param("occdist_scale", 0.0, 1.0),
        Param("pdist_scale", 0.0, 1.0, ros_name="path_distance_bias"),
        Param("gdist_scale", 0.0, 1.0, ros_name="goal_distance_bias"),
        Param("inflation_radius", 0.0, 0.5, component="inflation"),
    ),
    name="appld8",
)

#: The default box of behaviour cloning: the authors' BC box with at least 4 angular samples (APPLR's lower
#: bound). ROS's forward sampler pairs forward speeds with omega_min + j*d_omega for j < vtheta_samples - 1 and
#: never with omega_max (ros_navigation_reference, createTrajectories), so with 3 samples a symmetric window
#: offers forward arcs that turn one way only and the robot cannot correct a drift to that side. 4 is the
#: smallest count with arcs both ways. `appld8` keeps the authors' bounds exactly (docs/deviations.md).
APPLD_BC_VT4_SPACE = ParamSpace(
    tuple(replace(p, low=4) if p.name == "vtheta_samples" else p for p in APPLD_BC_SPACE.params),
    name="appld8-vt4",
)

#: The 7-parameter space of ros_jackal / the BARN-Challenge APPLR (no occdist_scale), offered as an option.
ROS_JACKAL_SPACE = ParamSpace(
    (
        Param("max_vel_x", 0.2, 2.0),
        Param("max_vel_theta", 0.314, 3.14),
        Param("vx_samples", 4, 12, integer=True),
        Param("vtheta_samples", 8, 40, integer=True),
        Param("pdist_scale", 0.1, 1.5, ros_name="path_distance_bias"),
        Param("gdist_scale", 0.1, 2.0, ros_name="goal_distance_bias"),
        Param("inflation_radius", 0.1, 0.6, component="inflation"),
    ),
    name="ros_jackal7",
)

SPACES = {s.name: s for s in (APPL_SPACE, APPLD_BC_SPACE, APPLD_BC_VT4_SPACE, ROS_JACKAL_SPACE)}
#: the 8-parameter boxes behaviour cloning offers (`appl experiment --bc-space`), the default first
BC_SPACE_NAMES = (APPLD_BC_VT4_SPACE.name, APPLD_BC_SPACE.name, APPL_SPACE.name)


def bc_space(name: str) -> ParamSpace:
    """The parameter space called `name` (APPLDConfig / APPLIConfig.bc_space), with an error naming the choices."""
    if name not in SPACES:
        raise ParamError(f"unknown parameter space {name!r} for behaviour cloning; known: {', '.join(SPACES)}")
    return SPACES[name]


def load_param_file(path: str, space: ParamSpace = APPL_SPACE) -> np.ndarray:
    """Read a parameter set from YAML/JSON: a mapping name -> value (a subset is fine; the rest are defaults),
    or a ROS move_base YAML written by `to_ros_yaml`. Out-of-bounds values are an error here: a file is an
    explicit user choice and should not be silently changed."""
    import yaml

    try:
        with open(path) as fh:
            data = yaml.safe_load(fh)
    except FileNotFoundError:
        raise ParamError(f"parameter file {path!r} not found") from None
    except yaml.YAMLError as exc:
        raise ParamError(f"parameter file {path!r} is not valid YAML/JSON: {_yaml_problem(exc)}") from None
    if not isinstance(data, dict):
        raise ParamError(f"parameter file {path!r} must hold a mapping like 'max_vel_x: 1.0'")
    if "move_base" in data:  # flatten our ROS export back to names
        flat: dict[str, float] = {}
        ros_to_name = {p.ros_name or p.name: p.name for p in space.params}

        def walk(d: dict) -> None:
            for k, v in d.items():
                if isinstance(v, dict):
                    walk(v)
                elif k in ros_to_name:
                    flat[ros_to_name[k]] = v

        walk(data["move_base"])
        data = flat
    for k, v in data.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ParamError(f"parameter file {path!r}: {k} must be a number (got {v!r})")
    check_whole(space, data, f"parameter file {path!r}: ")
    return space.validate(data, "raise")


def check_whole(space: ParamSpace, values: dict, where: str = "") -> None:
    """A user's value for an integer parameter (vx_samples ...) must be whole: refuse 4.5 instead of rounding."""
    for k, v in values.items():
        if k in space.names and space.params[space.index(k)].integer and float(v) != round(float(v)):
            raise ParamError(f"{where}{k} is a whole number (a count of samples), got {v:g}; give "
                             f"{math.floor(v)} or {math.ceil(v)}")


def _yaml_problem(exc: Exception) -> str:
    """One line of a YAML error: the problem and where (PyYAML's own message spans several lines)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{problem}{where}"
