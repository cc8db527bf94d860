"""What a policy file was learned from: its lineage record, stored in the file's meta["lineage"].

The record (JSON types only):
  learner     "appld" | "appli" | "apple" | "applr" | "fixed" ...
  data        [{"kind", "sha256", "segments", "path"}]: the interaction data (sha256 of the segments' arrays,
              so a copied dataset is the same data) or, for APPLR, the meta-environment's world spec
  parents     [{"name", "sha256", "path"}]: the policies it was derived from (a base policy, exploration policies)
  config      the learner's config as a dict
  seed        the seed of the learning run
  versions    appl.meta.versions() when it was learned
  evaluation  what it passed before it was kept (None until evaluated): {"protocol", "worlds", "trials",
              "mean_time", "baseline", "baseline_mean_time", ...}
The set Pi of the cycle of learning is a folder of such files; parents link them into a tree.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from appl.meta import to_jsonable, versions

LINEAGE_KEY = "lineage"


def segments_digest(segments: Sequence[Any]) -> str:
    """sha256 over every array of the segments, in order (the data a learner saw, wherever it is stored)."""
    digest = hashlib.sha256()
    for seg in segments:
        digest.update(seg.kind.encode())
        for name in ("t", "scan", "pose", "vel", "action", "goal", "plan_xy", "plan_offsets", "feedback"):
            digest.update(np.ascontiguousarray(getattr(seg, name)).tobytes())
        if seg.kind == "feedback":  # evaluative feedback (interaction format version 2)
            for name in ("theta", "arm", "feedback_t", "feedback_value"):
                digest.update(np.ascontiguousarray(getattr(seg, name)).tobytes())
    return digest.hexdigest()


def file_sha256(path: str | Path) -> str:
    """sha256 of a policy file (the registry's digest, which identifies file-based policies)."""
    from appl.policies.registry import file_digest

    return file_digest(path)


def data_record(segments: Sequence[Any], path: str | Path | None = None) -> dict:
    kinds = sorted({s.kind for s in segments})
    return {"kind": "+".join(kinds), "sha256": segments_digest(segments), "segments": len(segments),
            "path": None if path is None else str(path)}


def parent_record(path: str | Path, name: str | None = None) -> dict:
    path = Path(path)
    return {"name": name or path.stem, "sha256": file_sha256(path), "path": str(path.resolve())}


def make_lineage(learner: str, data: Sequence[dict] = (), parents: Sequence[dict] = (), config: Any = None,
                 seed: int | None = None, evaluation: dict | None = None) -> dict:
    """A lineage record (see the module docstring)."""
    return {"learner": learner, "data": list(data), "parents": list(parents), "config": to_jsonable(config),
            "seed": seed, "versions": versions(), "evaluation": evaluation}
