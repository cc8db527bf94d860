"""A segment being recorded from the browser, journaled to disk every second so that a closed tab or a killed
server loses at most the last second; `recover_journal` turns what a killed server left into segments.

While the policy drives, two recordings run side by side: the "observation" (every controller step, for APPLI)
and a `FeedbackRecording` (one row per decision step with the parameter set in force and its library index, and
the person's signals: thumbs as discrete feedback 1 / 0, the slider's score s in [-1, 1] as (s + 1) / 2), which
is saved as APPLE's "feedback" segments (format version 2)."""

from __future__ import annotations

import io
import json
import time
import uuid
from dataclasses import replace
from pathlib import Path

import numpy as np

from appl.datasets.interaction import DatasetError, InteractionDataset, Segment, SegmentRecorder, sub_segment
from appl.meta import write_bytes_atomic, write_json_atomic

JOURNAL = "journal"  # sub-folder of the dataset holding the recordings in progress


class LiveRecording:
    """One segment in progress (kind as in the interaction format, meta of the segment).

    kind: "demonstration", "intervention" or "observation" (an observation with any feedback gets meta
    ui_feedback: thumbs in its feedback field, slider scores in meta). meta: the segment's meta.
    root: the dataset folder (its journal/ receives the chunks).
    flush_every: seconds of wall time between journal chunks."""

    def __init__(self, kind: str, meta: dict, root: Path, flush_every: float = 1.0):
        self.kind = kind
        self.id = uuid.uuid4().hex[:12]
        self.meta = {**meta, "recording_id": self.id, "recorded_with": "appl ui"}
        self.rec = SegmentRecorder(kind, self.meta)
        self.dir = Path(root) / JOURNAL
        self.dir.mkdir(parents=True, exist_ok=True)
        self.flush_every = flush_every
        self.pending: list[tuple] = []
        self.chunks = 0
        self.last_flush = time.monotonic()
        self.scores: list[list[float]] = []  # [t, score in [-1, 1]] from the slider
        self.n_feedback = {1: 0, -1: 0}
        self._write_head()

    def __len__(self) -> int:
        return len(self.rec)

    def _write_head(self) -> None:
        write_json_atomic(self.dir / f"{self.id}.json", {"kind": self.kind, "meta": self.meta, "scores": self.scores})

    def add(self, t: float, scan, pose, vel, action, goal, plan, feedback: int = 0, theta=None, arm: int = -1) -> None:
        self.rec.add(t, scan, pose, vel, action, goal, plan, feedback, theta=theta, arm=arm)
        if feedback:
            self.n_feedback[feedback] += 1
        self.pending.append((t, np.asarray(scan, np.float32), np.asarray(pose, float)[:3], np.asarray(vel, float)[:2],
                             np.asarray(action, float)[:2], np.asarray(goal, float)[:2],
                             np.zeros((0, 2)) if plan is None else np.asarray(plan, float).reshape(-1, 2), feedback,
                             np.zeros(0) if theta is None else np.asarray(theta, float).reshape(-1), int(arm)))
        if time.monotonic() - self.last_flush >= self.flush_every:
            self.flush()

    def score(self, t: float, value: float) -> None:
        self.scores.append([round(float(t), 3), float(value)])
        self._write_head()

    def flush(self) -> None:
        self.last_flush = time.monotonic()
        if not self.pending:
            return
        rows = self.pending
        self.pending = []
        plans = [r[6] for r in rows]
        arrays = {"t": np.array([r[0] for r in rows]), "scan": np.stack([r[1] for r in rows]),
                  "pose": np.stack([r[2] for r in rows]), "vel": np.stack([r[3] for r in rows]),
                  "action": np.stack([r[4] for r in rows]), "goal": np.stack([r[5] for r in rows]),
                  "plan_xy": np.concatenate(plans) if plans else np.zeros((0, 2)),
                  "plan_len": np.array([len(p) for p in plans]), "feedback": np.array([r[7] for r in rows], np.int8),
                  "theta": np.stack([r[8] for r in rows]), "arm": np.array([r[9] for r in rows], np.int16)}
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        write_bytes_atomic(self.dir / f"{self.id}_{self.chunks:05d}.npz", buf.getvalue())
        self.chunks += 1

    def segment(self, until_t: float | None = None, from_t: float | None = None) -> Segment | None:
        """The recorded steps (those before `until_t`, from `from_t` on, if given) as a segment, None when there
        are none."""
        if not len(self.rec):
            return None
        seg = self.rec.segment()
        a = 0 if from_t is None else int(np.searchsorted(seg.t, from_t, side="left"))
        b = len(seg) if until_t is None else int(np.searchsorted(seg.t, until_t, side="left"))
        if b <= a:
            return None
        if (a, b) != (0, len(seg)):
            seg = sub_segment(seg, a, b)
        if self.scores:
            seg.meta["scores"] = [s for s in self.scores if (until_t is None or s[0] < until_t)
                                  and (from_t is None or s[0] >= from_t)]
            if not seg.meta["scores"]:
                del seg.meta["scores"]
        if seg.kind == "observation" and (np.any(seg.feedback != 0) or seg.meta.get("scores")):
            seg.meta["ui_feedback"] = True  # thumbs in `feedback`, slider scores in meta; not APPLE's v2 rows
        return seg

    def close(self, ds: InteractionDataset, until_t: float | None = None, **meta) -> int | None:
        """Append the segment to the dataset (index of the new segment, None if nothing was recorded) and
        remove the journal."""
        seg = self.segment(until_t)
        i = None
        if seg is not None:
            seg.meta.update(meta)
            i = ds.append(seg)
        self.discard()
        return i

    def close_at_takeover(self, ds: InteractionDataset, reset_t: float) -> list[int]:
        """End a watched stretch at a takeover: the steps before the reset point as usual; the steps after it
        (the problem building up, then rewound) only if the person gave feedback there, as an observation
        segment with meta ui_feedback and before_takeover: true (APPLI leaves those out of its observations)."""
        out = []
        tail = self.segment(from_t=reset_t)
        if tail is not None and tail.meta.get("ui_feedback"):
            tail.meta["before_takeover"] = True
            out.append(ds.append(tail))
        i = self.close(ds, until_t=reset_t)
        return out + ([] if i is None else [i])

    def discard(self) -> None:
        for p in self.dir.glob(f"{self.id}*"):
            p.unlink(missing_ok=True)


def feedback_segments(steps: Segment, signals: dict[str, list], meta: dict) -> list[Segment]:
    """APPLE's feedback segments from the decision steps `steps` (theta and arm filled) and the signals by type
    ({"discrete": [[t, e], ...], "continuous": [...]}): one segment per type that has signals."""
    out = []
    for ftype in ("discrete", "continuous"):
        sig = np.array(sorted(signals.get(ftype, [])), dtype=np.float64).reshape(-1, 2)
        if not len(sig):
            continue
        marks = np.zeros(len(steps), np.int8)  # the coarse per-step view: the step in force when a signal came
        for te, e in sig:
            i = int(np.searchsorted(steps.t, te, side="right")) - 1
            if i >= 0:
                marks[i] = 1 if e >= 0.5 else -1
        seg = replace(steps, kind="feedback", feedback=marks, meta={**meta, "feedback_type": ftype},
                      feedback_t=sig[:, 0].copy(), feedback_value=sig[:, 1].astype(np.float32))
        seg.validate("feedback recording")
        out.append(seg)
    return out


class FeedbackRecording(LiveRecording):
    """APPLE's feedback data while the policy drives: a row per decision step and the signals, journaled like
    the other recordings. meta: the segment's meta (it should hold space, policy_period and library)."""

    def __init__(self, meta: dict, root: Path, flush_every: float = 1.0):
        self.signals: dict[str, list] = {"discrete": [], "continuous": []}
        super().__init__("observation", meta, root, flush_every)  # rows as an observation; typed when saved
        self.kind = "feedback"

    def _write_head(self) -> None:
        write_json_atomic(self.dir / f"{self.id}.json", {"kind": "feedback", "meta": self.meta,
                                                         "signals": self.signals})

    def signal(self, t: float, ftype: str, value: float) -> None:
        """A thumbs signal (ftype "discrete", value 1 good / 0 bad) or a score in [0, 1] ("continuous")."""
        self.signals[ftype].append([round(float(t), 3), float(value)])
        self._write_head()

    @property
    def n_signals(self) -> int:
        return sum(len(v) for v in self.signals.values())

    def close(self, ds: InteractionDataset, **meta) -> list[int]:
        """Append a feedback segment per feedback type given (nothing when no signal came) and remove the
        journal."""
        out = []
        if len(self.rec) and self.n_signals:
            steps = self.rec.segment()
            out = [ds.append(seg) for seg in feedback_segments(steps, self.signals, {**steps.meta, **meta})]
        self.discard()
        return out


def recover_journal(ds: InteractionDataset) -> list[int]:
    """Append the recordings a killed server left in the journal (meta recovered: true); returns their indices.
    A recording already in the index (the server died between appending it and removing its journal) is only
    removed from the journal."""
    folder = ds.root / JOURNAL
    if not folder.is_dir():
        return []
    done = {e.get("meta", {}).get("recording_id") for e in ds.index["segments"]}
    out = []
    for head in sorted(folder.glob("*.json")):
        rid = head.stem
        try:
            info = json.loads(head.read_text())
            if rid not in done:
                is_fb = info["kind"] == "feedback"
                rec = SegmentRecorder("observation" if is_fb else info["kind"], {**info["meta"], "recovered": True})
                for chunk in sorted(folder.glob(f"{rid}_*.npz")):
                    with np.load(chunk) as z:
                        off = np.concatenate([[0], np.cumsum(z["plan_len"])])
                        has_theta = "theta" in z.files and z["theta"].shape[1] > 0
                        for k in range(len(z["t"])):
                            rec.add(z["t"][k], z["scan"][k], z["pose"][k], z["vel"][k], z["action"][k], z["goal"][k],
                                    z["plan_xy"][off[k]:off[k + 1]], int(z["feedback"][k]),
                                    theta=z["theta"][k] if has_theta else None,
                                    arm=int(z["arm"][k]) if "arm" in z.files else -1)
                if len(rec) and is_fb:
                    steps = rec.segment()
                    out += [ds.append(seg) for seg in feedback_segments(steps, info.get("signals", {}), steps.meta)]
                elif len(rec):
                    seg = rec.segment()
                    if info.get("scores"):
                        seg.meta["scores"] = info["scores"]
                    if seg.kind == "observation" and (np.any(seg.feedback != 0) or info.get("scores")):
                        seg.meta["ui_feedback"] = True
                    out.append(ds.append(seg))
        except (OSError, ValueError, KeyError, DatasetError) as exc:
            print(f"appl ui: journal {head.name} could not be recovered ({exc}); left in {folder}")
            continue
        for p in folder.glob(f"{rid}*"):
            p.unlink(missing_ok=True)
    return out
