"""What every command shares: the user-error type, parameter sets from the command line, the BARN flag, and the
output-path checks every command makes before its work."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from appl.errors import ApplError
from appl.nav.params import SPACES, ParamSpace, check_whole, load_param_file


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
        check_whole(space, {k: values[k]}, "--set ")
    return space.validate(values, "raise")


def space_named(name: str) -> ParamSpace:
    if name not in SPACES:
        raise CliError(f"unknown parameter space {name!r}; known: {', '.join(SPACES)}")
    return SPACES[name]


def add_barn_flag(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--barn", metavar="DIR", help=BARN_HELP)


#: the --barn help of every command
BARN_HELP = ("BARN dataset folder, the metrics dataset (grid_files/ ...) or a BARN Challenge checkout (its "
             "jackal_helper/worlds/BARN); default: $APPL_BARN_DIR or ../shared/barn")


def _first_existing(path: Path) -> Path:
    anc = path
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    return anc


def check_out_dir(path: str | Path, flag: str = "--out") -> Path:
    """An output folder that exists or can be created, checked before any work (nothing is created here)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise CliError(f"{flag} {path}: this is a file, not a folder; give a folder name (or move the file away)")
    anc = _first_existing(p)
    if not anc.is_dir():
        raise CliError(f"{flag} {path}: cannot create the folder, {anc} is a file; give another folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise CliError(f"{flag} {path}: cannot write into {anc} (permission denied); give another folder")
    return p


def check_out_file(path: str | Path, flag: str = "--out") -> Path:
    """An output file that can be written, checked before any work: not a folder, its folder creatable."""
    p = Path(path)
    if p.is_dir():
        raise CliError(f"{flag} {path}: this is a folder; give a file name, e.g. {p / 'params.yaml'}")
    check_out_dir(p.parent, flag=f"{flag} {path}: its folder")
    return p
