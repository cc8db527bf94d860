"""APPLE: the feedback data format (version 2), crediting, the simulated evaluator, the discrete and continuous
learners, the policy file and the offline command's function."""

import hashlib
import io
import json

import numpy as np
import pytest
import torch

from appl.datasets.feedback import CreditWindow, credit, feedback_table
from appl.datasets.interaction import ARRAYS, DatasetError, InteractionDataset, Segment, SegmentRecorder
from appl.learners.apple import APPLEConfig, learn, learn_apple_from_dataset, load_library
from appl.learners.base import DATA_KINDS, LEARNERS, LearnerError, get_learner
from appl.nav.params import APPL_SPACE, APPLD_BC_SPACE
from appl.policies.feedback import NAMED_SETS, Actor, FeedbackPolicy, apple_features, feedback_net, path_bearing
from appl.policies.files import load_policy
from appl.policies.registry import build_policy, parse_policy_arg

torch.set_num_threads(1)  # small networks; threads only contend on a shared machine
LIB = np.array([APPL_SPACE.validate(v, "clip") for v in NAMED_SETS.values()])
NAMES = list(NAMED_SETS)


def synthetic(n: int = 60, good_arm: int = 2, ftype: str = "discrete", seed: int = 0, open_left: bool = False,
              continuous_theta: bool = False) -> Segment:
    """Decision steps 1 s apart; a signal 1 s after every step: good iff the arm taken is `good_arm` (discrete)
    or a score = the normalised max_vel_x (continuous)."""
    rng = np.random.default_rng(seed)
    rec = SegmentRecorder("feedback", {"feedback_type": ftype, "space": list(APPL_SPACE.names),
                                       "policy_period": 1.0, "library": LIB.tolist()})
    for i in range(n):
        arm = int(rng.integers(len(LIB)))
        theta = APPL_SPACE.denormalize(rng.uniform(-1, 1, 8)) if continuous_theta else LIB[arm]
        scan = rng.uniform(0.5, 8.0, 720).astype(np.float32)
        rec.add(float(i), scan, (i * 0.5, 0.0, 0.0), (0.5, 0.0), (0.5, 0.0), (30.0, 0.0),
                np.array([[i * 0.5, 0.0], [i * 0.5 + 2, 0.0]]), theta=theta, arm=-1 if continuous_theta else arm)
        if continuous_theta:
            rec.signal(i + 1.0, float((APPL_SPACE.normalize(theta)[0] + 1) / 2))
        else:
            rec.signal(i + 1.0, float(arm == good_arm) if ftype == "discrete" else 0.9 * (arm == good_arm) + 0.05)
    return rec.segment()


# ------------------------------------------------------------------------------------------------ data format
def test_feedback_segment_round_trip_and_version(tmp_path):
    seg = synthetic(10)
    ds = InteractionDataset(tmp_path / "f.appldata", laser={"beams": 720}, create=True)
    ds.append(seg)
    assert json.loads((tmp_path / "f.appldata" / "dataset.json").read_text())["version"] == 2
    back = InteractionDataset(tmp_path / "f.appldata").segment(0)
    assert np.array_equal(back.theta, seg.theta) and np.array_equal(back.arm, seg.arm)
    assert np.array_equal(back.feedback_t, seg.feedback_t) and np.allclose(back.feedback_value, seg.feedback_value)
    assert set(np.unique(back.feedback)) <= {-1, 1}  # the coarse per-step view of the signals


def test_version_1_dataset_still_loads(tmp_path):
    root = tmp_path / "old.appldata"
    root.mkdir()
    seg = synthetic(5)
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: getattr(seg, k) for k in ARRAYS})  # what version 1 wrote
    data = buf.getvalue()
    (root / "seg_00000.npz").write_bytes(data)
    idx = {"format": "appl-interaction", "version": 1, "laser": {}, "segments": [
        {"file": "seg_00000.npz", "kind": "demonstration", "n": 5, "sha256": hashlib.sha256(data).hexdigest(),
         "meta": {}}]}
    (root / "dataset.json").write_text(json.dumps(idx))
    old = InteractionDataset(root).segment(0)
    assert old.theta.shape == (5, 0) and np.all(old.arm == -1) and len(old.feedback_t) == 0


@pytest.mark.parametrize("change, message", [
    (lambda s: setattr(s, "feedback_value", np.array([1.5] * len(s.feedback_t), dtype=np.float32)), "outside"),
    (lambda s: setattr(s, "feedback_value", np.full(len(s.feedback_t), 0.5, dtype=np.float32)), "discrete"),
    (lambda s: s.meta.pop("feedback_type"), "feedback_type"),
    (lambda s: setattr(s, "theta", np.zeros((len(s), 0))), "theta"),
    (lambda s: setattr(s, "arm", np.full(len(s), 9, dtype=np.int16)), "outside the library"),
    (lambda s: setattr(s, "feedback_t", s.feedback_t[::-1].copy()), "decrease"),
])
def test_bad_feedback_segments_are_refused(change, message):
    seg = synthetic(6)
    change(seg)
    with pytest.raises(DatasetError, match=message):
        seg.validate()


def test_credit_window_weights():
    seg = synthetic(10)
    seg.feedback_t, seg.feedback_value = np.array([5.0, 20.0]), np.array([1.0, 0.0], dtype=np.float32)
    rows, e, w = credit(seg, CreditWindow(3.5, 0.5))
    # t = 5 credits the steps in force during [1.5, 4.5]: 1 (half), 2, 3, 4 (half); t = 20 is after the run
    # (the last step is in force until 10): nothing
    assert list(rows) == [1, 2, 3, 4] and np.allclose(w, [0.5 / 3, 1 / 3, 1 / 3, 0.5 / 3]) and np.all(e == 1.0)
    rows, _, w = credit(seg, CreditWindow(1.0, 0.0))
    assert list(rows) == [4] and np.allclose(w, [1.0])


def test_feedback_table_refuses_no_feedback_and_mixed_types():
    seg = synthetic(4)
    seg.feedback_t, seg.feedback_value = np.zeros(0), np.zeros(0, dtype=np.float32)
    with pytest.raises(DatasetError, match="no feedback signal"):
        feedback_table([seg])
    with pytest.raises(DatasetError, match="mix"):
        feedback_table([synthetic(4), synthetic(4, ftype="continuous")])


# ------------------------------------------------------------------------------------------------ features
def test_features_are_the_authors_input():
    from appl.policies.observation import meta_observation
    from appl.robot.laser import LaserConfig

    scan = np.full(720, np.inf)
    scan[:10] = 1.0
    obs = meta_observation(0.0, scan, LaserConfig().angles, (0, 0, 0), (0, 0), (10, 0),
                           np.array([[0, 0], [0.1, 0.1], [1, 1], [5, 5]]), APPL_SPACE.default)
    x = apple_features(obs)
    assert x.shape == (721,) and np.isclose(x[0], 1 / 5 - 0.5) and np.isclose(x[100], 0.5)
    assert np.isclose(x[-1], np.pi / 4, atol=1e-6)  # the plan heads 45 degrees left
    assert np.isclose(path_bearing(None, 0.3), 0.3)
    net = feedback_net(5)
    assert [m.in_features for m in net if isinstance(m, torch.nn.Linear)] == [721, 128]


# ------------------------------------------------------------------------------------------------ learning
def test_discrete_apple_learns_the_arm_the_person_likes():
    assert "apple" in LEARNERS and DATA_KINDS["apple"] == ("feedback",)
    data = [synthetic(60, good_arm=2, seed=s) for s in range(2)]
    pol = get_learner("apple")(data, APPLEConfig(epochs=40, seed=0, credit_earliest=1.0, credit_latest=0.0),
                               log=lambda m: None)
    x = apple_features_of(data[0])
    pred = pol.predict(x)
    assert np.mean(pred.argmax(axis=1) == 2) > 0.9
    assert pol.meta["signals"] == 120 and pol.meta["lineage"]["learner"] == "apple"


def apple_features_of(seg):
    from appl.learners.apple import segment_features

    return segment_features(seg)


def test_continuous_feedback_uses_mse_and_deploys_argmax():
    data = [synthetic(80, good_arm=4, ftype="continuous", seed=s) for s in range(2)]
    pol = learn(data, APPLEConfig(epochs=80, credit_earliest=1.0, credit_latest=0.0), log=lambda m: None)
    assert pol.meta["feedback_type"] == "continuous"
    assert np.mean(pol.predict(apple_features_of(data[0])).argmax(axis=1) == 4) > 0.9


def test_continuous_apple_actor_moves_to_what_the_critic_rates():
    data = [synthetic(60, continuous_theta=True, ftype="continuous", seed=s) for s in range(2)]
    cfg = APPLEConfig(continuous=True, epochs=40, actor_steps=300, seed=0, credit_earliest=1.0, credit_latest=0.0)
    pol = learn(data, cfg, log=lambda m: None)
    from appl.policies.observation import meta_observation
    from appl.robot.laser import LaserConfig

    seg = data[0]
    obs = meta_observation(0.0, seg.scan[3], LaserConfig().angles, seg.pose[3], seg.vel[3], seg.goal[3],
                           seg.plan(3), seg.theta[3])
    theta = pol(obs)
    assert theta[0] > 0.65 * APPL_SPACE.high[0]  # the score is the normalised max_vel_x (mid-range: 0.53)
    assert pol.meta["alpha"] > 0 and pol.meta["target_entropy"] == -8.0


def test_bad_input_one_line_errors(tmp_path):
    seg = synthetic(5)
    empty = synthetic(5)
    empty.feedback_t, empty.feedback_value = np.zeros(0), np.zeros(0, dtype=np.float32)
    with pytest.raises(LearnerError, match="no feedback signal"):
        learn([empty], APPLEConfig())
    with pytest.raises(LearnerError, match="feedback segments"):
        learn([], APPLEConfig())
    with pytest.raises(LearnerError, match="at least 2"):
        learn([seg], APPLEConfig(library_sets=("default", "default")))
    with pytest.raises(LearnerError, match="another library"):
        learn([seg], APPLEConfig(library_sets=("default", "open")))
    FeedbackPolicy("discrete", APPL_SPACE, feedback_net(5), LIB, set_names=NAMES).save(tmp_path / "lib.pt")
    other = FeedbackPolicy("discrete", APPLD_BC_SPACE, feedback_net(5), LIB)
    with pytest.raises(LearnerError, match="Theta"):
        learn([seg], APPLEConfig(library=str(tmp_path / "lib.pt")), init=other)
    # a library file of one set
    from appl.policies.context import appld_mlp
    from appl.policies.library import ParameterLibraryPolicy

    ParameterLibraryPolicy("appld", {1: APPL_SPACE.default}, appld_mlp(718, 1), APPL_SPACE).save(tmp_path / "one.pt")
    with pytest.raises(LearnerError, match="at least 2"):
        load_library(APPLEConfig(library=str(tmp_path / "one.pt")))
    with pytest.raises(LearnerError, match="settings"):
        learn([seg], APPLEConfig(epsilon_start=2.0))


def test_epsilon_schedule():
    cfg = APPLEConfig(epsilon_start=1.0, epsilon_end=0.1, epsilon_decay=0.5)
    assert cfg.epsilon(0, 10) == 1.0 and np.isclose(cfg.epsilon(5, 10), 0.1) and np.isclose(cfg.epsilon(9, 10), 0.1)
    assert cfg.epsilon(1, 10) < cfg.epsilon(0, 10)


def test_policy_file_registry_and_offline_learning_resumes(tmp_path, monkeypatch):
    ds = InteractionDataset(tmp_path / "fb.appldata", laser={"beams": 720}, create=True)
    for s in range(2):
        ds.append(synthetic(30, seed=s))
    out = tmp_path / "apple.pt"
    import appl.learners.apple as mod

    real, calls = mod._loss, {"n": 0}

    def failing(*a, **k):
        calls["n"] += 1
        if calls["n"] == 3 * 1 + 1:  # after the first epochs (one minibatch each): interrupted
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(mod, "_loss", failing)
    cfg = APPLEConfig(epochs=6, batch=1000, checkpoint_every=3)
    with pytest.raises(KeyboardInterrupt):
        learn_apple_from_dataset(tmp_path / "fb.appldata", out, config=cfg)
    assert (tmp_path / "apple.pt.ckpt").exists()
    monkeypatch.setattr(mod, "_loss", real)
    logs = []
    learn_apple_from_dataset(tmp_path / "fb.appldata", out, config=cfg, log=logs.append)
    assert any("resuming" in m and "epoch 3" in m for m in logs) and not (tmp_path / "apple.pt.ckpt").exists()
    pol = load_policy(out)
    assert isinstance(pol, FeedbackPolicy) and pol.set_names == NAMES
    built = build_policy(parse_policy_arg(f"ap=feedback:{out}"))
    assert built.name == "ap" and built.variant == "discrete"
    InteractionDataset(tmp_path / "nothing", create=True)
    with pytest.raises(LearnerError, match="no feedback segments"):
        learn_apple_from_dataset(tmp_path / "nothing", out)
    cont = FeedbackPolicy("continuous", APPL_SPACE, Actor(8), critic=None)
    cont.save(tmp_path / "c.pt")
    assert load_policy(tmp_path / "c.pt").variant == "continuous"


def test_apple_cli_bad_input_is_one_line(tmp_path, capsys):
    from appl.cli.apple_cli import main

    assert main(["learn", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "p.pt")]) == 2
    ds = InteractionDataset(tmp_path / "fb.appldata", laser={"beams": 720}, create=True)
    ds.append(synthetic(10))
    assert main(["learn", "--data", str(tmp_path / "fb.appldata"), "--library", str(tmp_path / "missing.pt"),
                 "--out", str(tmp_path / "p.pt")]) == 2
    assert main(["learn", "--data", str(tmp_path / "fb.appldata"), "--set", "epochs=0",
                 "--out", str(tmp_path / "p.pt")]) == 2
    assert main(["experiment", "--trials", "0", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(line.startswith("appl ") for line in err)
    assert not (tmp_path / "x").exists()


# ------------------------------------------------------------------------------------------------ the evaluator
@pytest.fixture(scope="module")
def watched():
    from appl.episode.runner import EpisodeConfig
    from appl.humans.evaluator import EvaluatorTraits, SimulatedEvaluator
    from appl.world.courses import make_course

    w = make_course(["open", "corridor"], seed=0)
    pol = FeedbackPolicy("discrete", APPL_SPACE, feedback_net(len(LIB)), LIB, set_names=NAMES, epsilon=1.0)
    ev = SimulatedEvaluator(w, EvaluatorTraits(), seed=0)
    seg, res = ev.watch(pol, seed=1, config=EpisodeConfig(time_limit=40))
    return w, ev, seg, res


def test_evaluator_gives_sparse_delayed_discrete_feedback(watched):
    _, ev, seg, res = watched
    tr = ev.traits
    assert seg.kind == "feedback" and seg.meta["feedback_type"] == "discrete" and len(seg.feedback_t) >= 2
    assert np.all(np.diff(seg.feedback_t) >= tr.min_gap - 1e-9)
    assert len(seg.feedback_t) <= res.time / tr.min_gap + 1
    assert set(np.unique(seg.feedback_value)) <= {0.0, 1.0}
    assert seg.feedback_t[0] >= tr.impression + 0.5  # nothing before the first impression plus the delay
    assert np.all(seg.arm >= 0) and np.allclose(seg.theta, LIB[seg.arm])
    assert np.allclose(np.diff(seg.t), 1.0)  # one row per decision step


def test_evaluator_judges_only_what_a_bystander_sees(watched):
    w, ev, _, _ = watched
    path = ev.person.path
    allowed = [ev.allowed_speed(x, y) for x, y in path[:40]]
    # driving along the person's path at the speed they find right: good; standing still: bad
    s = ev.person._s
    t = np.cumsum([0.0] + [(s[i + 1] - s[i]) / allowed[i] for i in range(39)])
    win = [(t[i], path[i, 0], path[i, 1], allowed[i], 0.0, 0.5, s[i]) for i in range(40) if t[i] <= 2.0]
    score, good, bad, _ = ev.judge(win)
    assert good and not bad and score == 1.0
    still = [(0.05 * i, path[5, 0], path[5, 1], 0.0, 0.0, 0.5, s[5]) for i in range(41)]
    score, good, bad, seen = ev.judge(still)
    assert bad and not good and seen["hesitating"]
    near = [(a, b, c, d, e, 0.01, g) for a, b, c, d, e, _, g in win]
    assert ev.judge(near)[0] == 0.0 and ev.judge(near)[2]


def test_evaluator_traits_are_checked():
    from appl.humans.evaluator import EvaluatorTraits

    with pytest.raises(ValueError, match="reaction_delay"):
        EvaluatorTraits(reaction_delay=3.0).check()
    with pytest.raises(ValueError, match="feedback"):
        EvaluatorTraits(feedback="thumbs").check()


@pytest.mark.slow
def test_quick_apple_experiment(tmp_path):
    from appl.experiments.apple import APPLEExperimentConfig, run_apple_experiment

    res = run_apple_experiment(tmp_path / "x", APPLEExperimentConfig(quick=True, workers=2))
    t = res["course_tables"]["training"]
    assert set(t) == {"default", "appli", "apple-disc", "apple-cont"}
    assert res["learning"]["apple-disc"]["signals"] > 0 and (tmp_path / "x" / "apple-disc_choices.png").exists()
    again = run_apple_experiment(tmp_path / "x", APPLEExperimentConfig(quick=True, workers=2))  # resumes
    assert again["course_tables"] == res["course_tables"]


def test_experiment_settings_are_checked_before_work():
    from appl.experiments.apple import APPLEExperimentConfig

    with pytest.raises(ValueError, match="needs library"):
        APPLEExperimentConfig(appli="none").check()
    with pytest.raises(ValueError, match="file not found"):
        APPLEExperimentConfig(appli="/nonexistent.pt").check()
    with pytest.raises(ValueError, match="runs"):
        APPLEExperimentConfig(runs=0).check()
    APPLEExperimentConfig(appli="none", library="named").check()
