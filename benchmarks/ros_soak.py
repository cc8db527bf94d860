"""Soak of `appl ros run` against `appl ros sim --loop` on a loopback ROS master: memory over time and the
scan -> parameter-update latency.

Run with the interpreter that has rospy (docs/ros.md):
    .venv-ros/bin/python benchmarks/ros_soak.py                 # 10 minutes
    .venv-ros/bin/python benchmarks/ros_soak.py --quick         # 1 minute
Prints the node's resident memory every sample, then its growth after warm-up (first sample after 60 s, or
after 10% of the run in --quick) to the end, the latency (median, p95, max) from a scan's header stamp to the
moment TrajectoryPlannerROS's dynamic_reconfigure server received the decision, the node's policy step and
round trip, and the episodes driven. Writes runs/ros_soak/result.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from appl.meta import run_record, write_json_atomic  # noqa: E402
from appl.ros.launch import (  # noqa: E402
    appl_cmd,
    free_port,
    read_stream,
    spawn,
    start_master,
    stop,
    update_latencies,
)


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--quick", action="store_true", help="1 minute")
    ap.add_argument("--period", type=float, default=1.0)
    ap.add_argument("--policy", default=str(ROOT / "src" / "appl" / "data" / "applr.pt"))
    ap.add_argument("--world", default="gen:seed=3")
    ap.add_argument("--sample", type=float, default=10.0, help="seconds between memory samples")
    ap.add_argument("--out", default=str(ROOT / "runs" / "ros_soak"))
    args = ap.parse_args()
    minutes = 1.0 if args.quick else args.minutes
    try:
        import rospy  # noqa: F401
    except ImportError:
        print(f"this Python ({sys.executable}) has no rospy; run with .venv-ros/bin/python (docs/ros.md)",
              file=sys.stderr)
        return 2
    tmp = Path(tempfile.mkdtemp(prefix="appl_soak_"))
    port = free_port()
    master = start_master(port, tmp / "home")
    env = __import__("appl.ros.launch", fromlist=["ros_env"]).ros_env(port, tmp / "home")
    result, stream = tmp / "sim.json", tmp / "params.csv"
    sim = spawn(appl_cmd("ros", "sim", args.world, "--loop", "--wait-for-params", "--result", str(result)), env,
                tmp / "sim.log")
    node = spawn(appl_cmd("ros", "run", "--policy", args.policy, "--period", str(args.period), "--log", str(stream),
                          "--server-timeout", "300"), env, tmp / "node.log")
    samples: list[tuple[float, float, float]] = []
    t0 = time.time()
    try:
        while time.time() - t0 < 60.0 * minutes:
            time.sleep(args.sample)
            if node.poll() is not None or sim.poll() is not None:
                raise SystemExit(f"a process ended early; logs in {tmp}")
            s = (time.time() - t0, rss_mb(node.pid), rss_mb(sim.pid))
            samples.append(s)
            load = os.getloadavg()[0]
            print(f"t = {s[0]:6.0f} s  node RSS {s[1]:7.1f} MB  sim RSS {s[2]:7.1f} MB  (load {load:.1f})", flush=True)
    finally:
        stop(node)
        stop(sim, 30)
        stop(master)
    rep = json.loads(result.read_text())
    rows = read_stream(stream)
    t = np.array([s[0] for s in samples])
    node_mb = np.array([s[1] for s in samples])
    warm = int(np.searchsorted(t, min(60.0, 0.1 * 60.0 * minutes)))
    a, b = node_mb[warm], node_mb[-1]
    slope = np.polyfit(t[warm:], node_mb[warm:], 1)[0] * 60.0 if len(t) - warm >= 3 else float("nan")
    lat = update_latencies(rep, rows)
    pol = np.array([r["policy_ms"] for r in rows if r["source"] == "policy"])
    rt = np.array([r["latency_ms"] for r in rows if r["source"] == "policy"])
    outcomes = [e["outcome"] for e in rep["episodes"]]
    summary = {
        "minutes": minutes, "period": args.period, "policy": args.policy, "world": args.world,
        "node_rss_mb": {"after_warmup": a, "end": b, "max": float(node_mb.max()), "growth": b - a,
                        "slope_mb_per_min": slope, "samples": samples},
        "latency_ms_scan_to_server": {"median": float(np.median(lat)), "p95": float(np.percentile(lat, 95)),
                                      "max": float(lat.max()), "n": len(lat)},
        "policy_step_ms_median": float(np.median(pol)), "node_round_trip_ms_median": float(np.median(rt)),
        "pushes": len(rows), "fallbacks": sum(r["source"] == "fallback" for r in rows),
        "episodes": len(outcomes), "successes": outcomes.count("success"),
        "load_average_1min_end": os.getloadavg()[0],
        **run_record(vars(args), {}),
    }
    write_json_atomic(Path(args.out) / "result.json", summary)
    print(f"\nsoak {minutes:g} min, period {args.period:g} s, {len(rows)} pushes ({summary['fallbacks']} fallbacks), "
          f"{len(outcomes)} episodes ({outcomes.count('success')} successes)")
    print(f"node RSS: {a:.1f} MB after warm-up -> {b:.1f} MB at the end (max {node_mb.max():.1f}; "
          f"slope {slope:+.2f} MB/min)")
    print(f"scan -> parameter update at TrajectoryPlannerROS: median {np.median(lat):.1f} ms, p95 "
          f"{np.percentile(lat, 95):.1f} ms, max {lat.max():.1f} ms (n = {len(lat)}); policy step median "
          f"{np.median(pol):.2f} ms; node round trip median {np.median(rt):.1f} ms")
    print(f"result: {Path(args.out) / 'result.json'}; logs: {tmp}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
