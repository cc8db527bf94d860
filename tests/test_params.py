"""Parameter space Theta: bounds, rounding, normalisation, clipping policy, ROS export, parameter files."""

import math
import warnings

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from appl.nav.params import (
    APPL_SPACE,
    APPLD_BC_SPACE,
    APPLD_BC_VT4_SPACE,
    Param,
    ParamClipWarning,
    ParamError,
    ParamSpace,
    load_param_file,
)


def test_defaults_and_bounds():
    assert tuple(APPL_SPACE.default) == (0.5, 1.57, 6, 20, 0.1, 0.75, 1.0, 0.3)  # the Jackal's shipped values
    assert APPL_SPACE.names == ("max_vel_x", "max_vel_theta", "vx_samples", "vtheta_samples", "occdist_scale",
                                "pdist_scale", "gdist_scale", "inflation_radius")
    assert list(APPL_SPACE.low) == [0.2, 0.314, 4, 4, 0.05, 0.1, 0.1, 0.01]
    assert list(APPL_SPACE.high) == [2.0, 3.14, 20, 60, 1.0, 1.5, 2.0, 0.5]


def test_out_of_bounds_policy_is_explicit():
    bad = {"max_vel_x": 5.0}
    with pytest.raises(ParamError, match="max_vel_x=5 not in"):
        APPL_SPACE.validate(bad, "raise")
    with pytest.warns(ParamClipWarning, match="max_vel_x"):
        v = APPL_SPACE.validate(bad, "warn")
    assert v[0] == 2.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert APPL_SPACE.validate(bad, "clip")[0] == 2.0


def test_integer_parameters_are_rounded():
    v = APPL_SPACE.validate({"vx_samples": 6.7, "vtheta_samples": 19.2}, "raise")
    assert v[2] == 7 and v[3] == 19


def test_nonfinite_and_shape_errors():
    with pytest.raises(ParamError, match="non-finite"):
        APPL_SPACE.validate([math.nan] + list(APPL_SPACE.default[1:]))
    with pytest.raises(ParamError, match="expected 8 values"):
        APPL_SPACE.validate([1.0, 2.0])
    with pytest.raises(ParamError, match="unknown parameter"):
        APPL_SPACE.validate({"max_speed": 1.0})


@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1, 1)), min_size=8, max_size=8))
def test_denormalize_is_always_inside_theta(action):
    theta = APPL_SPACE.denormalize(np.array(action))
    assert np.all(theta >= APPL_SPACE.low) and np.all(theta <= APPL_SPACE.high)
    assert theta[2] == int(theta[2]) and theta[3] == int(theta[3])


def test_normalize_round_trip():
    t = APPL_SPACE.default
    assert np.allclose(APPL_SPACE.denormalize(APPL_SPACE.normalize(t)), t)
    assert np.allclose(APPL_SPACE.normalize(APPL_SPACE.low), -1)
    assert np.allclose(APPL_SPACE.normalize(APPL_SPACE.high), 1)


def test_ros_yaml_export_and_reload(tmp_path):
    text = APPL_SPACE.to_ros_yaml(APPL_SPACE.default)
    data = yaml.safe_load(text)
    tp = data["move_base"]["TrajectoryPlannerROS"]
    assert tp["path_distance_bias"] == 0.75 and tp["goal_distance_bias"] == 1.0 and tp["vx_samples"] == 6
    assert tp["min_vel_theta"] == -1.57
    assert data["move_base"]["local_costmap"]["inflater_layer"]["inflation_radius"] == 0.3
    assert data["move_base"]["global_costmap"]["inflater_layer"]["inflation_radius"] == 0.3
    f = tmp_path / "p.yaml"
    f.write_text(text)
    assert np.allclose(load_param_file(str(f)), APPL_SPACE.default)


def test_param_file_errors(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("max_vel_x: fast\n")
    with pytest.raises(ParamError, match="must be a number"):
        load_param_file(str(f))
    f.write_text("max_vel_x: 9\n")
    with pytest.raises(ParamError, match="out of bounds"):
        load_param_file(str(f))
    f.write_text("[1, 2\n")
    with pytest.raises(ParamError, match="not valid YAML"):
        load_param_file(str(f))
    with pytest.raises(ParamError, match="not found"):
        load_param_file(str(tmp_path / "missing.yaml"))


def test_custom_space_declaration():
    space = ParamSpace((Param("max_vel_x", 0.1, 1.0, 0.5), Param("vx_samples", 3, 9, 5, integer=True)), name="mine")
    assert space.dim == 2 and space.validate([2.0, 4.4], "clip").tolist() == [1.0, 4.0]
    with pytest.raises(ParamError, match="default"):
        Param("max_vel_x", 0.0, 1.0, 2.0)
    with pytest.raises(ParamError, match="twice"):
        ParamSpace((Param("max_vel_x", 0, 1, 0.5), Param("max_vel_x", 0, 1, 0.5)))


def test_parameters_are_routed_by_declaration():
    from appl.nav.move_base import NavigationStack

    # a name no component of the stack can set is refused when the space is built, with the routable names
    with pytest.raises(ParamError, match=r"cannot be routed.*planner: max_vel_x"):
        Param("max_speed", 0.1, 1.0, 0.5)
    with pytest.raises(ParamError, match="cannot be routed to the inflation"):
        Param("max_vel_x", 0.1, 1.0, 0.5, component="inflation")
    with pytest.raises(ParamError, match="unknown component"):
        Param("max_vel_x", 0.1, 1.0, 0.5, component="arm")
    # defaults come from the stack's own Jackal values when not given
    assert Param("occdist_scale", 0, 1).default == 0.1 and Param("cost_scaling_factor", 1, 20,
                                                                  component="inflation").default == 10.0
    # every declared parameter reaches its component: planner fields, one or both inflation layers
    space = ParamSpace((Param("max_vel_x", 0.1, 2.0), Param("occdist_scale", 0, 1),
                        Param("inflation_radius", 0.0, 0.6, component="local_inflation"),
                        Param("cost_scaling_factor", 1.0, 20.0, component="global_inflation")), name="routes")
    nav = NavigationStack((0, 0, 5, 5), (4, 4), 0.0, space=space)
    nav.set_params({"max_vel_x": 1.2, "occdist_scale": 0.4, "inflation_radius": 0.45, "cost_scaling_factor": 3.0})
    assert nav.params.max_vel_x == 1.2 and nav.params.occdist_scale == 0.4
    assert nav.local.cfg.inflation_radius == 0.45 and nav.global_.cfg.inflation_radius == 0.3
    assert nav.global_.cfg.cost_scaling_factor == 3.0 and nav.local.cfg.cost_scaling_factor == 10.0
    yaml_text = space.to_ros_yaml(nav.theta)
    assert "local_costmap:\n    inflater_layer:\n      inflation_radius: 0.45" in yaml_text
    assert "global_costmap:\n    inflater_layer:\n      cost_scaling_factor: 3.0" in yaml_text


def test_vt4_box_differs_from_the_authors_box_in_the_angular_samples_only():
    for a, b in zip(APPLD_BC_SPACE.params, APPLD_BC_VT4_SPACE.params):
        assert (a.name, a.high, a.default, a.integer) == (b.name, b.high, b.default, b.integer)
        assert b.low == (4 if a.name == "vtheta_samples" else a.low)
    theta = APPLD_BC_VT4_SPACE.validate(np.array([1.0, 1.0, 3, 3, 0.0, 0.5, 0.5, 0.0]), "clip")
    assert theta[3] == 4  # a cloned or loaded set never gets the one-way sampler
