"""The Gymnasium meta-environment: API conformance, reward terms, safety of any action."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

import appl.envs  # noqa: F401  (registers the id)
from appl.envs.meta_env import MetaEnvConfig, MetaNavEnv
from appl.episode.runner import EpisodeConfig
from appl.nav.params import APPL_SPACE
from appl.world.courses import make_course


@pytest.fixture(scope="module")
def env():
    cfg = MetaEnvConfig(period=1.0, episode=EpisodeConfig(time_limit=8.0))
    return MetaNavEnv(cfg, worlds=[make_course(["open"], seed=0)])


def test_passes_gymnasium_env_checker(env):
    check_env(env, skip_render_check=True)


def test_registered_id_makes_the_env():
    cfg = MetaEnvConfig(worlds="gen:seed=0", period=1.0, episode=EpisodeConfig(time_limit=4.0))
    e = gym.make("appl/MetaNav-v0", config=cfg)
    obs, info = e.reset(seed=0)
    assert obs.shape == (720 + 1 + 8,) and info["world"] == "gen:0"
    e.close()


def test_reward_terms_on_a_straight_run(env):
    obs, _ = env.reset(seed=3)
    sim = env.sim
    p0 = sim.pose()[:2].copy()
    goal = np.array(sim.world.goal)
    obs, r, term, trunc, info = env.step(APPL_SPACE.normalize(APPL_SPACE.default))
    p1 = sim.pose()[:2]
    expect_p = float((p1 - p0) @ (goal - p0) / np.linalg.norm(goal - p0))
    assert info["r_p"] == pytest.approx(expect_p) and 0.2 < info["r_p"] < 0.6  # ~0.5 m/s for 1 s
    assert info["r_f"] == -1.0
    d = float(np.min(sim.sense()))
    assert info["r_c"] == pytest.approx(-1.0 / d)
    assert r == pytest.approx(info["r_f"] + info["r_p"] + 0.1 * info["r_c"])
    assert obs[:720].max() <= 1.0 and obs[:720].min() >= 0.0


def test_episode_ends_with_success_and_terminal_reward(env):
    env.reset(seed=1)
    fast = APPL_SPACE.normalize(APPL_SPACE.validate({"max_vel_x": 1.5}, "raise"))
    for _ in range(20):
        obs, r, term, trunc, info = env.step(fast)
        if term or trunc:
            break
    assert term and info["outcome"] == "success" and info["r_f"] == 0.0


@settings(max_examples=25, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-5, 5)), min_size=8,
                max_size=8))
def test_any_action_gives_parameters_inside_theta(action):
    cfg = MetaEnvConfig(period=0.1, episode=EpisodeConfig(time_limit=1.0))
    e = MetaNavEnv(cfg, worlds=[make_course(["open"], seed=0)])
    e.reset(seed=0)
    _, r, _, _, info = e.step(np.array(action, dtype=np.float64))
    th = info["theta"]
    assert np.all(th >= APPL_SPACE.low) and np.all(th <= APPL_SPACE.high) and math.isfinite(r)
