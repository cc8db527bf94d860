"""Pictures of a run: the world, the final global costmap, the last global plan, the trajectory with footprints,
and the parameter profile over time. Headless (Agg)."""

from __future__ import annotations

import io
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

from appl.meta import write_bytes_atomic  # noqa: E402
from appl.world.world import World  # noqa: E402


def _atomic_savefig(fig, path: str | Path, dpi: int) -> None:
    buf = io.BytesIO()
    # bbox_inches="tight": the saved picture grows to hold every label, so nothing is clipped at its edges
    fig.savefig(buf, dpi=dpi, format=Path(path).suffix.lstrip(".") or "png", bbox_inches="tight", pad_inches=0.1)
    plt.close(fig)
    write_bytes_atomic(path, buf.getvalue())


def draw_world(ax, world: World) -> None:
    for x, y, r in world.circles:
        ax.add_patch(Circle((x, y), r, color="0.15", lw=0))
    for x1, y1, x2, y2 in world.segments:
        ax.plot([x1, x2], [y1, y2], color="0.15", lw=1.5)
    ax.plot(world.start.x, world.start.y, "go", ms=6, label="start")
    ax.plot(world.goal[0], world.goal[1], "r*", ms=10, label="goal")


def draw_run(ax, world: World, log: dict, costmap=None, plan: np.ndarray | None = None,
             footprint: np.ndarray | None = None, every: float = 1.0) -> None:
    if costmap is not None:
        c = costmap.costs.astype(float)
        c[c == 0] = np.nan
        ext = (costmap.ox, costmap.ox + costmap.nx * costmap.res, costmap.oy, costmap.oy + costmap.ny * costmap.res)
        ax.imshow(c.T, origin="lower", extent=ext, cmap="YlOrRd", vmin=0, vmax=255, alpha=0.55, interpolation="nearest")
    draw_world(ax, world)
    x, y = log["x"], log["y"]
    speed = np.abs(log["v"])
    sc = ax.scatter(x, y, c=speed, s=4, cmap="viridis", vmin=0, vmax=max(2.0, float(speed.max()) if len(speed) else 2))
    plt.colorbar(sc, ax=ax, fraction=0.04, label="speed (m/s)")
    state = log.get("state")
    if state is not None and len(state):
        rec = state == 3
        if rec.any():
            ax.scatter(x[rec], y[rec], s=14, facecolors="none", edgecolors="m", label="recovery")
        back = log["v"] < -0.05
        if back.any():
            ax.scatter(x[back], y[back], s=10, marker="x", color="c", label="backing up")
        spin = (np.abs(log["v"]) < 0.05) & (np.abs(log["w"]) > 0.2) & ~rec
        if spin.any():
            ax.scatter(x[spin], y[spin], s=12, marker="o", facecolors="none", edgecolors="tab:orange",
                       linewidths=0.5, label="rotating in place")
    if footprint is not None and len(x):
        t = log["t"]
        marks = np.searchsorted(t, np.arange(0.0, t[-1] + 1e-9, every))
        for i in np.unique(np.minimum(marks, len(t) - 1)):
            c, s = np.cos(log["yaw"][i]), np.sin(log["yaw"][i])
            pts = np.c_[x[i] + c * footprint[:, 0] - s * footprint[:, 1],
                        y[i] + s * footprint[:, 0] + c * footprint[:, 1]]
            ax.add_patch(Polygon(pts, closed=True, fill=False, ec="tab:blue", lw=0.6, alpha=0.7))
    if plan is not None and len(plan):
        ax.plot(plan[:, 0], plan[:, 1], "--", color="tab:green", lw=1, label="last global plan")
    b = world.bounds
    ax.set_xlim(b[0] - 0.5, b[2] + 0.5)
    ax.set_ylim(b[1] - 0.5, b[3] + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(loc="upper right", fontsize=6)


def run_title(world: World, result, policy: str | None = None) -> str:
    """The picture's title: the world, the policy and the outcome."""
    who = f"{world.name}, policy {policy}" if policy else world.name
    return (f"{who}, seed {result.seed}\n{result.outcome} in {result.time:.1f} s, "
            f"{result.n_recoveries} recoveries")


def wrap_title(title: str, width: int) -> str:
    """`title` broken into lines of at most `width` characters, so that it fits over its axes."""
    return "\n".join(textwrap.fill(line, width) for line in title.splitlines())


def render_run(path: str | Path, world: World, result, costmap=None, plan=None, footprint=None,
               param_names: tuple[str, ...] | None = None, title: str | None = None, dpi: int = 130,
               policy: str | None = None) -> Path:
    """PNG of a run: the map and trajectory, plus the parameter profile when the parameters changed.

    :param title: the title (default: the world, `policy` and the outcome, see run_title)
    :param policy: the policy's name for the default title
    """
    log = result.log
    theta = log.get("theta")
    with_profile = (theta is not None and len(theta) > 1 and param_names is not None
                    and bool(np.any(theta != theta[0])))  # a fixed parameter set has no profile to show
    b = world.bounds
    aspect = (b[3] - b[1] + 1) / (b[2] - b[0] + 1)
    h = min(12.0, max(5.0, 4.0 * aspect))
    # constrained layout keeps the tick labels, the axis labels, the title and the colour bar inside the figure
    fig = plt.figure(figsize=(5 + (5 if with_profile else 0), h), layout="constrained")
    ax = fig.add_subplot(1, 2 if with_profile else 1, 1)
    draw_run(ax, world, log, costmap, plan, footprint)
    ax.set_title(wrap_title(title or run_title(world, result, policy), 55), fontsize=8)
    if with_profile:
        plot_param_profile(fig, log, param_names, position=(1, 2, 2))
    _atomic_savefig(fig, path, dpi)
    return Path(path)


def plot_param_profile(fig, log: dict, names: tuple[str, ...], position=(1, 1, 1)):
    """Each parameter over time, as a step plot (one small panel per parameter)."""
    theta, tt = log["theta"], log["theta_t"]
    n = theta.shape[1]
    gs = fig.add_subplot(*position)
    gs.axis("off")
    sub = gs.get_subplotspec().subgridspec(n, 1, hspace=0.15)
    for i in range(n):
        a = fig.add_subplot(sub[i])
        a.step(tt, theta[:, i], where="post", lw=1)
        a.set_ylabel(names[i], fontsize=6, rotation=0, ha="right")
        a.tick_params(labelsize=6)
        if i < n - 1:
            a.set_xticklabels([])
    a.set_xlabel("time (s)", fontsize=7)


def render_profile(path: str | Path, result, names: tuple[str, ...], dpi: int = 130) -> Path:
    fig = plt.figure(figsize=(6, 1.0 * len(names) + 1))
    plot_param_profile(fig, result.log, names)
    _atomic_savefig(fig, path, dpi)
    return Path(path)
