"""Pictures a new user reads: nothing clipped, axes in metres, titles that name the world, policy and outcome;
per-world bars that name their worlds and a significance level that gives alpha."""

from __future__ import annotations

import numpy as np
from matplotlib.image import imread

import appl.episode.render as render
from appl.episode.runner import EpisodeConfig, run_episode
from appl.eval.report import plot_differences
from appl.nav.params import APPL_SPACE
from appl.policies.base import FixedPolicy
from appl.world.registry import resolve_worlds


def _capture(monkeypatch) -> list:
    figs = []
    save = render._atomic_savefig

    def keep(fig, path, dpi):
        fig.canvas.draw()
        figs.append({"titles": [a.get_title() for a in fig.axes], "xlabels": [a.get_xlabel() for a in fig.axes],
                     "ylabels": [a.get_ylabel() for a in fig.axes],
                     "xticks": [[t.get_text() for t in a.get_xticklabels()] for a in fig.axes]})
        save(fig, path, dpi)

    monkeypatch.setattr(render, "_atomic_savefig", keep)
    return figs


def test_the_run_picture_is_not_clipped_and_says_what_ran(tmp_path, monkeypatch):
    figs = _capture(monkeypatch)
    world = resolve_worlds("gen:seed=3")[0]
    res = run_episode(world, FixedPolicy(APPL_SPACE.default, APPL_SPACE), seed=0, config=EpisodeConfig(time_limit=3))
    png = render.render_run(tmp_path / "r.png", world, res, res.stack.global_, res.stack.plan, res.stack.padded,
                            APPL_SPACE.names, policy="default")
    img = imread(png)[..., :3]
    border = np.concatenate([img[:3].reshape(-1, 3), img[-3:].reshape(-1, 3), img[:, :3].reshape(-1, 3),
                             img[:, -3:].reshape(-1, 3)])
    assert border.min() > 0.95  # white all round: no tick label, axis label or title cut at an edge
    title = figs[0]["titles"][0]
    assert "gen:3" in title and "policy default" in title and res.outcome in title
    assert figs[0]["xlabels"][0] == "x (m)" and figs[0]["ylabels"][0] == "y (m)"


def test_per_world_bars_name_their_worlds_and_alpha(tmp_path, monkeypatch):
    figs = _capture(monkeypatch)
    worlds = [{"world_index": i, "world": f"barn:{i}", "diff": d, "sig": s, "p": 0.5}
              for i, (d, s) in enumerate([(1.0, "worse"), (-2.0, "better"), (0.1, "n.s.")])]
    plot_differences({"fast": {"test": "welch", "worlds": worlds}}, "default", tmp_path / "d.png", alpha=0.01)
    assert figs[0]["xticks"][0] == ["barn:1", "barn:2", "barn:0"]  # sorted by difference, each bar named
    assert "p < 0.01" in figs[0]["titles"][0] and "alpha" not in figs[0]["titles"][0]
