"""dynamic_reconfigure parameter sets of move_base's components, built at run time (no catkin, no generated code).

`BASE_LOCAL_PLANNER` is the parameter set of base_local_planner's cfg/BaseLocalPlanner.cfg (ROS Noetic names:
path_distance_bias / goal_distance_bias; defaults and ranges from /work/shared/design/ros_navigation_reference.md
section 2.1), served by TrajectoryPlannerROS. `INFLATION_PLUGIN` is costmap_2d's cfg/InflationPlugin.cfg (section
3.1), served by each costmap's inflater_layer. `config_type` turns one into the object dynamic_reconfigure's Python
`Server` expects of a generated `<Name>Config` module (config_description, defaults, min, max, level, type), so a
real dynamic_reconfigure server runs on it and any dynamic_reconfigure client (rqt_reconfigure, dynparam, the
Python or C++ Client) talks to it as to move_base. Nothing here imports rospy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace


@dataclass(frozen=True)
class CfgParam:
    """One `gen.add(name, type, level, description, default, min, max)` line of a .cfg file."""

    name: str
    type: str  # "double" | "int" | "bool" | "str"
    default: float | int | bool | str
    min: float | int | bool | str = ""
    max: float | int | bool | str = ""
    description: str = ""
    level: int = 0


def _d(name: str, default: float, lo: float, hi: float, what: str) -> CfgParam:
    return CfgParam(name, "double", float(default), float(lo), float(hi), what)


#: base_local_planner/cfg/BaseLocalPlanner.cfg (Noetic)
BASE_LOCAL_PLANNER: tuple[CfgParam, ...] = (
    _d("acc_lim_x", 2.5, 0, 20, "acceleration limit in x (m/s^2)"),
    _d("acc_lim_y", 2.5, 0, 20, "acceleration limit in y (m/s^2)"),
    _d("acc_lim_theta", 3.2, 0, 20, "rotational acceleration limit (rad/s^2)"),
    _d("max_vel_x", 0.55, 0, 20, "maximum forward velocity (m/s)"),
    _d("min_vel_x", 0.0, 0, 20, "minimum forward velocity (m/s)"),
    _d("max_vel_theta", 1.0, 0, 20, "maximum rotational velocity (rad/s)"),
    _d("min_vel_theta", -1.0, -20, 0, "minimum rotational velocity (rad/s)"),
    _d("min_in_place_vel_theta", 0.4, 0, 20, "minimum in-place rotational velocity (rad/s)"),
    _d("sim_time", 1.7, 0, 10, "trajectory roll-out time (s)"),
    _d("sim_granularity", 0.025, 0, 5, "collision-check step along a trajectory (m)"),
    _d("angular_sim_granularity", 0.025, 0, math.pi / 2, "collision-check step in angle (rad)"),
    _d("path_distance_bias", 0.6, 0, 5, "weight of the path distance"),
    _d("goal_distance_bias", 0.8, 0, 5, "weight of the goal distance"),
    _d("occdist_scale", 0.01, 0, 5, "weight of the obstacle cost"),
    _d("oscillation_reset_dist", 0.05, 0, 5, "distance before oscillation flags reset (m)"),
    _d("escape_reset_dist", 0.10, 0, 5, "distance before escape flags reset (m)"),
    _d("escape_reset_theta", math.pi / 2, 0, 5, "rotation before escape flags reset (rad)"),
    CfgParam("vx_samples", "int", 20, 1, 300, "forward velocity samples"),
    CfgParam("vtheta_samples", "int", 20, 1, 300, "rotational velocity samples"),
    _d("heading_lookahead", 0.325, 0, 5, "look-ahead for in-place rotations (m)"),
    CfgParam("holonomic_robot", "bool", True, False, True, "the robot can take y velocities"),
    _d("escape_vel", -0.1, -2, 2, "velocity while backing up (m/s)"),
    CfgParam("dwa", "bool", False, False, True, "dynamic window approach instead of acceleration limits"),
    CfgParam("heading_scoring", "bool", False, False, True, "score by heading instead of path distance"),
    _d("heading_scoring_timestep", 0.1, 0, 1, "look-ahead time of heading scoring (s)"),
    CfgParam("simple_attractor", "bool", False, False, True, "simple attraction to the goal"),
    CfgParam("y_vels", "str", "-0.3,-0.1,0.1,-0.3", "", "", "y velocities explored (comma separated)"),
)

#: costmap_2d/cfg/InflationPlugin.cfg
INFLATION_PLUGIN: tuple[CfgParam, ...] = (
    CfgParam("enabled", "bool", True, False, True, "whether to apply this plugin"),
    _d("cost_scaling_factor", 10.0, 0, 100, "exponential decay rate of the inflation cost"),
    _d("inflation_radius", 0.55, 0, 50, "radius to which obstacles are inflated (m)"),
    CfgParam("inflate_unknown", "bool", False, False, True, "whether to inflate unknown cells"),
)

#: which parameter set each appl component (nav.params.ROUTES) is served with
COMPONENT_CFG: dict[str, tuple[CfgParam, ...]] = {
    "planner": BASE_LOCAL_PLANNER,
    "inflation": INFLATION_PLUGIN,
    "local_inflation": INFLATION_PLUGIN,
    "global_inflation": INFLATION_PLUGIN,
}


def config_type(params: tuple[CfgParam, ...], name: str = "Default") -> SimpleNamespace:
    """What dynamic_reconfigure's Python Server reads from a generated config module, for `params`."""
    plist = [{"name": p.name, "type": p.type, "default": p.default, "min": p.min, "max": p.max, "level": p.level,
              "description": p.description, "edit_method": "", "srcline": 0, "srcfile": "appl", "ctype": p.type}
             for p in params]
    description = {"name": name, "type": "", "state": True, "cstate": "true", "id": 0, "parent": 0,
                   "parameters": plist, "groups": [], "srcline": 0, "srcfile": "appl", "class": "DEFAULT",
                   "parentclass": "", "parentname": name, "field": "default", "upper": "DEFAULT", "lower": "groups"}
    return SimpleNamespace(
        config_description=description,
        defaults={p.name: p.default for p in params},
        min={p.name: p.min for p in params},
        max={p.name: p.max for p in params},
        level={p.name: p.level for p in params},
        type={p.name: p.type for p in params},
        all_level=0,
    )
