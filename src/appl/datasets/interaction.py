"""Interaction data: demonstrations, interventions and evaluative feedback, on disk with a schema and a version.

A dataset is a folder `NAME.appldata/`:
  dataset.json   {"format": "appl-interaction", "version": 1, "laser": {...}, "segments": [...]}: the index
  seg_00000.npz  one segment per file, written atomically; its sha256 and length are in the index

A segment is a contiguous stretch of driving at the controller rate with everything needed to query the
navigation stack again offline (seed Eq. 2: G_theta(x_i) on the recorded x_i):
  t (n,) s; scan (n, beams) float32 ranges (inf = no return); pose (n, 3) odometry x, y, yaw;
  vel (n, 2) odometry v, w; action (n, 2) the driver's cmd_vel a_i; goal (n, 2);
  plan_xy (m, 2) + plan_offsets (n + 1,): the global plan in force at each step (navfn on the laser-built map);
  feedback (n,) int8 in {-1, 0, +1} (evaluative feedback; 0 = none).
Segment kinds: "demonstration" (APPLD), "intervention" (APPLI; meta: type "A" or "B", the reset state),
"feedback" (APPLE), and "observation" (the robot driving itself under its policy while the person watched and
saw no reason to intervene; action = the planner's own cmd_vel). Appending writes a new segment file, then
replaces the index atomically: a crash leaves the earlier data and a valid index. Loading checks the index,
every file's hash, shapes and consistency, and says what is wrong with which file.
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from appl.errors import ApplError
from appl.meta import write_bytes_atomic

FORMAT = "appl-interaction"
VERSION = 1
KINDS = ("demonstration", "intervention", "feedback", "observation")
ARRAYS = ("t", "scan", "pose", "vel", "action", "goal", "plan_xy", "plan_offsets", "feedback")


class DatasetError(ApplError):
    """A dataset file is missing, truncated or inconsistent. The message names the file and the problem."""


@dataclass
class Segment:
    kind: str
    t: np.ndarray
    scan: np.ndarray
    pose: np.ndarray
    vel: np.ndarray
    action: np.ndarray
    goal: np.ndarray
    plan_xy: np.ndarray
    plan_offsets: np.ndarray
    feedback: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)

    def plan(self, i: int) -> np.ndarray:
        return self.plan_xy[self.plan_offsets[i]:self.plan_offsets[i + 1]]

    def validate(self, where: str = "segment") -> None:
        n = len(self.t)
        if self.kind not in KINDS:
            raise DatasetError(f"{where}: kind must be one of {KINDS}, got {self.kind!r}")
        if n == 0:
            raise DatasetError(f"{where}: empty segment (no steps); record at least one step")
        shapes = {"scan": (n, None), "pose": (n, 3), "vel": (n, 2), "action": (n, 2), "goal": (n, 2),
                  "plan_offsets": (n + 1,), "feedback": (n,)}
        for name, shape in shapes.items():
            a = getattr(self, name)
            if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
                raise DatasetError(f"{where}: {name} has shape {a.shape}, expected {shape} for {n} steps")
        if self.plan_xy.ndim != 2 or self.plan_xy.shape[1] != 2:
            raise DatasetError(f"{where}: plan_xy must have shape (m, 2), got {self.plan_xy.shape}")
        off = self.plan_offsets
        if off[0] != 0 or off[-1] != len(self.plan_xy) or np.any(np.diff(off) < 0):
            raise DatasetError(f"{where}: plan_offsets do not index plan_xy (0 .. {len(self.plan_xy)}, nondecreasing)")
        if np.any(np.diff(self.t) <= 0):
            raise DatasetError(f"{where}: time stamps must increase")
        for name in ("pose", "vel", "action", "goal", "t"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise DatasetError(f"{where}: {name} holds NaN or inf")
        if np.any(np.isnan(self.scan)):
            raise DatasetError(f"{where}: scan holds NaN (use inf for no return)")
        if not np.all(np.isin(self.feedback, (-1, 0, 1))):
            raise DatasetError(f"{where}: feedback must be -1, 0 or +1")
        if self.kind == "intervention" and self.meta.get("type") not in ("A", "B"):
            raise DatasetError(f"{where}: an intervention needs meta type 'A' or 'B'")


def sub_segment(seg: Segment, a: int, b: int) -> Segment:
    """Steps a..b-1 of a segment, plans re-indexed."""
    a, b = max(0, a), min(len(seg), b)
    off = seg.plan_offsets
    return Segment(seg.kind, seg.t[a:b], seg.scan[a:b], seg.pose[a:b], seg.vel[a:b], seg.action[a:b],
                   seg.goal[a:b], seg.plan_xy[off[a]:off[b]], off[a:b + 1] - off[a], seg.feedback[a:b],
                   dict(seg.meta))


class SegmentRecorder:
    """Collects one segment step by step (any driver: simulated human, keyboard, a ROS bag reader)."""

    def __init__(self, kind: str, meta: dict | None = None):
        if kind not in KINDS:
            raise DatasetError(f"kind must be one of {KINDS}, got {kind!r}")
        self.kind = kind
        self.meta = dict(meta or {})
        self._rows: dict[str, list] = {k: [] for k in ("t", "scan", "pose", "vel", "action", "goal", "feedback")}
        self._plans: list[np.ndarray] = []

    def add(self, t: float, scan: np.ndarray, pose, vel, action, goal, plan: np.ndarray | None = None,
            feedback: int = 0) -> None:
        r = self._rows
        r["t"].append(float(t))
        r["scan"].append(np.asarray(scan, dtype=np.float32))
        r["pose"].append(np.asarray(pose, dtype=np.float64)[:3])
        r["vel"].append(np.asarray(vel, dtype=np.float64)[:2])
        r["action"].append(np.asarray(action, dtype=np.float64)[:2])
        r["goal"].append(np.asarray(goal, dtype=np.float64)[:2])
        r["feedback"].append(int(feedback))
        self._plans.append(np.zeros((0, 2)) if plan is None else np.asarray(plan, dtype=np.float64).reshape(-1, 2))

    def __len__(self) -> int:
        return len(self._rows["t"])

    def segment(self) -> Segment:
        r = self._rows
        if not r["t"]:
            raise DatasetError(f"{self.kind} recording: empty segment (no steps); record at least one step")
        offsets = np.zeros(len(self._plans) + 1, dtype=np.int64)
        offsets[1:] = np.cumsum([len(p) for p in self._plans])
        seg = Segment(self.kind, np.array(r["t"]), np.array(r["scan"], dtype=np.float32).reshape(len(r["t"]), -1),
                      np.array(r["pose"]).reshape(-1, 3), np.array(r["vel"]).reshape(-1, 2),
                      np.array(r["action"]).reshape(-1, 2), np.array(r["goal"]).reshape(-1, 2),
                      np.concatenate(self._plans) if self._plans else np.zeros((0, 2)), offsets,
                      np.array(r["feedback"], dtype=np.int8), dict(self.meta))
        seg.validate(f"{self.kind} recording")
        return seg


class InteractionDataset:
    """A folder of segments with an index. `append` never touches earlier segments."""

    def __init__(self, root: str | Path, laser: dict | None = None, create: bool = False):
        self.root = Path(root)
        self.index_path = self.root / "dataset.json"
        if create and not self.index_path.exists():
            self.root.mkdir(parents=True, exist_ok=True)
            self.index = {"format": FORMAT, "version": VERSION, "laser": laser or {}, "segments": []}
            self._write_index()
        else:
            self.index = self._read_index()

    def _read_index(self) -> dict:
        if not self.index_path.exists():
            raise DatasetError(f"{self.root}: no dataset.json; not an appl interaction dataset (create one with "
                               "InteractionDataset(path, create=True) or `appl record`)")
        try:
            idx = json.loads(self.index_path.read_text())
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{self.index_path}: not valid JSON ({exc}); the index is corrupt") from None
        if not isinstance(idx, dict) or idx.get("format") != FORMAT:
            raise DatasetError(f"{self.index_path}: format {FORMAT!r} expected")
        if idx.get("version", 0) > VERSION:
            raise DatasetError(f"{self.index_path}: version {idx['version']} is newer than this appl supports "
                               f"({VERSION}); upgrade appl")
        if not isinstance(idx.get("segments"), list):
            raise DatasetError(f"{self.index_path}: 'segments' must be a list")
        return idx

    def _write_index(self) -> None:
        write_bytes_atomic(self.index_path, (json.dumps(self.index, indent=1) + "\n").encode())

    def __len__(self) -> int:
        return len(self.index["segments"])

    def append(self, seg: Segment) -> int:
        seg.validate(f"new {seg.kind} segment")
        beams = self.index["laser"].get("beams")
        if beams is not None and seg.scan.shape[1] != beams:
            raise DatasetError(f"{self.root}: segment has {seg.scan.shape[1]} beams, the dataset {beams}")
        i = len(self.index["segments"])
        name = f"seg_{i:05d}.npz"
        buf = io.BytesIO()
        np.savez_compressed(buf, **{k: getattr(seg, k) for k in ARRAYS})
        data = buf.getvalue()
        write_bytes_atomic(self.root / name, data)
        self.index["segments"].append({"file": name, "kind": seg.kind, "n": len(seg),
                                       "sha256": hashlib.sha256(data).hexdigest(), "meta": seg.meta})
        self._write_index()
        return i

    def segment(self, i: int) -> Segment:
        try:
            entry = self.index["segments"][i]
        except IndexError:
            raise DatasetError(f"{self.root}: no segment {i} (the dataset has {len(self)})") from None
        path = self.root / entry["file"]
        if not path.exists():
            raise DatasetError(f"{path}: listed in the index but missing")
        data = path.read_bytes()
        if hashlib.sha256(data).hexdigest() != entry.get("sha256"):
            raise DatasetError(f"{path}: content does not match the index (truncated or modified)")
        try:
            with np.load(io.BytesIO(data)) as z:
                arrays = {k: z[k] for k in ARRAYS}
        except (KeyError, ValueError, OSError) as exc:
            raise DatasetError(f"{path}: unreadable segment ({exc})") from None
        seg = Segment(entry["kind"], meta=entry.get("meta", {}), **arrays)
        if len(seg) != entry.get("n"):
            raise DatasetError(f"{path}: {len(seg)} steps, the index says {entry.get('n')}")
        seg.validate(str(path))
        return seg

    def segments(self, kind: str | None = None) -> list[Segment]:
        return [self.segment(i) for i, e in enumerate(self.index["segments"]) if kind is None or e["kind"] == kind]
