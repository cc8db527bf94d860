"""What every command shares: the user-error type, parameter sets from the command line, the BARN flag."""

from __future__ import annotations

import argparse

import numpy as np

from appl.errors import ApplError
from appl.nav.params import SPACES, ParamSpace, load_param_file


class CliError(ApplError):
    """A user error on the command line: printed as one line, exit status 2."""


def parse_params(space: ParamSpace, param_file: str | None, sets: list[str] | None) -> np.ndarray:
    """A parameter set from a file and/or name=value pairs (the rest: the space's defaults)."""
    theta = load_param_file(param_file, space) if param_file else space.default.copy()
    values = dict(zip(space.names, theta))
    for item in sets or []:
        if "=" not in item:
            raise CliError(f"--set expects name=value, got {item!r} (e.g. --set max_vel_x=1.5)")
        k, v = item.split("=", 1)
        if k not in values:
            raise CliError(f"unknown parameter {k!r}; known: {', '.join(space.names)}")
        try:
            values[k] = float(v)
        except ValueError:
            raise CliError(f"--set {k}: {v!r} is not a number") from None
    return space.validate(values, "raise")


def space_named(name: str) -> ParamSpace:
    if name not in SPACES:
        raise CliError(f"unknown parameter space {name!r}; known: {', '.join(SPACES)}")
    return SPACES[name]


def add_barn_flag(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--barn", metavar="DIR", help="BARN dataset folder (default: $APPL_BARN_DIR or ../shared/barn)")
