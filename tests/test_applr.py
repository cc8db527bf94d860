"""APPLR: the neural policy file, safety of its outputs, and training that resumes where it stopped."""

import json

import numpy as np
import pytest
import torch

from appl.nav.params import APPL_SPACE, ROS_JACKAL_SPACE, ParamError
from appl.policies.base import MetaObservation
from appl.policies.neural import NeuralPolicy, mlp


def _obs(theta=None):
    return MetaObservation(0.0, np.full(720, np.inf), np.linspace(-2.35, 2.35, 720), np.zeros(3), np.zeros(2),
                           np.array([5.0, 0.0]), 0.1, APPL_SPACE.default if theta is None else theta)


def test_policy_file_round_trip_and_space_check(tmp_path):
    torch.manual_seed(0)
    pol = NeuralPolicy(mlp(729, (16, 16), 8), APPL_SPACE, arch=(16, 16), meta={"steps": 3})
    path = pol.save(tmp_path / "p.pt")
    back = NeuralPolicy.load(path, APPL_SPACE)
    assert np.array_equal(pol(_obs()), back(_obs())) and back.meta["steps"] == 3
    with pytest.raises(ParamError, match="made for parameter space"):
        NeuralPolicy.load(path, ROS_JACKAL_SPACE)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a policy")
    with pytest.raises(ParamError, match="not a readable appl policy"):
        NeuralPolicy.load(bad)
    with pytest.raises(ParamError, match="not found"):
        NeuralPolicy.load(tmp_path / "missing.pt")


def test_whatever_the_network_outputs_parameters_stay_in_theta():
    net = mlp(729, (8,), 8)
    with torch.no_grad():
        net[0].weight.fill_(float("nan"))
    pol = NeuralPolicy(net, APPL_SPACE, arch=(8,))
    th = pol(_obs())
    assert np.all(th >= APPL_SPACE.low) and np.all(th <= APPL_SPACE.high)


def _env(time_limit: float):
    from appl.envs.meta_env import MetaEnvConfig
    from appl.episode.runner import EpisodeConfig

    return MetaEnvConfig(worlds="gen:seed=0", period=0.5, progress_axis="y", collision_penalty=35.0,
                         episode=EpisodeConfig(time_limit=time_limit))


def test_training_resumes_step_counter_buffer_and_noise(tmp_path):
    from appl.learners.applr import APPLRConfig, train_applr

    cfg = APPLRConfig(env=_env(4.0), total_steps=24, n_envs=1,
                      learning_starts=8, checkpoint_every=12, batch_size=8, buffer_size=1000, net_arch=(16, 16))
    train_applr(cfg, tmp_path, resume=False, progress=False)
    state = json.loads((tmp_path / "state.json").read_text())
    assert state["num_timesteps"] == 24
    cfg.total_steps = 40
    train_applr(cfg, tmp_path, resume=True, progress=False)
    state2 = json.loads((tmp_path / "state.json").read_text())
    assert state2["num_timesteps"] == 40 and state2["sigma"] == pytest.approx(cfg.sigma(40))
    assert state2["wall_seconds"] > state["wall_seconds"]
    from stable_baselines3 import TD3

    with pytest.warns(UserWarning, match="n_steps"):
        model = TD3.load(tmp_path / "checkpoint.zip", device="cpu")
    model.load_replay_buffer(tmp_path / "replay_buffer.pkl")
    assert model.num_timesteps == 40 and model.replay_buffer.size() == 40
    assert model.replay_buffer.n_steps == 4  # n-step returns survive the checkpoint
    pol = NeuralPolicy.load(tmp_path / "policy.pt", APPL_SPACE)
    assert pol.meta["steps"] == 40
    cfg.env.period = 1.0
    with pytest.raises(ValueError, match="other settings"):
        train_applr(cfg, tmp_path, resume=True, progress=False)


def test_a_neural_policy_runs_through_the_evaluation_harness(tmp_path):
    from appl.eval.protocols import get_protocol
    from appl.eval.runner import evaluate, read_rows
    from appl.policies.registry import fixed_spec, parse_policy_arg

    torch.manual_seed(1)
    path = NeuralPolicy(mlp(729, (16,), 8), APPL_SPACE, arch=(16,)).save(tmp_path / "p.pt")
    spec = parse_policy_arg(f"learned=neural:{path}")
    run = evaluate([fixed_spec("default"), spec], get_protocol("barn-challenge"), worlds_spec="gen:seed=0", trials=1,
                   workers=1, out_dir=tmp_path / "run", progress=False)
    rows = read_rows(run / "rows.csv").rows
    assert sorted(r["policy"] for r in rows) == ["default", "learned"]
    from appl.cli import main

    assert main(["run", "gen:seed=1", "--policy", f"learned=neural:{path}", "--time-limit", "5", "--out",
                 str(tmp_path / "one")]) == 0
    assert (tmp_path / "one" / "gen_1_seed0.png").exists()


@pytest.mark.xdist_group("ray")  # one local Ray cluster at a time
def test_distributed_rollouts_on_a_local_ray_cluster(tmp_path):
    ray = pytest.importorskip("ray")
    from appl.learners.applr import APPLRConfig, train_applr

    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    try:
        cfg = APPLRConfig(env=_env(3.0), total_steps=16, n_envs=2,
                          learning_starts=8, checkpoint_every=100, batch_size=8, buffer_size=1000, net_arch=(16, 16))
        path = train_applr(cfg, tmp_path, resume=False, progress=False, use_ray=True)
        state = json.loads((tmp_path / "state.json").read_text())
        assert state["num_timesteps"] == 16 and NeuralPolicy.load(path).meta["steps"] == 16
    finally:
        ray.shutdown()
