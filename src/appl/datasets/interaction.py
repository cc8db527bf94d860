"""Interaction data: demonstrations, interventions and evaluative feedback, on disk with a schema and a version.

A dataset is a folder `NAME.appldata/`:
  dataset.json   {"format": "appl-interaction", "version": 2, "laser": {...}, "segments": [...]}: the index
  seg_00000.npz  one segment per file, written atomically; its sha256 and length are in the index

A segment is a contiguous stretch of driving at the controller rate with everything needed to query the
navigation stack again offline (seed Eq. 2: G_theta(x_i) on the recorded x_i):
  t (n,) s; scan (n, beams) float32 ranges (inf = no return); pose (n, 3) odometry x, y, yaw;
  vel (n, 2) odometry v, w; action (n, 2) the driver's cmd_vel a_i; goal (n, 2);
  plan_xy (m, 2) + plan_offsets (n + 1,): the global plan in force at each step (navfn on the laser-built map);
  feedback (n,) int8 in {-1, 0, +1}: a coarse per-step view of evaluative feedback (+1 good, -1 bad at the step
  a signal arrived; 0 = none).
Version 2 adds, for evaluative feedback (APPLE, seed Sec. 6):
  theta (n, P) the parameter set in force at each step ((n, 0) when not recorded); arm (n,) int16 its index in
  the parameter library (-1 = not from a library); feedback_t (m,) the time each signal arrived and
  feedback_value (m,) its value e: 1 good / 0 bad for discrete feedback, a score in [0, 1] for continuous.
  A "feedback" segment holds one row per decision step (the policy was asked for parameters at each row: the
  meta-observation inputs, theta and arm), and meta "feedback_type" ("discrete" | "continuous"),
  "space" (the names of Theta) and "library" (its parameter sets, when arm is used). How a signal is credited
  to the decisions before it is appl.datasets.feedback.credit. Version-1 datasets load with empty theta,
  arm = -1 and no signals.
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
VERSION = 2
KINDS = ("demonstration", "intervention", "feedback", "observation")
ARRAYS = ("t", "scan", "pose", "vel", "action", "goal", "plan_xy", "plan_offsets", "feedback")
ARRAYS_V2 = ("theta", "arm", "feedback_t", "feedback_value")  # absent in version-1 files
FEEDBACK_TYPES = ("discrete", "continuous")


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
    theta: np.ndarray | None = None
    arm: np.ndarray | None = None
    feedback_t: np.ndarray | None = None
    feedback_value: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.t)
        if self.theta is None:
            self.theta = np.zeros((n, 0))
        if self.arm is None:
            self.arm = np.full(n, -1, dtype=np.int16)
        if self.feedback_t is None:
            self.feedback_t = np.zeros(0)
        if self.feedback_value is None:
            self.feedback_value = np.zeros(0, dtype=np.float32)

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
        self._validate_feedback(where)

    def _validate_feedback(self, where: str) -> None:
        n = len(self.t)
        if self.theta.ndim != 2 or self.theta.shape[0] != n:
            raise DatasetError(f"{where}: theta has shape {self.theta.shape}, expected ({n}, P)")
        if self.arm.shape != (n,) or not np.issubdtype(self.arm.dtype, np.integer):
            raise DatasetError(f"{where}: arm must be {n} integers (library index, -1 = none)")
        ft, fv = self.feedback_t, self.feedback_value
        if ft.ndim != 1 or fv.shape != ft.shape:
            raise DatasetError(f"{where}: feedback_t {ft.shape} and feedback_value {fv.shape} must be equal 1-D")
        if not (np.all(np.isfinite(ft)) and np.all(np.isfinite(fv)) and np.all(np.isfinite(self.theta))):
            raise DatasetError(f"{where}: theta or feedback holds NaN or inf")
        if np.any(np.diff(ft) < 0):
            raise DatasetError(f"{where}: feedback_t must not decrease")
        if np.any((fv < 0) | (fv > 1)):
            bad = float(fv[(fv < 0) | (fv > 1)][0])
            raise DatasetError(f"{where}: feedback value {bad:g} outside [0, 1] (1 = good, 0 = bad, or a score)")
        if self.kind != "feedback":
            return
        ftype = self.meta.get("feedback_type")
        if ftype not in FEEDBACK_TYPES:
            raise DatasetError(f"{where}: a feedback segment needs meta feedback_type in {FEEDBACK_TYPES}, "
                               f"got {ftype!r}")
        if ftype == "discrete" and not np.all(np.isin(fv, (0.0, 1.0))):
            raise DatasetError(f"{where}: discrete feedback must be 1 (good) or 0 (bad); use feedback_type "
                               "'continuous' for scores")
        if self.theta.shape[1] == 0:
            raise DatasetError(f"{where}: a feedback segment needs the parameter set in force (theta) per step")
        names = self.meta.get("space")
        if names is not None and len(names) != self.theta.shape[1]:
            raise DatasetError(f"{where}: theta has {self.theta.shape[1]} columns, meta space names {len(names)}")
        lib = self.meta.get("library")
        if np.any(self.arm >= 0):
            if not lib:
                raise DatasetError(f"{where}: arm indices without a meta library")
            if int(self.arm.max()) >= len(lib) or int(self.arm.min()) < -1:
                raise DatasetError(f"{where}: arm index {int(self.arm.max())} outside the library of {len(lib)}")


def sub_segment(seg: Segment, a: int, b: int) -> Segment:
    """Steps a..b-1 of a segment, plans re-indexed."""
    a, b = max(0, a), min(len(seg), b)
    off = seg.plan_offsets
    t_lo = seg.t[a] if a < len(seg) else np.inf
    t_hi = seg.t[b] if b < len(seg) else np.inf
    keep = (seg.feedback_t >= t_lo) & (seg.feedback_t < t_hi) if a > 0 or b < len(seg) else \
        np.ones(len(seg.feedback_t), dtype=bool)
    return Segment(seg.kind, seg.t[a:b], seg.scan[a:b], seg.pose[a:b], seg.vel[a:b], seg.action[a:b],
                   seg.goal[a:b], seg.plan_xy[off[a]:off[b]], off[a:b + 1] - off[a], seg.feedback[a:b],
                   dict(seg.meta), seg.theta[a:b], seg.arm[a:b], seg.feedback_t[keep], seg.feedback_value[keep])


class SegmentRecorder:
    """Collects one segment step by step (any driver: simulated human, keyboard, a ROS bag reader)."""

    def __init__(self, kind: str, meta: dict | None = None):
        if kind not in KINDS:
            raise DatasetError(f"kind must be one of {KINDS}, got {kind!r}")
        self.kind = kind
        self.meta = dict(meta or {})
        self._rows: dict[str, list] = {k: [] for k in ("t", "scan", "pose", "vel", "action", "goal", "feedback")}
        self._plans: list[np.ndarray] = []
        self._theta: list[np.ndarray] = []
        self._arm: list[int] = []
        self._signals: list[tuple[float, float]] = []

    def add(self, t: float, scan: np.ndarray, pose, vel, action, goal, plan: np.ndarray | None = None,
            feedback: int = 0, theta: np.ndarray | None = None, arm: int = -1) -> None:
        """One step. theta/arm: the parameter set in force and its library index (feedback segments)."""
        r = self._rows
        r["t"].append(float(t))
        r["scan"].append(np.asarray(scan, dtype=np.float32))
        r["pose"].append(np.asarray(pose, dtype=np.float64)[:3])
        r["vel"].append(np.asarray(vel, dtype=np.float64)[:2])
        r["action"].append(np.asarray(action, dtype=np.float64)[:2])
        r["goal"].append(np.asarray(goal, dtype=np.float64)[:2])
        r["feedback"].append(int(feedback))
        self._plans.append(np.zeros((0, 2)) if plan is None else np.asarray(plan, dtype=np.float64).reshape(-1, 2))
        self._theta.append(np.zeros(0) if theta is None else np.asarray(theta, dtype=np.float64).reshape(-1))
        self._arm.append(int(arm))

    def signal(self, t: float, value: float) -> None:
        """An evaluative feedback signal e (1 good / 0 bad, or a score in [0, 1]) arriving at time t; the step
        being recorded then gets the coarse per-step mark (+1 if e >= 0.5, else -1)."""
        self._signals.append((float(t), float(value)))
        if self._rows["feedback"]:
            self._rows["feedback"][-1] = 1 if value >= 0.5 else -1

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
        widths = {len(th) for th in self._theta}
        if len(widths) > 1:
            raise DatasetError(f"{self.kind} recording: theta of different lengths {sorted(widths)}")
        seg.theta = np.array(self._theta, dtype=np.float64).reshape(len(r["t"]), -1)
        seg.arm = np.array(self._arm, dtype=np.int16)
        sig = np.array(self._signals, dtype=np.float64).reshape(-1, 2)
        seg.feedback_t, seg.feedback_value = sig[:, 0].copy(), sig[:, 1].astype(np.float32)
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
        np.savez_compressed(buf, **{k: getattr(seg, k) for k in ARRAYS + ARRAYS_V2})
        data = buf.getvalue()
        write_bytes_atomic(self.root / name, data)
        self.index["version"] = VERSION  # the new segment holds version-2 arrays; earlier segments still load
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
                arrays.update({k: z[k] for k in ARRAYS_V2 if k in z.files})  # version-1 files have none
        except (KeyError, ValueError, OSError) as exc:
            raise DatasetError(f"{path}: unreadable segment ({exc})") from None
        seg = Segment(entry["kind"], meta=entry.get("meta", {}), **arrays)
        if len(seg) != entry.get("n"):
            raise DatasetError(f"{path}: {len(seg)} steps, the index says {entry.get('n')}")
        seg.validate(str(path))
        return seg

    def segments(self, kind: str | None = None) -> list[Segment]:
        return [self.segment(i) for i, e in enumerate(self.index["segments"]) if kind is None or e["kind"] == kind]
