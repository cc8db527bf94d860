"""The learner contract, shared by every APPL method.

    learn(data, config, *, log=print) -> ParameterPolicy

`data` is what the method learns from: interaction segments (appl.datasets.interaction.Segment) of the kinds
in `DATA_KINDS`, or, for APPLR, the meta-environment's config. `config` is the method's dataclass, defined beside
its learner (APPLDConfig, APPLIConfig, APPLEConfig, APPLRConfig); None means its defaults. The returned policy
satisfies appl.policies.base.ParameterPolicy, can be saved with its `save(path)`, and records in
meta["lineage"] what it was learned from (appl.policies.lineage). Bad data raises LearnerError (one line)
before any learning starts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from appl.errors import ApplError
from appl.policies.base import ParameterPolicy


class LearnerError(ApplError):
    """The data or the settings cannot be learned from. The message names the problem and the fix."""


class Learner(Protocol):
    def __call__(self, data: Any, config: Any = None, *, log: Callable[[str], None] = print) -> ParameterPolicy: ...


#: method -> "module:function" of its learn() (imported when used) and the segment kinds it reads
LEARNERS: dict[str, str] = {
    "appld": "appl.learners.appld:learn",
    "appli": "appl.learners.appli:learn",
    "apple": "appl.learners.apple:learn",
    "applr": "appl.learners.applr:learn",
}
DATA_KINDS: dict[str, tuple[str, ...]] = {
    "appld": ("demonstration",),
    "appli": ("intervention", "observation"),
    "apple": ("feedback",),
}


def get_learner(method: str) -> Learner:
    import importlib

    if method not in LEARNERS:
        raise LearnerError(f"unknown learner {method!r}; known: {', '.join(LEARNERS)}")
    module, fn = LEARNERS[method].split(":")
    return getattr(importlib.import_module(module), fn)


def check_kinds(method: str, segments: Sequence[Any]) -> None:
    """Refuse data of the wrong kind for `method` before any work."""
    want = DATA_KINDS[method]
    wrong = sorted({s.kind for s in segments} - set(want))
    if not segments or wrong:
        got = ", ".join(sorted({s.kind for s in segments})) or "no segments"
        raise LearnerError(f"{method.upper()} learns from {' and '.join(want)} segments; the data holds {got}")
