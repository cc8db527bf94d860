"""Policy files: one versioned format for every kind of parameter policy, written atomically.

A policy file is a `torch.save` of a dict: format "appl-policy", version, kind ("neural", "library", ...),
space (the Theta declaration: names, bounds, defaults, integer flags, the component each parameter sets), the
kind's own fields, and meta (how it was made: learner, config, data, seed, versions). `load_policy` reads any
kind; loading a file made for another Theta, of a newer version or of another format is a one-line error.
"""

from __future__ import annotations

import io
from pathlib import Path

import torch

from appl.meta import write_bytes_atomic
from appl.nav.params import Param, ParamError, ParamSpace

FORMAT = "appl-policy"
VERSION = 1


def save_blob(blob: dict, path: str | Path) -> Path:
    """torch.save a policy dict atomically."""
    buf = io.BytesIO()
    torch.save(blob, buf)
    return write_bytes_atomic(path, buf.getvalue())


def space_to_dict(space: ParamSpace) -> dict:
    return {"name": space.name, "params": [
        {"name": p.name, "low": p.low, "high": p.high, "default": p.default, "integer": p.integer,
         "component": p.component, "ros_name": p.ros_name} for p in space.params]}


def space_from_dict(d: dict) -> ParamSpace:
    """The space a file declares. Files written before parameters named their component give the ROS namespace
    instead ("inflater_layer" = both inflation layers, anything else = the planner)."""
    params = []
    for p in d["params"]:
        p = dict(p)
        ns = p.pop("ros_namespace", None)
        if "component" not in p:
            p["component"] = "inflation" if ns == "inflater_layer" else "planner"
        params.append(Param(**p))
    return ParamSpace(tuple(params), name=d.get("name", "custom"))


def read_blob(path: str | Path, kind: str | None = None) -> dict:
    """The dict of a policy file, checked for format, version and (if given) kind."""
    path = Path(path)
    if not path.is_file():
        raise ParamError(f"policy file {str(path)!r} not found")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # a truncated or foreign file
        raise ParamError(f"policy file {str(path)!r} is not a readable appl policy ({exc})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ParamError(f"{str(path)!r} is not an appl policy file (format {FORMAT!r} expected)")
    if blob.get("version", 0) > VERSION:
        raise ParamError(f"{str(path)!r} has version {blob['version']}, newer than this appl supports "
                         f"({VERSION}); upgrade appl")
    if kind is not None and blob.get("kind") != kind:
        raise ParamError(f"{str(path)!r} holds a {blob.get('kind')!r} policy, not a {kind!r} one")
    return blob


def check_space(path: str | Path, blob: dict, space: ParamSpace | None) -> ParamSpace:
    """The file's own space; if `space` is given it must be the same Theta (names, bounds, defaults)."""
    file_space = space_from_dict(blob["space"])
    if space is not None and file_space.params != space.params:
        raise ParamError(f"{str(path)!r} was made for parameter space {file_space.name!r} {list(file_space.names)}, "
                         f"not {space.name!r} {list(space.names)} (bounds or names differ); load it with its own "
                         "space or learn it again")
    return file_space


#: policy kinds a file can hold -> "module:Class" with a `load(path, space)` classmethod (imported when used)
FILE_KINDS: dict[str, str] = {
    "neural": "appl.policies.neural:NeuralPolicy",
    "library": "appl.policies.library:ParameterLibraryPolicy",
    "feedback": "appl.policies.feedback:FeedbackPolicy",
}


def load_policy(path: str | Path, space: ParamSpace | None = None):
    """Any policy file, as the live policy of its kind (`space`, if given, must be the file's Theta)."""
    import importlib

    kind = read_blob(path).get("kind")
    if kind not in FILE_KINDS:
        raise ParamError(f"{str(path)!r}: unknown policy kind {kind!r}; this appl reads {', '.join(FILE_KINDS)}")
    module, cls = FILE_KINDS[kind].split(":")
    return getattr(importlib.import_module(module), cls).load(path, space)
