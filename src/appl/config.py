"""Nested dataclass configurations: `section.field=value` overrides from the command line, and flat views.

Every experiment and learner takes one nested config (dataclasses holding dataclasses); the command line changes
any field with `--set section.field=value` instead of a flag copied by hand through each layer. Values are
parsed by the field's type (bool, int, float, str, optional, tuples of numbers); an unknown key is refused with
the valid keys at that level listed.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from typing import Any

from appl.errors import ApplError


class ConfigError(ApplError):
    """A `--set` override names an unknown field or gives a value of the wrong type."""


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """{"a.b.c": value} for every leaf of a nested dataclass (or of its JSON dict)."""
    d = dataclasses.asdict(obj) if dataclasses.is_dataclass(obj) else obj
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v and all(isinstance(x, str) for x in v):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def differences(a: Any, b: Any, ignore: tuple[str, ...] = (), defaults: Any = None) -> list[str]:
    """The flat keys whose values differ between two configs (dataclasses or their JSON dicts).

    `a` is the saved one. With `defaults` (a config of the same shape), a key `a` lacks (a field added after it
    was written) counts as equal when `b` holds that field's default: new options default to the old behaviour."""
    fa, fb = (json.loads(json.dumps(flatten(x), default=str)) for x in (a, b))
    fd = json.loads(json.dumps(flatten(defaults), default=str)) if defaults is not None else {}
    return sorted(k for k in set(fa) | set(fb) if fa.get(k) != fb.get(k) and not any(
        k == i or k.startswith(i + ".") for i in ignore) and not (k not in fa and k in fd and fb.get(k) == fd[k]))


def _parse(text: str, kind: Any, key: str) -> Any:
    origin = typing.get_origin(kind)
    args = typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        if text.strip().lower() in ("none", "null") and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _parse(text, inner[0], key)
    if kind is bool:
        low = text.strip().lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"--set {key}={text}: expected true or false")
    if origin is tuple or kind is tuple:
        elem = args[0] if args else float
        return tuple(_parse(p, elem, key) for p in text.split(",") if p.strip())
    if origin is typing.Literal:
        if text not in args:
            raise ConfigError(f"--set {key}={text}: expected one of {', '.join(map(str, args))}")
        return text
    try:
        if kind is int:
            f = float(text)
            if f != int(f):
                raise ValueError
            return int(f)
        if kind is float:
            return float(text)
    except ValueError:
        raise ConfigError(f"--set {key}={text}: expected {'a whole number' if kind is int else 'a number'}") from None
    return text


def apply_overrides(cfg: Any, items: list[str] | None) -> Any:
    """A copy of the nested dataclass `cfg` with each "a.b=value" of `items` applied (checked before any work)."""
    for item in items or []:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise ConfigError(f"--set expects section.field=value, got {item!r} (e.g. --set appld.cma.maxiter=40)")
        cfg = _set(cfg, key.split("."), text.strip(), key)
    return cfg


def _set(obj: Any, path: list[str], text: str, key: str) -> Any:
    if not dataclasses.is_dataclass(obj):
        raise ConfigError(f"--set {key}: {'.'.join(path)} is not a section")
    hints = typing.get_type_hints(type(obj))
    names = [f.name for f in dataclasses.fields(obj)]
    head = path[0]
    if head not in names:
        raise ConfigError(f"--set {key}: unknown key {head!r}; valid keys here: {', '.join(names)}")
    current = getattr(obj, head)
    if len(path) > 1:
        return dataclasses.replace(obj, **{head: _set(current, path[1:], text, key)})
    if dataclasses.is_dataclass(current):
        sub = ", ".join(f"{head}.{f.name}" for f in dataclasses.fields(current))
        raise ConfigError(f"--set {key}: {head!r} is a section; set one of its fields ({sub})")
    value = _parse(text, hints[head], key)
    try:
        return dataclasses.replace(obj, **{head: value})
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"--set {key}={text}: {exc}") from None
