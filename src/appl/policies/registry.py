"""Picklable policy descriptions, so worker processes (or Ray nodes) can rebuild the policy they evaluate.

A `PolicySpec` holds only plain data (name, kind, JSON-able dict); `build_policy` turns it into a live
`ParameterPolicy` with the builder registered for its kind. Kind "fixed" ships here; learned policies register
their own kind (e.g. "neural", "library") with `register_policy_kind`, and the command line picks them up as
NAME=KIND:ARG.

Command-line syntax (`parse_policy_arg`):

    default                          the Jackal defaults, named "default"
    NAME:P=V[,P=V...]                the defaults with overrides, e.g. fast:max_vel_x=1.5,max_vel_theta=2
    NAME=FILE[:P=V,...]              a parameter file (YAML/JSON mapping, or a ROS YAML from `appl params export`)
    NAME=default[:P=V,...]           the defaults (with overrides), under another name
    NAME=KIND:ARG                    a registered kind, e.g. fixed:params.yaml, neural:policy.pt (once registered)
    FILE                             a parameter file, named after its stem (params/fast.yaml -> fast)
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from appl.errors import ApplError
from appl.nav.params import APPL_SPACE, SPACES, ParamError, ParamSpace, load_param_file
from appl.policies.base import FixedPolicy, ParameterPolicy


class PolicyError(ApplError):
    """A policy argument, record or file cannot be used. The message names the problem and the fix."""


_NAME = re.compile(r"^[A-Za-z0-9_.+\-]+$")
PARAM_SUFFIXES = (".yaml", ".yml", ".json")


@dataclass(frozen=True)
class PolicySpec:
    name: str
    kind: str
    data: dict[str, Any] = field(default_factory=dict, hash=False)
    module: str | None = None  # module that registers `kind`; a worker imports it when the kind is unknown there

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "kind": self.kind, "data": self.data, "module": self.module}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PolicySpec:
        try:
            return cls(str(d["name"]), str(d["kind"]), dict(d.get("data") or {}), d.get("module"))
        except (KeyError, TypeError) as exc:
            raise PolicyError(f"bad policy record {d!r}: needs name, kind and data ({exc})") from None


Builder = Callable[[PolicySpec], ParameterPolicy]
ArgParser = Callable[[str, str], dict[str, Any]]


@dataclass(frozen=True)
class _Kind:
    builder: Builder
    parse: ArgParser
    help: str


_KINDS: dict[str, _Kind] = {}


def file_digest(path: str | Path) -> str:
    """sha256 of a policy file: what identifies a file-based policy (a relearned file is another policy)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _parse_path_arg(name: str, arg: str) -> dict[str, Any]:
    """Default argument parser of a registered kind: ARG is a file the builder loads, stored with its sha256 so
    that a resumed evaluation notices a changed file."""
    path = Path(arg).expanduser()
    if not path.is_file():
        raise PolicyError(f"policy {name!r}: file {arg!r} not found; give an existing file (NAME=KIND:FILE)")
    return {"path": str(path.resolve()), "sha256": file_digest(path)}


def file_spec(name: str, kind: str, path: str | Path) -> PolicySpec:
    """The spec of a file-based policy of a registered kind (e.g. "library", "neural"), as NAME=KIND:PATH."""
    return PolicySpec(name, kind, _KINDS[kind].parse(name, str(path)), _KINDS[kind].builder.__module__)


def register_policy_kind(kind: str, builder: Builder, parse: ArgParser | None = None, help: str = "") -> None:
    """Make `kind` available to PolicySpec / build_policy and to the command line as NAME=KIND:ARG.

    builder(spec) -> ParameterPolicy runs in the worker; parse(name, arg) -> JSON-able data runs when the command
    line is read (default: ARG is an existing file, stored as data["path"] with its data["sha256"], so a resumed
    run notices a changed file). Store what identifies the policy in data. The built-in file kinds ("neural",
    "library") also refuse, when a worker loads them, a file whose sha256 changed; a custom builder may check
    `file_digest(path) == data["sha256"]` likewise.
    """
    if not kind or not _NAME.match(kind) or kind == "default":
        raise PolicyError(f"policy kind {kind!r}: use a short name of letters, digits, '_' or '-' (not 'default')")
    _KINDS[kind] = _Kind(builder, parse or _parse_path_arg, help)


def policy_kinds() -> dict[str, str]:
    return {k: v.help for k, v in _KINDS.items()}


def build_policy(spec: PolicySpec) -> ParameterPolicy:
    kind = _KINDS.get(spec.kind)
    if kind is None and spec.module and spec.module != "__main__":
        import importlib

        try:  # a fresh worker process: importing the module registers the kind
            importlib.import_module(spec.module)
        except ImportError as exc:
            raise PolicyError(f"policy {spec.name!r}: cannot import {spec.module!r}, which registers kind "
                            f"{spec.kind!r} ({exc})") from None
        kind = _KINDS.get(spec.kind)
    if kind is None:
        raise PolicyError(f"policy {spec.name!r}: unknown kind {spec.kind!r}; known kinds: {', '.join(_KINDS)} "
                        "(register new ones with appl.policies.registry.register_policy_kind)")
    return kind.builder(spec)


# ---------------------------------------------------------------------------------------------- fixed policies
def fixed_spec(name: str, theta: np.ndarray | dict | None = None, space: ParamSpace = APPL_SPACE,
               source: str = "default") -> PolicySpec:
    """A fixed parameter set as a PolicySpec (theta validated against `space`, bounds enforced)."""
    try:
        vec = space.validate(space.default if theta is None else theta, "raise")
    except ParamError as exc:
        raise PolicyError(f"policy {name!r}: {exc}") from None
    return PolicySpec(name, "fixed", {"space": space.name, "theta": [float(v) for v in vec], "source": source,
                                      "params": space.as_dict(vec)})


def _build_fixed(spec: PolicySpec) -> ParameterPolicy:
    space_name = spec.data.get("space", APPL_SPACE.name)
    if space_name not in SPACES:
        raise PolicyError(f"policy {spec.name!r}: unknown parameter space {space_name!r}; known: {', '.join(SPACES)}")
    if "theta" not in spec.data:
        raise PolicyError(f"policy {spec.name!r}: a fixed policy needs data['theta'] (a list of parameter values)")
    try:
        return FixedPolicy(np.asarray(spec.data["theta"], dtype=np.float64), SPACES[space_name], name=spec.name)
    except (ParamError, TypeError, ValueError) as exc:
        raise PolicyError(f"policy {spec.name!r}: {exc}") from None


def _overrides(name: str, text: str, space: ParamSpace) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq:
            raise PolicyError(f"policy {name!r}: override {item!r} must be NAME=VALUE (e.g. {name}:max_vel_x=1.5)")
        if key not in space.names:
            raise PolicyError(f"policy {name!r}: unknown parameter {key!r}; known: {', '.join(space.names)}")
        try:
            out[key] = float(value)
        except ValueError:
            raise PolicyError(f"policy {name!r}: {key}={value.strip()!r} is not a number") from None
    if not out:
        raise PolicyError(f"policy {name!r}: empty override list after ':' (e.g. {name}:max_vel_x=1.5)")
    from appl.nav.params import check_whole

    try:
        check_whole(space, out)
    except ParamError as exc:
        raise PolicyError(f"policy {name!r}: {exc}") from None
    return out


def _fixed_from(name: str, source: str, overrides: str | None, space: ParamSpace) -> PolicySpec:
    if source == "default":
        theta = space.default.copy()
    else:
        path = Path(source).expanduser()
        if path.suffix.lower() not in PARAM_SUFFIXES:
            raise PolicyError(f"policy {name!r}: {source!r} is neither 'default' nor a parameter file "
                            f"({'/'.join(PARAM_SUFFIXES)}); for another policy kind write {name}=KIND:ARG "
                            f"(kinds: {', '.join(_KINDS)})")
        try:
            theta = load_param_file(str(path), space)
        except ParamError as exc:
            raise PolicyError(f"policy {name!r}: {exc}") from None
        source = str(path.resolve())
    values = dict(zip(space.names, (float(v) for v in theta)))
    if overrides is not None:
        values.update(_overrides(name, overrides, space))
        source = f"{source} + {overrides}"
    return fixed_spec(name, values, space, source)


def _parse_fixed(name: str, arg: str, space: ParamSpace = APPL_SPACE) -> dict[str, Any]:
    src, _, over = _split_overrides(":" + arg if re.match(r"[A-Za-z_][A-Za-z0-9_]*\s*=", arg) else arg)
    return _fixed_from(name, src or "default", over, space).data


def _split_overrides(text: str) -> tuple[str, str, str | None]:
    """'file.yaml:a=1,b=2' -> ('file.yaml', ':', 'a=1,b=2'); the last ':' followed by NAME= starts overrides."""
    m = re.search(r":(?=[A-Za-z_][A-Za-z0-9_]*\s*=)", text)
    if m is None:
        return text, "", None
    return text[:m.start()], ":", text[m.end():]


def _check_name(name: str, arg: str) -> str:
    if not name or not _NAME.match(name):
        raise PolicyError(f"policy name {name!r} in {arg!r}: use letters, digits, '_', '-', '.', '+' "
                        "(syntax: default | NAME:P=V,... | NAME=FILE | NAME=KIND:ARG)")
    return name


def parse_policy_arg(arg: str, space: ParamSpace = APPL_SPACE) -> PolicySpec:
    """One --policy argument -> PolicySpec (syntax in the module docstring)."""
    text = arg.strip()
    if not text:
        raise PolicyError("empty --policy; e.g. --policy default --policy fast:max_vel_x=1.5")
    if text == "default":
        return fixed_spec("default", None, space)
    name, eq, rest = text.partition("=")
    if eq and ":" in name:  # NAME:P=V,... (the '=' found belongs to the first override)
        eq = ""
    if not eq:
        head, colon, over = text.partition(":")
        if colon:  # NAME:P=V,...
            return _fixed_from(_check_name(head.strip(), arg), "default", over, space)
        path = Path(text)
        if path.suffix.lower() in PARAM_SUFFIXES:  # FILE
            return _fixed_from(_check_name(path.stem, arg), text, None, space)
        raise PolicyError(f"cannot read --policy {arg!r}: expected default, NAME:P=V,..., NAME=FILE, NAME=KIND:ARG "
                        "or a parameter FILE (.yaml/.yml/.json)")
    name = _check_name(name.strip(), arg)
    rest = rest.strip()
    kind, colon, karg = rest.partition(":")
    if colon and kind in _KINDS:  # NAME=KIND:ARG
        if kind == "fixed":
            return PolicySpec(name, "fixed", _parse_fixed(name, karg, space))
        return PolicySpec(name, kind, _KINDS[kind].parse(name, karg), _KINDS[kind].builder.__module__)
    if colon and kind != "default" and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-]*", kind) and "=" not in karg:
        raise PolicyError(f"policy {name!r}: unknown policy kind {kind!r}; known kinds: {', '.join(_KINDS)} "
                        "(learned kinds are registered by their modules with register_policy_kind)")
    src, _, over = _split_overrides(rest)
    if not src:
        raise PolicyError(f"policy {name!r}: nothing after '='; give default, a parameter file or KIND:ARG")
    return _fixed_from(name, src, over, space)


register_policy_kind("fixed", _build_fixed, lambda name, arg: _parse_fixed(name, arg),
                     help="a fixed parameter set: fixed:FILE[:P=V,...] or fixed:P=V,...")


def _file_builder(loader: str) -> Builder:
    """A builder that loads the policy file of the spec with `module:Class.load` (imported when used)."""
    def build(spec: PolicySpec) -> ParameterPolicy:
        import importlib

        mod, cls = loader.split(":")
        path, want = spec.data["path"], spec.data.get("sha256")

        def check() -> None:
            try:
                changed = want is not None and file_digest(path) != want
            except OSError as exc:
                raise PolicyError(f"policy {spec.name!r}: cannot read {path} ({exc})") from None
            if changed:
                raise PolicyError(f"policy {spec.name!r}: {path} changed after the evaluation started (sha256 "
                                f"differs); evaluate it again in a new --out or with --no-resume")

        check()
        try:
            pol = getattr(importlib.import_module(mod), cls).load(path)
        except ParamError as exc:
            raise PolicyError(str(exc)) from None
        check()  # and not replaced while it was read
        pol.name = spec.name
        return pol

    build.__module__ = __name__
    return build


# torch is imported only when a learned policy is used
register_policy_kind("neural", _file_builder("appl.policies.neural:NeuralPolicy"),
                     help="a learned neural parameter policy file (APPLR): neural:policy.pt")
register_policy_kind("library", _file_builder("appl.policies.library:ParameterLibraryPolicy"),
                     help="a parameter library with its context predictor (APPLD, APPLI): library:policy.pt")
register_policy_kind("feedback", _file_builder("appl.policies.feedback:FeedbackPolicy"),
                     help="a parameter policy learned from evaluative feedback (APPLE): feedback:policy.pt")
