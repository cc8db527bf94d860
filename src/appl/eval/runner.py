"""Evaluate policies x worlds x trials in parallel, append every finished trial to rows.csv, resume after a kill.

Task = (policy, world index in the resolved world list, trial). Its seed is

    seed = int.from_bytes(blake2b(f"{protocol.seed}|{world name}|{trial}", digest_size=8), "little") % 2**32

It does not depend on the policy, so every policy meets the same laser noise / start jitter in the same trial
(common random numbers: paired comparisons have less variance), nor on the process, host or backend (hashlib,
not Python's salted hash()), so serial, parallel and Ray runs give identical rows.

Files in the run folder:
    config.json   protocol, policies (with theta), worlds, trials, seed rule, versions (written at the start)
    rows.csv      one line per finished trial, appended and fsynced line by line; a trailing partial line from a
                  kill is dropped on resume, so earlier rows are never lost and nothing saved is recomputed
    summary.json  statistics at the end (appl.eval.stats.summarize)
    rows.parquet  the rows again, when pyarrow is installed
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import socket
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from appl.eval.protocols import (
    OUTCOMES,
    RUNNER_START_GOALS,
    EvalError,
    Protocol,
    RunMismatchError,
    apply_start_goal,
    barn_score,
    episode_config,
    get_protocol,
    trial_time,
)
from appl.eval.protocols import worlds_for as _worlds_for
from appl.meta import run_record, spawn_pool_possible, to_jsonable, write_json_atomic, write_text_atomic
from appl.policies.registry import PolicySpec, build_policy

COLUMNS = ("policy", "world", "world_index", "trial", "seed", "outcome", "time", "trial_time", "path_length",
           "recoveries", "score", "wall_time")
INT_COLUMNS = frozenset({"world_index", "trial", "seed", "recoveries"})
FLOAT_COLUMNS = frozenset({"time", "trial_time", "path_length", "score", "wall_time"})
# The runner protocols (barn-timing, ros-jackal) add these: the simulated time at which the movement-start timer
# last restarted and at the end, the seconds of in-place rotation and of blocked contact, and the start trace
# ("t,x,y;..." at 10 Hz while within twice the timer radius of the start), enough to recompute the timer.
EXTRA_COLUMNS = ("move_start", "sim_end", "rotating", "contact_s", "start_trace")
EXTRA_FLOAT_COLUMNS = frozenset({"move_start", "sim_end", "rotating", "contact_s"})
SEED_RULE = ("seed = int.from_bytes(blake2b(f'{protocol.seed}|{world name}|{trial}', digest_size=8).digest(), "
             "'little') % 2**32; independent of the policy (common random numbers) and of the process")
FORMAT = 1

Task = tuple[int, int, int, int]  # (policy index, world index, trial, seed)


class TaskError(RuntimeError):
    """One trial raised inside a worker; the message names the task."""


def trial_seed(base_seed: int, world_name: str, trial: int) -> int:
    digest = hashlib.blake2b(f"{int(base_seed)}|{world_name}|{int(trial)}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") % 2**32


# ---------------------------------------------------------------------------------------------- rows.csv
def columns_for(protocol: Protocol) -> tuple[str, ...]:
    """rows.csv columns: COLUMNS, plus EXTRA_COLUMNS for the runner protocols."""
    return COLUMNS + (EXTRA_COLUMNS if protocol.start_goal in RUNNER_START_GOALS else ())


def format_row(row: dict[str, Any]) -> str:
    buf = io.StringIO()
    cols = COLUMNS + tuple(c for c in EXTRA_COLUMNS if c in row)
    csv.writer(buf, lineterminator="\n").writerow([row[c] for c in cols])
    return buf.getvalue()


@dataclass
class RowsFile:
    path: Path
    rows: list[dict[str, Any]]
    lines: list[int]  # the file line of each row (1 = header)
    complete_bytes: int  # length of the file up to the end of its last complete line
    partial_tail: bool  # the file ended in a partial line (a kill mid-write), which was ignored


def read_rows(path: str | Path) -> RowsFile:
    """Read and validate rows.csv. A trailing line without its newline is a write cut short and is ignored;
    anything else that is wrong raises EvalError naming the file and line."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise EvalError(f"{path} not found; run 'appl evaluate' first or point at a run folder") from None
    if not raw.strip():
        raise EvalError(f"{path} is empty (no header line); rerun the evaluation with --no-resume")
    end = raw.rfind(b"\n") + 1
    partial = end < len(raw)
    try:
        text = raw[:end].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise EvalError(f"{path} is not UTF-8 text ({exc}); it is not a rows.csv written by appl") from None
    lines = text.splitlines()
    if not lines:
        raise EvalError(f"{path} has no complete header line; rerun the evaluation with --no-resume")
    header = next(csv.reader([lines[0]]))
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise EvalError(f"{path}, line 1: missing column(s) {', '.join(missing)}; expected header "
                        f"{','.join(COLUMNS)}")
    rows, line_numbers = [], []
    for n, fields in enumerate(csv.reader(lines[1:]), start=2):
        if not fields:
            continue
        if len(fields) != len(header):
            raise EvalError(f"{path}, line {n}: {len(fields)} fields, expected {len(header)}; delete that line "
                            "(the trial reruns on resume) or rerun with --no-resume")
        rec = dict(zip(header, fields))
        row: dict[str, Any] = {}
        for c in COLUMNS + tuple(c for c in EXTRA_COLUMNS if c in rec):
            v = rec[c]
            try:
                if c in INT_COLUMNS:
                    row[c] = int(v)
                elif c in FLOAT_COLUMNS or c in EXTRA_FLOAT_COLUMNS:
                    row[c] = float(v)
                    if not math.isfinite(row[c]):
                        raise ValueError
                else:
                    row[c] = v
            except ValueError:
                kind = "an integer" if c in INT_COLUMNS else "a finite number"
                raise EvalError(f"{path}, line {n}: column {c!r} must be {kind}, got {v!r}; delete that line "
                                "(the trial reruns on resume) or rerun with --no-resume") from None
        if row["outcome"] not in OUTCOMES:
            raise EvalError(f"{path}, line {n}: outcome {row['outcome']!r} is not one of {', '.join(OUTCOMES)}")
        rows.append(row)
        line_numbers.append(n)
    return RowsFile(path, rows, line_numbers, end, partial)


class RowWriter:
    """Appends whole lines; flush + fsync after each so a kill can only cut the line being written."""

    def __init__(self, path: Path):
        self.fh = open(path, "a", encoding="utf-8", newline="")

    def write(self, row: dict[str, Any]) -> None:
        self.fh.write(format_row(row))
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self) -> None:
        self.fh.close()


# ---------------------------------------------------------------------------------------------- the worker
@dataclass(frozen=True)
class EvalContext:
    """What every worker needs, sent once per process (Pool initializer / one Ray object)."""

    key: str  # hash of the rest: the per-process caches are keyed by it
    worlds_spec: str
    barn_root: str | None
    protocol: Protocol
    policies: tuple[PolicySpec, ...]
    world_names: tuple[str, ...]


_CACHE: dict[str, Any] = {"key": None}  # per process: resolved worlds, geometries, optimal times, built policies


def _state(ctx: EvalContext) -> dict[str, Any]:
    if _CACHE["key"] != ctx.key:
        from appl.world.registry import resolve_worlds

        worlds = apply_start_goal(resolve_worlds(ctx.worlds_spec, barn_root=ctx.barn_root), ctx.protocol)
        names = tuple(w.name for w in worlds)
        if names != ctx.world_names:
            raise TaskError(f"world spec {ctx.worlds_spec!r} resolved to different worlds in this process "
                            f"({len(names)} worlds); the worker must see the same files as the driver")
        _CACHE.clear()
        _CACHE.update(key=ctx.key, worlds=worlds, geometry={}, ot={}, policies={},
                      config=episode_config(ctx.protocol))
    return _CACHE


def execute_task(ctx: EvalContext, task: Task) -> dict[str, Any]:
    """Run one trial and return its row (module-level and argument-only, so Pool and Ray can ship it)."""
    from appl.episode.runner import run_episode
    from appl.robot.geometry import Geometry
    from appl.world.barn import barn_optimal_time

    pi, wi, trial, seed = task
    spec = ctx.policies[pi]
    try:
        st = _state(ctx)
        world = st["worlds"][wi]
        geometry = st["geometry"].get(wi)
        if geometry is None:  # the obstacle index is read-only: build it once per world and process
            geometry = st["geometry"][wi] = Geometry(world)
            st["ot"][wi] = barn_optimal_time(world)
        policy = st["policies"].get(pi)
        if policy is None:
            policy = st["policies"][pi] = build_policy(spec)
        res = run_episode(world, policy, seed, st["config"], geometry=geometry)
    except Exception as exc:  # name the task; the original traceback stays in the worker's stderr
        raise TaskError(f"trial failed: policy {spec.name!r}, world {ctx.world_names[wi]!r} (index {wi}), "
                        f"trial {trial}, seed {seed}: {type(exc).__name__}: {exc}") from exc
    t = round(float(res.time), 6)
    row = {"policy": spec.name, "world": world.name, "world_index": wi, "trial": trial, "seed": seed,
           "outcome": res.outcome, "time": t, "trial_time": 0.0, "path_length": round(float(res.path_length), 4),
           "recoveries": int(res.n_recoveries), "score": round(barn_score(res.success, t, st["ot"][wi]), 6),
           "wall_time": round(float(res.wall_time), 4)}
    row["trial_time"] = round(trial_time(row, ctx.protocol), 6)
    if ctx.protocol.start_goal in RUNNER_START_GOALS:
        st = res.stats
        row.update(move_start=round(st.timer_start, 4), sim_end=round(st.sim_end, 4), rotating=round(st.rotating, 3),
                   contact_s=round(st.contact, 3),
                   start_trace=";".join(f"{t:g},{x:g},{y:g}" for t, x, y in st.start_trace))
    return row


_WORKER_CTX: list[EvalContext] = []


def _init_worker(ctx: EvalContext) -> None:
    _WORKER_CTX[:] = [ctx]


def _pool_task(task: Task) -> dict[str, Any]:
    return execute_task(_WORKER_CTX[0], task)


def _ray_task(ctx: EvalContext, task: Task) -> dict[str, Any]:
    return execute_task(ctx, task)


# ---------------------------------------------------------------------------------------------- backends
def _run_serial(ctx: EvalContext, tasks: Sequence[Task]) -> Iterator[dict[str, Any]]:
    for task in tasks:
        yield execute_task(ctx, task)  # looked up at call time: tests count calls by patching it


def _run_pool(ctx: EvalContext, tasks: Sequence[Task], workers: int) -> Iterator[dict[str, Any]]:
    import multiprocessing as mp

    # spawn: no forked numba/BLAS thread state, and the same behaviour on Linux, macOS and Windows
    with mp.get_context("spawn").Pool(workers, initializer=_init_worker, initargs=(ctx,)) as pool:
        # chunksize 1: a trial takes ~1 s, far above the IPC cost, and finished rows arrive one by one
        yield from pool.imap_unordered(_pool_task, tasks, chunksize=1)


def _require_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise EvalError("the ray backend needs Ray, which is not installed: pip install 'appl[distributed]' "
                        "(or use the local backend: drop --ray)") from None
    return ray


def _run_ray(ctx: EvalContext, tasks: Sequence[Task], address: str | None, max_inflight: int | None
             ) -> Iterator[dict[str, Any]]:
    ray = _require_ray()
    started = not ray.is_initialized()
    if started:
        ray.init(address=address or None, include_dashboard=False, log_to_driver=False)
    pending: list[Any] = []
    try:
        remote = ray.remote(num_cpus=1)(_ray_task)
        ctx_ref = ray.put(ctx)
        limit = max_inflight or max(1, 2 * int(ray.cluster_resources().get("CPU", 1)))
        queue = list(tasks)[::-1]
        while queue or pending:
            while queue and len(pending) < limit:  # bounded in flight: rows stream back, memory stays flat
                pending.append(remote.remote(ctx_ref, queue.pop()))
            done, pending = ray.wait(pending, num_returns=1)
            try:
                yield ray.get(done[0])
            except ray.exceptions.RayTaskError as exc:
                cause = getattr(exc, "cause", None)
                raise TaskError(str(cause) if cause is not None else str(exc)) from None
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


# ---------------------------------------------------------------------------------------------- the run
def _identity(config: dict[str, Any]) -> dict[str, Any]:
    """The part of config.json a resumed run must match. A policy's 'source' is informational (a moved file
    with the same theta is the same policy)."""
    pols = sorted(({"name": p["name"], "kind": p["kind"],
                    "data": {k: v for k, v in p["data"].items() if k != "source"}} for p in config["policies"]),
                  key=lambda p: p["name"])
    return json.loads(json.dumps(to_jsonable({"protocol": config["protocol"], "policies": pols,
                                              "worlds_spec": config["worlds_spec"], "worlds": config["worlds"],
                                              "trials": config["trials"]})))


def _differences(old: dict[str, Any], new: dict[str, Any]) -> str:
    out = []
    for k in new:
        if old.get(k) == new[k]:
            continue
        if isinstance(new[k], dict) and isinstance(old.get(k), dict):
            fields = [f"{f}: {old[k].get(f)!r} -> {new[k].get(f)!r}" for f in new[k] if old[k].get(f) != new[k][f]]
            out.append(f"{k} ({'; '.join(fields)})")
        elif k == "worlds":
            out.append(f"worlds ({len(old.get(k) or [])} -> {len(new[k])} worlds)")
        elif k == "policies":
            out.append(f"policies ({_policy_changes(old.get(k) or [], new[k])})")
        else:
            out.append(f"{k} ({old.get(k)!r} -> {new[k]!r})")
    return ", ".join(out)


def _policy_changes(old: list[dict[str, Any]], new: list[dict[str, Any]]) -> str:
    """What changed between two runs' policy lists: policies added or dropped, and for a policy in both, which
    of its fields (kind, parameters, file, its sha256 ...) differ."""
    before, after = {p["name"]: p for p in old}, {p["name"]: p for p in new}
    parts = [f"{n} added" for n in after if n not in before] + [f"{n} dropped" for n in before if n not in after]
    for n in after:
        if n in before and before[n] != after[n]:
            a, b = before[n], after[n]
            keys = (["kind"] if a.get("kind") != b.get("kind") else []) + sorted(
                f for f in set(a.get("data", {})) | set(b.get("data", {}))
                if a.get("data", {}).get(f) != b.get("data", {}).get(f))
            parts.append(f"{n}: {', '.join(keys) or 'its settings'} changed")
    return "; ".join(parts) or "their order"


class _Lock:
    """One writer per run folder: a second evaluate on the same --out would interleave rows."""

    def __init__(self, folder: Path):
        self.path = folder / ".lock"
        self.held = False

    def __enter__(self) -> _Lock:
        me = f"{socket.gethostname()} {os.getpid()}"
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    host, pid = self.path.read_text().split()
                except (OSError, ValueError):
                    host, pid = "", "0"
                if host == socket.gethostname() and not _alive(int(pid)):
                    self.path.unlink(missing_ok=True)  # stale: its process is gone
                    continue
                raise EvalError(f"{self.path.parent} is in use by another evaluation (host {host or '?'}, pid {pid}); "
                                f"wait for it, use another --out, or delete {self.path} if no run is active") from None
            with os.fdopen(fd, "w") as fh:
                fh.write(me)
            self.held = True
            return self
        raise EvalError(f"could not lock {self.path.parent}; delete {self.path} if no run is active")

    def __exit__(self, *exc: object) -> None:
        if self.held:
            self.path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)  # signal 0: existence check only
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _progress(total: int, initial: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="trial", disable=not enabled, dynamic_ncols=True,
                smoothing=0.05, file=sys.stderr)


def write_parquet(rows: Sequence[dict[str, Any]], path: Path) -> Path | None:
    """rows.parquet when pyarrow is importable (optional); CSV stays the source of truth."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    table = pa.table({c: [r[c] for r in rows] for c in COLUMNS})
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def evaluate_or_set_aside(out_dir: str | Path, *args: Any, **kwargs: Any) -> Path:
    """`evaluate(..., out_dir=out_dir)` for experiments that relearn their policies: resume when out_dir holds
    the same evaluation; when only its policies differ (e.g. a relearned policy file), move it to out_dir.old
    (out_dir.old.1, ... if taken; nothing is deleted) and evaluate anew, so rows of an outdated policy never mix
    with new ones. Any other difference (worlds, trials, protocol) is the caller's error and is raised."""
    out = Path(out_dir)
    try:
        return evaluate(*args, out_dir=out, **kwargs)
    except RunMismatchError as exc:
        if set(exc.differs) != {"policies"}:
            raise
        old = out.with_name(out.name + ".old")
        k = 0
        while old.exists():
            k += 1
            old = out.with_name(f"{out.name}.old.{k}")
        print(f"{exc}\nthe experiment's policies changed: moving {out} to {old} and evaluating again")
        os.replace(out, old)
        return evaluate(*args, out_dir=out, **kwargs)


def evaluate(policies: Sequence[PolicySpec], protocol: Protocol | str, worlds_spec: str | None = None,
             trials: int | None = None, workers: int | None = None, out_dir: str | Path | None = None,
             backend: Literal["local", "ray"] = "local", ray_address: str | None = None, resume: bool = True,
             barn_root: str | Path | None = None, progress: bool = True,
             on_row: Callable[[dict[str, Any]], None] | None = None) -> Path:
    """Run every (policy, world, trial) of `protocol` and return the run folder (see the module docstring).

    worlds_spec / trials override the protocol's; workers = processes for the local backend (default
    os.cpu_count(); 1 runs in this process) or the tasks in flight for Ray; out_dir defaults to
    runs/eval/<protocol>. resume=True skips the trials already in out_dir/rows.csv (the configuration must
    match); resume=False starts the folder over.
    """
    from appl.eval.stats import summarize
    from appl.world.registry import resolve_worlds

    proto = get_protocol(protocol) if isinstance(protocol, str) else protocol
    if not isinstance(proto, Protocol):
        raise EvalError(f"protocol must be a Protocol or a protocol name, got {type(protocol).__name__}")
    policies = list(policies)
    if not policies:
        raise EvalError("no policies to evaluate; give at least one (e.g. --policy default)")
    if not all(isinstance(p, PolicySpec) for p in policies):
        raise EvalError("policies must be PolicySpec objects (see appl.eval.parse_policy_arg)")
    names = [p.name for p in policies]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise EvalError(f"policy name(s) {dup} given twice; give each policy its own name (NAME=...)")
    if backend not in ("local", "ray"):
        raise EvalError(f"unknown backend {backend!r}; use 'local' or 'ray'")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise EvalError(f"workers must be an integer >= 1, got {workers!r}")
    if trials is not None and (isinstance(trials, bool) or not isinstance(trials, int) or trials < 1):
        raise EvalError(f"trials must be an integer >= 1, got {trials!r}")
    proto = dataclasses.replace(proto, worlds=_worlds_for(proto, worlds_spec), trials=trials or proto.trials)
    worlds = apply_start_goal(resolve_worlds(proto.worlds, barn_root=barn_root), proto)
    if not worlds:
        raise EvalError(f"world spec {proto.worlds!r} gives no worlds")
    for w in worlds:
        mode = w.meta.get("start_goal")
        if mode is not None and mode != proto.start_goal:
            raise EvalError(f"world {w.name} uses the {mode} start/goal but protocol {proto.name!r} uses "
                            f"{proto.start_goal}; drop the @ suffix of the world spec")
        if proto.success_y is not None and mode not in ("applr", "ros-jackal"):
            raise EvalError(f"protocol {proto.name!r} ends a trial at y >= {proto.success_y} (the APPLR finish line "
                            f"of BARN-style worlds), which does not fit world {w.name}; use barn:/gen: worlds or a "
                            "protocol with success_y=None (e.g. physical-course)")
    for spec in policies:  # fail here, not in a worker an hour later
        build_policy(spec)
    if backend == "ray":
        _require_ray()

    out = Path(out_dir) if out_dir is not None else Path("runs") / "eval" / proto.name
    out.mkdir(parents=True, exist_ok=True)
    world_names = tuple(w.name for w in worlds)
    config = {"format": FORMAT, "protocol": proto.to_dict(), "policies": [p.to_dict() for p in policies],
              "worlds_spec": proto.worlds, "worlds": list(world_names), "trials": proto.trials,
              "seed_rule": SEED_RULE, "barn_root": None if barn_root is None else str(Path(barn_root).resolve()),
              "record": run_record({"backend": backend, "ray_address": ray_address, "workers": workers},
                                   {"protocol_seed": proto.seed, "rule": SEED_RULE})}
    seeds = {(wi, t): trial_seed(proto.seed, n, t) for wi, n in enumerate(world_names) for t in range(proto.trials)}
    rows_path, cfg_path = out / "rows.csv", out / "config.json"

    with _Lock(out):
        done: set[tuple[str, int, int]] = set()
        if resume and rows_path.exists() and rows_path.stat().st_size > 0:
            if not cfg_path.exists():
                raise EvalError(f"{rows_path} exists without config.json, so it cannot be resumed safely; "
                                "use a new --out or --no-resume")
            try:
                old = json.loads(cfg_path.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise EvalError(f"{cfg_path} is unreadable ({exc}); use a new --out or --no-resume") from None
            try:
                old_id = _identity(old)
            except (KeyError, TypeError, AttributeError):
                raise EvalError(f"{cfg_path} is not an appl evaluation config; use a new --out or --no-resume"
                                ) from None
            new_id = _identity(config)
            if old_id != new_id:
                raise RunMismatchError(f"{out} holds a different evaluation ({_differences(old_id, new_id)}); "
                                       "use a new --out, or --no-resume to discard its rows",
                                       tuple(k for k in new_id if old_id.get(k) != new_id[k]))
            rf = read_rows(rows_path)
            if rf.partial_tail:  # a kill cut the last line: drop it so appended rows start on a fresh line
                os.truncate(rows_path, rf.complete_bytes)
            for row, line in zip(rf.rows, rf.lines):
                wi, t = row["world_index"], row["trial"]
                ok = (row["policy"] in names and 0 <= wi < len(world_names) and world_names[wi] == row["world"]
                      and 0 <= t < proto.trials and seeds[(wi, t)] == row["seed"])
                if not ok:
                    raise EvalError(f"{rows_path}, line {line}: the row does not belong to this configuration "
                                    "(policy, world, trial or seed differ); use a new --out or --no-resume")
                done.add((row["policy"], wi, t))
        else:
            write_json_atomic(cfg_path, config)
            write_text_atomic(rows_path, ",".join(columns_for(proto)) + "\n")
            for stale in ("summary.json", "rows.parquet", "report.md"):
                (out / stale).unlink(missing_ok=True)

        # world-major order: both policies of a pair finish close together, so partial runs stay comparable
        tasks: list[Task] = [(pi, wi, t, seeds[(wi, t)]) for wi in range(len(world_names))
                             for t in range(proto.trials) for pi, p in enumerate(policies)
                             if (p.name, wi, t) not in done]
        total = len(policies) * len(world_names) * proto.trials
        key = hashlib.sha256(json.dumps(_identity(config), sort_keys=True).encode()).hexdigest()[:16]
        ctx = EvalContext(key, proto.worlds, config["barn_root"], proto, tuple(policies), world_names)
        if tasks:
            n_workers = min(workers or os.cpu_count() or 1, len(tasks))
            if n_workers > 1 and not spawn_pool_possible():
                warnings.warn("the main program was read from stdin, where worker processes cannot start; "
                              "running in this process (save the script to a file to use all cores)", stacklevel=2)
                n_workers = 1
            if backend == "ray":
                stream = _run_ray(ctx, tasks, ray_address, workers)
            elif n_workers == 1:
                stream = _run_serial(ctx, tasks)
            else:
                stream = _run_pool(ctx, tasks, n_workers)
            writer = RowWriter(rows_path)
            bar = _progress(total, total - len(tasks), proto.name, progress)
            t0 = time.perf_counter()
            try:
                for row in stream:
                    writer.write(row)
                    if on_row is not None:
                        on_row(row)
                    bar.update(1)
                    bar.set_postfix_str(f"{row['policy']} {row['world']} {row['outcome']}", refresh=False)
            finally:
                bar.close()
                writer.close()
                if hasattr(stream, "close"):
                    stream.close()  # stops the pool / cancels Ray tasks on an error or Ctrl-C
            elapsed = time.perf_counter() - t0
        else:
            elapsed = 0.0

        rows = read_rows(rows_path).rows
        summary = {"run": {"protocol": proto.name, "worlds_spec": proto.worlds, "n_worlds": len(world_names),
                           "trials": proto.trials, "policies": names, "complete": len(rows) == total,
                           "rows": len(rows), "expected_rows": total, "ran_now": len(tasks),
                           "elapsed_s": round(elapsed, 3)},
                   **summarize(rows, names)}
        write_json_atomic(out / "summary.json", summary)
        write_parquet(rows, out / "rows.parquet")
    return out


def load_config(run_dir: str | Path) -> dict[str, Any]:
    path = Path(run_dir) / "config.json"
    try:
        cfg = json.loads(path.read_text())
    except FileNotFoundError:
        raise EvalError(f"{path} not found; {run_dir} is not an evaluation folder (run 'appl evaluate')") from None
    except json.JSONDecodeError as exc:
        raise EvalError(f"{path} is not valid JSON ({exc}); rerun the evaluation with --no-resume") from None
    for k in ("protocol", "policies", "worlds", "trials"):
        if k not in cfg:
            raise EvalError(f"{path} has no {k!r} entry; it was not written by appl evaluate")
    return cfg
