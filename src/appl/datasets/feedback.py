"""How an evaluative feedback signal is credited to the decisions before it (APPLE, seed Sec. 6).

A person presses "good job" / "bad job" (or gives a score) some time after the behaviour they judge: they watch
for a moment, form an impression, then react. The signal arriving at time t_e is credited to every decision
step whose parameter set was in force during the credit window [t_e - earliest, t_e - latest] (default
[t_e - 3.5 s, t_e - 0.5 s]: a reaction delay of 0.5 to 1.5 s after an impression of about 2 s of driving), with
the weight = the share of the window the step was in force (so a signal's weights sum to 1 when the whole window
lies inside the run). This is the TAMER-style uniform credit over a delay window (Knox and Stone), and the same
rule for real and for simulated people: nothing here looks at who gave the signal. The authors' crediting is
unknown (appl_reference Part B 4.4); this window is our documented choice.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from appl.datasets.interaction import DatasetError, Segment


def decision_meta(policy, policy_period: float) -> dict:
    """What a feedback segment's meta records of the policy that drove: Theta's names, the decision period, and
    its parameter library with the sets' names when it has one (`library_list`, `set_names`; else None)."""
    lib = getattr(policy, "library_list", None)
    return {"space": list(policy.space.names), "policy_period": policy_period,
            "library": None if lib is None else [list(map(float, th)) for th in lib],
            "set_names": None if lib is None else list(getattr(policy, "set_names", []))}


@dataclass(frozen=True)
class CreditWindow:
    """The delay window of a feedback signal.

    earliest: seconds before the signal at which the judged behaviour may begin.
    latest: seconds before the signal at which the judged behaviour ends (the shortest reaction delay).
    """

    earliest: float = 3.5
    latest: float = 0.5

    def check(self) -> None:
        if not (0 <= self.latest < self.earliest):
            raise ValueError(f"credit window: need 0 <= latest ({self.latest}) < earliest ({self.earliest}) seconds")


def step_intervals(seg: Segment) -> tuple[np.ndarray, np.ndarray]:
    """When each decision step's parameter set was in force: [t_i, t_{i+1}), the last one for one policy period
    (meta "policy_period", else the median step)."""
    t = seg.t
    period = float(seg.meta.get("policy_period") or (np.median(np.diff(t)) if len(t) > 1 else 1.0))
    end = np.append(t[1:], t[-1] + period)
    return t, end


def credit(seg: Segment, window: CreditWindow = CreditWindow()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row, e, weight) for every (signal, decision step) pair the window links, in signal order."""
    start, end = step_intervals(seg)
    rows, vals, weights = [], [], []
    span = window.earliest - window.latest
    for te, e in zip(seg.feedback_t, seg.feedback_value):
        lo, hi = te - window.earliest, te - window.latest
        overlap = np.minimum(end, hi) - np.maximum(start, lo)
        idx = np.flatnonzero(overlap > 1e-9)
        rows.append(idx)
        vals.append(np.full(len(idx), float(e)))
        weights.append(overlap[idx] / span)
    if not rows:
        return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0)
    return np.concatenate(rows).astype(np.int64), np.concatenate(vals), np.concatenate(weights)


@dataclass
class FeedbackTable:
    """The supervised dataset F = {x_j, theta_j, e_j} (seed Eq. 7) with credit weights: seg[j], row[j] index the
    decision step of sample j in the segments given."""

    seg: np.ndarray
    row: np.ndarray
    e: np.ndarray
    weight: np.ndarray
    signals: int  # feedback signals in the data (before crediting)
    feedback_type: str

    def __len__(self) -> int:
        return len(self.e)


def feedback_table(segments: Sequence[Segment], window: CreditWindow = CreditWindow()) -> FeedbackTable:
    """Credit every signal of the feedback segments. Raises DatasetError when there is nothing to learn from
    or the segments mix discrete and continuous feedback."""
    window.check()
    if not segments:
        raise DatasetError("no feedback segments; record some with a person or the simulated evaluator")
    types = {s.meta.get("feedback_type") for s in segments}
    if len(types) != 1:
        raise DatasetError(f"the segments mix feedback types {sorted(map(str, types))}; learn from one kind")
    parts = [credit(s, window) for s in segments]
    signals = int(sum(len(s.feedback_t) for s in segments))
    if signals == 0:
        raise DatasetError(f"the {len(segments)} feedback segments hold no feedback signal; nothing to learn from")
    seg = np.concatenate([np.full(len(p[0]), i) for i, p in enumerate(parts)]).astype(np.int64)
    table = FeedbackTable(seg, np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                          np.concatenate([p[2] for p in parts]), signals, types.pop())
    if len(table) == 0:
        raise DatasetError(f"none of the {signals} signals falls after a decision step within the credit window")
    return table
