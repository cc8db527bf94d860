"""Policy files: one loader for every kind, and files written before parameters named their component."""

import io

import numpy as np
import pytest
import torch

from appl.nav.params import APPL_SPACE, APPLD_BC_VT4_SPACE, ParamError
from appl.policies.files import load_policy, read_blob, space_from_dict
from appl.policies.neural import NeuralPolicy


def test_a_policy_file_written_before_components_loads_with_its_routes(tmp_path):
    """The shipped policy's file with its space declared the old way (a ROS namespace per parameter, as files of
    earlier versions hold it) loads, and each parameter gets its component."""
    from importlib import resources

    blob = torch.load(io.BytesIO((resources.files("appl") / "data" / "applr.pt").read_bytes()), weights_only=False)
    old_ns = {"planner": "TrajectoryPlannerROS", "inflation": "inflater_layer"}
    blob["space"]["params"] = [{**{k: v for k, v in p.items() if k != "component"},
                                "ros_namespace": old_ns[p["component"]]} for p in blob["space"]["params"]]
    assert all("component" not in p for p in blob["space"]["params"])
    torch.save(blob, tmp_path / "old.pt")
    pol = load_policy(str(tmp_path / "old.pt"), APPL_SPACE)
    assert isinstance(pol, NeuralPolicy) and pol.space.params == APPL_SPACE.params
    assert [p.component for p in pol.space.params][-1] == "inflation"


def test_old_space_declarations_map_namespaces_to_components():
    old = {"name": "x", "params": [
        {"name": "max_vel_x", "low": 0.2, "high": 2.0, "default": 0.5, "integer": False,
         "ros_namespace": "TrajectoryPlannerROS", "ros_name": None},
        {"name": "inflation_radius", "low": 0.0, "high": 0.5, "default": 0.3, "integer": False,
         "ros_namespace": "inflater_layer", "ros_name": None}]}
    space = space_from_dict(old)
    assert [p.component for p in space.params] == ["planner", "inflation"]


def test_load_policy_refuses_foreign_newer_and_other_space_files(tmp_path):
    (tmp_path / "junk.pt").write_bytes(b"not a policy")
    with pytest.raises(ParamError, match="not a readable appl policy"):
        load_policy(tmp_path / "junk.pt")
    with pytest.raises(ParamError, match="not found"):
        load_policy(tmp_path / "missing.pt")
    torch.save({"format": "appl-policy", "version": 99, "kind": "neural"}, tmp_path / "new.pt")
    with pytest.raises(ParamError, match="newer than this appl"):
        read_blob(tmp_path / "new.pt")
    torch.save({"format": "appl-policy", "version": 1, "kind": "telepathy", "space": {}}, tmp_path / "odd.pt")
    with pytest.raises(ParamError, match="unknown policy kind 'telepathy'"):
        load_policy(tmp_path / "odd.pt")
    from importlib import resources

    with pytest.raises(ParamError, match="made for parameter space 'appl8'"):
        load_policy(str(resources.files("appl") / "data" / "applr.pt"), APPLD_BC_VT4_SPACE)
    assert np.all(APPLD_BC_VT4_SPACE.low[3] == 4)
