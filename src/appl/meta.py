"""Provenance written next to every result: versions, platform, command line, config and seeds."""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGES = ("appl", "numpy", "scipy", "numba", "matplotlib", "gymnasium", "stable-baselines3", "torch", "cma",
            "ray", "ir-sim")


def versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            continue
    return out


def to_jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {k: to_jsonable(v) for k, v in dataclasses.asdict(obj).items()}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    return obj


_UMASK = os.umask(0)
os.umask(_UMASK)


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write a file so that a crash leaves either the old file or the new one, never a torn one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    return write_bytes_atomic(path, text.encode())


def write_json_atomic(path: str | Path, data: Any) -> Path:
    return write_text_atomic(path, json.dumps(to_jsonable(data), indent=2) + "\n")


def run_record(config: Any, seeds: Any) -> dict:
    return {"command": sys.argv, "cwd": os.getcwd(), "versions": versions(), "config": to_jsonable(config),
            "seeds": to_jsonable(seeds)}


def spawn_pool_possible() -> bool:
    """False when the main program is a script read from stdin (`python - <<EOF`): spawned workers would try to
    re-import a file named '<stdin>', die, and be respawned forever, so callers run in process instead."""
    import sys

    main_file = getattr(sys.modules.get("__main__"), "__file__", None)
    return not (isinstance(main_file, str) and main_file.startswith("<"))
