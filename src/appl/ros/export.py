"""`appl export FILE --onnx`: a neural parameter policy for robots without this package's Python stack.

The ONNX graph holds the whole of pi(s_t) -> theta_t as the node runs it, pre- and post-processing included:
inputs `scan` (N, beams: metres, NaN/inf = no return), `local_goal_angle` (N, 1: rad, robot frame) and
`prev_theta` (N, dim: the parameters in force); output `theta` (N, dim: clipped into Theta, sample counts
rounded). Encoding (appl.policies.observation.encode_observation): scan capped at scan_cap and divided by it,
the angle / pi, theta_{t-1} normalised to [-1, 1] and clipped; decoding (ParamSpace.denormalize): clip to
[-1, 1], map into [low, high], round the integer parameters. A JSON spec next to it says what the inputs are
(the laser's beam angles, how the local goal is found along the global plan), Theta (names, bounds, ROS names,
the server each goes to, min_vel_theta = -max_vel_theta) and the source file's sha256. Before anything is
written the graph is run with onnxruntime on meta-observations recorded along a simulated run and compared with
the original policy; a mismatch is an error.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import torch
from torch import nn

from appl.meta import run_record, write_bytes_atomic, write_json_atomic
from appl.nav.params import ROS_NAMESPACES
from appl.ros.bridge import RosError


class _Deployed(nn.Module):
    """encode -> MLP -> decode, as one graph."""

    def __init__(self, policy):
        super().__init__()
        sp = policy.space
        self.net = policy.net
        self.cap = float(policy.scan_cap)
        f32 = dict(dtype=torch.float32)
        self.register_buffer("low", torch.tensor(sp.low, **f32))
        self.register_buffer("high", torch.tensor(sp.high, **f32))
        self.register_buffer("span", torch.tensor(np.where(sp.high > sp.low, sp.high - sp.low, 1.0), **f32))
        self.register_buffer("integer", torch.tensor([p.integer for p in sp.params], dtype=torch.bool))

    def forward(self, scan, local_goal_angle, prev_theta):
        s = torch.where(torch.isnan(scan), torch.full_like(scan, self.cap), scan)
        s = torch.clamp(torch.clamp(s, max=self.cap) / self.cap, 0.0, 1.0)
        th = torch.clamp(2.0 * (prev_theta - self.low) / self.span - 1.0, -1.0, 1.0)
        a = self.net(torch.cat([s, local_goal_angle / math.pi, th], dim=1))
        a = torch.clamp(a, -1.0, 1.0)
        theta = torch.clamp(self.low + (a + 1.0) * 0.5 * (self.high - self.low), self.low, self.high)
        return torch.where(self.integer, torch.round(theta), theta)


def recorded_observations(policy, world_spec: str = "gen:seed=0", n: int = 200, seed: int = 0) -> list:
    """Meta-observations along a simulated run of `policy` (every 0.5 s), each also with a random theta_{t-1}."""
    from appl.episode.runner import EpisodeConfig, run_episode
    from appl.world.registry import resolve_worlds

    seen = []

    class Recorder:
        space = policy.space

        def reset(self):
            policy.reset()

        def __call__(self, obs):
            seen.append(obs)
            return policy(obs)

    world = resolve_worlds(world_spec)[0]
    for k in range(5):  # more runs (other seeds) until enough decisions are recorded
        run_episode(world, Recorder(), seed=seed + k, config=EpisodeConfig(time_limit=n / 4, policy_period=0.5,
                                                                            start_jitter_xy=0.2 * (k > 0)))
        if 2 * len(seen) >= n:
            break
    rng = np.random.default_rng(seed)
    out = []
    for obs in seen[: max(1, n // 2)]:
        out.append(obs)
        alt = type(obs)(**{**vars(obs), "prev_theta": rng.uniform(policy.space.low, policy.space.high)})
        out.append(alt)
    return out[:n]


def export_onnx(policy_path: str | Path, out: str | Path | None = None, world: str = "gen:seed=0",
                n_check: int = 200, atol: float = 1e-4) -> dict:
    """Export the neural policy of `policy_path` to ONNX + a JSON spec, after checking they agree on recorded
    observations. atol: largest difference allowed, as a fraction of each parameter's range."""
    try:
        import onnx  # noqa: F401
        import onnxruntime as ort
    except ImportError:
        raise RosError("ONNX export needs onnx and onnxruntime: pip install 'appl[ros]'") from None
    from appl.policies.files import load_policy, read_blob
    from appl.policies.observation import encode_observation
    from appl.policies.registry import file_digest

    kind = read_blob(policy_path).get("kind")
    if kind != "neural":
        raise RosError(f"{policy_path}: ONNX export covers neural policies (APPLR); this file holds a {kind!r} policy "
                       "(parameter libraries are not exported; a fixed set is `appl params export`)")
    policy = load_policy(policy_path)
    space = policy.space
    out = Path(out) if out else Path(policy_path).with_suffix(".onnx")
    model = _Deployed(policy).eval()
    dim, beams = space.dim, policy.beams
    dummy = (torch.zeros(1, beams), torch.zeros(1, 1), torch.as_tensor(space.default[None], dtype=torch.float32))
    buf = io.BytesIO()
    torch.onnx.export(model, dummy, buf, input_names=["scan", "local_goal_angle", "prev_theta"],
                      output_names=["theta"], dynamic_axes={k: {0: "batch"} for k in
                                                            ("scan", "local_goal_angle", "prev_theta", "theta")},
                      opset_version=17, dynamo=False)
    data = buf.getvalue()
    # the check: the graph against the original policy on recorded meta-observations
    obs = recorded_observations(policy, world, n_check)
    sess = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    scan = np.stack([o.scan for o in obs]).astype(np.float32)
    ang = np.array([[o.local_goal_angle] for o in obs], dtype=np.float32)
    prev = np.stack([o.prev_theta for o in obs]).astype(np.float32)
    got = sess.run(["theta"], {"scan": scan, "local_goal_angle": ang, "prev_theta": prev})[0].astype(np.float64)
    want = np.stack([policy(o) for o in obs])
    span = np.where(space.high > space.low, space.high - space.low, 1.0)
    diff = np.abs(got - want) / span
    ints = np.array([p.integer for p in space.params])
    # a sample count may round the other way when the float value sits on .5 to within float32 precision
    raw = np.stack([space.low + (np.clip(policy.act_normalized(encode_observation(o, space, policy.scan_cap)), -1, 1)
                                 + 1) * 0.5 * (space.high - space.low) for o in obs])
    tie = ints[None, :] & (np.abs(raw - np.floor(raw) - 0.5) < 1e-4)
    bad = (diff > atol) & ~tie
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise RosError(f"ONNX export of {policy_path} does not match the policy: {space.names[j]} = {got[i, j]:g} "
                       f"against {want[i, j]:g} on recorded observation {i}; not written")
    max_diff = float(np.where(tie, 0.0, diff).max())
    write_bytes_atomic(out, data)
    spec = {
        "format": "appl-onnx-policy", "version": 1, "onnx": out.name,
        "inputs": {
            "scan": {"shape": ["N", beams], "units": "m", "no_return": "NaN or +inf",
                     "beam_angles": {"min": policy_laser().angle_min, "max": policy_laser().angle_max,
                                     "count": beams}},
            "local_goal_angle": {"shape": ["N", 1], "units": "rad", "definition":
                                 f"angle in the robot frame of the point {policy.local_goal_lookahead:g} m along the "
                                 "global plan from its point closest to the robot (the goal when there is no plan)"},
            "prev_theta": {"shape": ["N", dim], "definition": "the parameters in force (theta_{t-1})"},
        },
        "output": {"theta": {"shape": ["N", dim], "definition": "the parameters to set, clipped into Theta, sample "
                                                                "counts rounded"}},
        "encoding": {"scan_cap": policy.scan_cap, "scan": "min(nan->cap, cap) / cap, clipped to [0, 1]",
                     "local_goal_angle": "/ pi", "prev_theta": "2 (x - low) / (high - low) - 1, clipped to [-1, 1]"},
        "space": {"name": space.name, "params": [
            {"name": p.name, "ros_name": p.ros_name or p.name, "low": p.low, "high": p.high, "integer": p.integer,
             "default": p.default, "servers": [f"/move_base/{ns}" for ns in ROS_NAMESPACES[p.component]]}
            for p in space.params]},
        "ros": "dynamic_reconfigure: set each parameter on its servers; max_vel_theta also sets "
               "min_vel_theta = -max_vel_theta",
        "source": {"file": str(policy_path), "sha256": file_digest(policy_path), "meta": policy.meta},
        "check": {"observations": len(obs), "world": world, "max_abs_diff_fraction_of_range": max_diff,
                  "tolerance": atol, "rounding_ties": int(tie.sum())},
        **run_record({"world": world, "n_check": n_check, "atol": atol}, {"seed": 0}),
    }
    spec_path = write_json_atomic(out.with_suffix(".json"), spec)
    return {"onnx": out, "spec": spec_path, "n": len(obs), "max_diff": max_diff, "ties": int(tie.sum())}


def policy_laser():
    from appl.robot.laser import LaserConfig

    return LaserConfig()
