"""APPLD end to end on a short two-region demonstration, and the library policy file."""

import json

import numpy as np
import pytest
import torch

from appl.datasets.interaction import sub_segment
from appl.episode.runner import EpisodeConfig, run_episode
from appl.humans.record import record_drive
from appl.humans.teleop import SimulatedTeleoperator
from appl.learners.appld import APPLDConfig, learn_appld
from appl.learners.bc import CMAConfig
from appl.learners.champ import ChampParams
from appl.nav.params import APPL_SPACE, APPLD_BC_SPACE, APPLD_BC_VT4_SPACE, ROS_JACKAL_SPACE, ParamError
from appl.policies.library import ParameterLibraryPolicy
from appl.world.courses import make_course


@pytest.fixture(scope="module")
def learned():
    w = make_course(["open", "corridor"], seed=0)
    seg, outcome = record_drive(w, SimulatedTeleoperator(w, seed=0).command, seed=0,
                                config=EpisodeConfig(time_limit=60))
    assert outcome == "success"
    cfg = APPLDConfig(champ=ChampParams(len_mean=20, len_sigma=10, min_seg_len=5, var_floor=0.1),
                      cma=CMAConfig(popsize=4, maxiter=2, workers=1), classifier_epochs=30)
    policy, info = learn_appld(seg, cfg, log=lambda *_: None)
    return w, seg, policy, info


def test_appld_finds_contexts_and_builds_a_deployable_policy(learned):
    w, seg, policy, info = learned
    assert 2 <= len(info["contexts"]) <= 6 and info["classifier"]["train_acc"] > 0.8
    assert info["contexts"][0][0] == 0 and info["contexts"][-1][1] == len(seg)
    res = run_episode(w, policy, seed=1, config=EpisodeConfig(time_limit=60))
    # deployed on the course it was taught on, the library drives it through and uses more than one context
    assert res.outcome == "success", res.summary()
    assert len(set(policy.contexts)) >= 2, policy.contexts
    th = res.log["theta"]
    assert policy.space is APPLD_BC_VT4_SPACE  # the default BC box (APPLDConfig.bc_space) is the library's space
    assert np.all(th >= APPLD_BC_VT4_SPACE.low) and np.all(th <= APPLD_BC_VT4_SPACE.high)


def test_library_policy_file_round_trip(learned, tmp_path):
    _, seg, policy, _ = learned
    path = policy.save(tmp_path / "appld.pt")
    back = ParameterLibraryPolicy.load(path, APPLD_BC_VT4_SPACE)
    assert torch.load(path, weights_only=False)["classifier"]["arch"] == "mlp-std"  # the default: standardised
    assert back.library.keys() == policy.library.keys()
    assert all(back.predict(seg.scan[i]) == policy.predict(seg.scan[i]) for i in range(0, len(seg), 25))
    for other in (APPL_SPACE, APPLD_BC_SPACE, ROS_JACKAL_SPACE):  # same names, other bounds; other names
        with pytest.raises(ParamError, match="made for parameter space"):
            ParameterLibraryPolicy.load(path, other)


def test_sub_segment_reindexes_plans(learned):
    _, seg, _, _ = learned
    part = sub_segment(seg, 10, 30)
    part.validate()
    assert np.array_equal(part.plan(0), seg.plan(10)) and len(part) == 20


def test_appli_learns_one_context_per_intervention_and_falls_back_to_default(learned):
    from appl.learners.appli import APPLIConfig, learn_appli

    w, seg, _, _ = learned
    a, b = sub_segment(seg, 20, 80), sub_segment(seg, len(seg) - 80, len(seg) - 20)
    a.kind, b.kind = "intervention", "intervention"
    a.meta["type"], b.meta["type"] = "A", "B"
    policy, info = learn_appli([a, b], APPLIConfig(cma=CMAConfig(popsize=4, maxiter=2, workers=1),
                                                   classifier_epochs=30, lr=1e-3))
    assert set(policy.library) == {0, 1, 2} and np.array_equal(policy.library[0], APPL_SPACE.default)
    scans = seg.scan[::40]
    policy.epsilon_u = 1.01  # never confident enough: always the default context (Eq. 6)
    assert all(policy.predict(s) == 0 for s in scans)
    policy.epsilon_u = 0.0  # no confidence measure (the seed's ablation): always an intervention context
    assert all(policy.predict(s) in (1, 2) for s in scans)
    policy.epsilon_u = 0.8
    res = run_episode(w, policy, seed=0, config=EpisodeConfig(time_limit=20))
    assert set(policy.contexts) <= {0, 1, 2} and len(res.log["theta"]) > 0


def test_appli_reuses_cloned_sets_only_for_the_same_segments_and_bc(learned):
    from appl.learners.appli import APPLIConfig, learn_appli

    _, seg, _, _ = learned
    a = sub_segment(seg, 20, 60)
    a.kind, a.meta["type"] = "intervention", "A"
    cma = CMAConfig(popsize=4, maxiter=1, workers=1)
    quiet = dict(log=lambda *_: None)
    first, info = learn_appli([a], APPLIConfig(cma=cma, classifier_epochs=2, translation=0.0), **quiet)
    msgs = []
    cloned = {**info, "library": first.library}
    again, info2 = learn_appli([a], APPLIConfig(cma=cma, classifier_epochs=3), log=msgs.append, cloned=cloned)
    assert any("reusing" in m for m in msgs) and np.array_equal(again.library[1], first.library[1])
    assert info2["bc_key"] == info["bc_key"] and info2["bc_loss"] == info["bc_loss"]
    assert info2["seconds"] == pytest.approx(info["bc_seconds"] + info2["classifier_seconds"])
    # the crop shift is 10 degrees of the 720-beam, 270-degree scan with and without the translated views
    assert info["classifier"]["augment"] == {"max_shift": 27, "views": 1}
    assert info2["classifier"]["augment"] == {"max_shift": 27, "views": 5}
    _, info5 = learn_appli([a], APPLIConfig(cma=cma, classifier_epochs=1, crop_shift=0.0), cloned=cloned, **quiet)
    assert info5["classifier"]["augment"] == {"max_shift": 0, "views": 5}
    # another CMA-ES seed or other data: the sets are cloned again
    msgs.clear()
    _, info3 = learn_appli([a], APPLIConfig(cma=CMAConfig(popsize=4, maxiter=1, workers=1, seed=5),
                                            classifier_epochs=2), log=msgs.append, cloned=cloned)
    assert not any("reusing" in m for m in msgs) and info3["bc_key"] != info["bc_key"]
    b = sub_segment(seg, 21, 60)
    b.kind, b.meta["type"] = "intervention", "A"
    _, info4 = learn_appli([b], APPLIConfig(cma=cma, classifier_epochs=2), log=msgs.append, cloned=cloned)
    assert info4["bc_key"] != info["bc_key"]
    # another search box (APPLR's ranges): cloned again, and the library declares that box
    msgs.clear()
    other, info6 = learn_appli([a], APPLIConfig(cma=cma, classifier_epochs=1, bc_space="appl8"), log=msgs.append,
                               cloned=cloned)
    assert not any("reusing" in m for m in msgs) and info6["bc_key"] != info["bc_key"]
    assert first.space is APPLD_BC_VT4_SPACE and other.space is APPL_SPACE
    from appl.learners.bc import saved_settings

    # a library saved before the box was a setting was cloned in APPLR's box, and is compared as such
    assert saved_settings({"seed": 0}) == {"bc_space": "appl8", "seed": 0}
    assert saved_settings(info6["config"]) == info6["config"] and info6["config"]["bc_space"] == "appl8"
    with pytest.raises(ValueError, match="unknown parameter space 'appl9'.*appld8"):
        learn_appli([a], APPLIConfig(cma=cma, bc_space="appl9"), **quiet)
    with pytest.raises(ValueError, match="translation"):
        learn_appli([a], APPLIConfig(cma=cma, translation=-0.1), **quiet)
    with pytest.raises(ValueError, match="confident_share"):
        learn_appli([a], APPLIConfig(cma=cma, confident_share=1.5), cloned=cloned, **quiet)
    with pytest.raises(ValueError, match="classifier_max_factor"):
        learn_appli([a], APPLIConfig(cma=cma, classifier_max_factor=0.5), cloned=cloned, **quiet)
    # the training record says how many epochs ran (at most classifier_max_factor x classifier_epochs)
    assert 1 <= info5["classifier"]["epochs"] <= 6 and set(info5["classifier"]["confident_share"]) == {"0"}


def test_manual_segmentation_of_a_full_demonstration_follows_the_course_regions(learned):
    from appl.experiments.appli import segment_by_region

    w, seg, _, _ = learned
    parts = segment_by_region(seg, w)
    assert [p.meta["region"] for p in parts] == ["open", "corridor"]
    assert sum(len(p) for p in parts) == len(seg) and all(p.meta["type"] == "D" for p in parts)
    assert parts[0].meta["steps"][1] == parts[1].meta["steps"][0]  # contiguous, nothing lost


def test_ruptures_segmenter_option(learned):
    pytest.importorskip("ruptures")
    _, seg, _, _ = learned
    cfg = APPLDConfig(segmenter="ruptures", cma=CMAConfig(popsize=4, maxiter=1, workers=1), classifier_epochs=2)
    policy, info = learn_appld(seg, cfg, log=lambda *_: None)
    assert info["contexts"][0][0] == 0 and info["contexts"][-1][1] == len(seg)
    with pytest.raises(ValueError, match="unknown segmenter"):
        learn_appld(seg, APPLDConfig(segmenter="bocpd"), log=lambda *_: None)


def test_classifier_is_seeded_and_raw_input_option_round_trips(learned, tmp_path):
    _, seg, _, _ = learned
    cfg = APPLDConfig(cma=CMAConfig(popsize=4, maxiter=1, workers=1), classifier_epochs=2, standardize=False)
    nets = []
    for other in (1, 2):  # whatever ran before in the process, the same config gives the same classifier
        torch.manual_seed(other)
        state = torch.get_rng_state()
        policy, _ = learn_appld(sub_segment(seg, 0, 200), cfg, log=lambda *_: None)
        assert torch.equal(torch.get_rng_state(), state)  # and the caller's torch RNG is left as it was
        nets.append(policy.net)
    assert all(torch.equal(a, b) for a, b in zip(nets[0].state_dict().values(), nets[1].state_dict().values()))
    back = ParameterLibraryPolicy.load(policy.save(tmp_path / "raw.pt"), APPLD_BC_VT4_SPACE)
    assert torch.load(tmp_path / "raw.pt", weights_only=False)["classifier"]["arch"] == "mlp"
    assert all(back.predict(seg.scan[i]) == policy.predict(seg.scan[i]) for i in range(0, 200, 25))


def test_run_command_reports_the_library_context_shares(learned, tmp_path, capsys):
    from appl.cli import main

    _, _, policy, _ = learned
    path = policy.save(tmp_path / "appld.pt")
    assert main(["run", "gen:seed=1", "--policy", f"appld=library:{path}", "--time-limit", "5", "--seed", "2",
                 "--out", str(tmp_path / "run")]) == 0
    assert "contexts (share of the parameter decisions; 0 = default)" in capsys.readouterr().out
    shares = json.loads((tmp_path / "run" / "gen_1_seed2.json").read_text())["context_shares"]
    assert shares and sum(shares.values()) == pytest.approx(1.0, abs=1e-3)
    assert set(shares) <= {str(k) for k in policy.library}


def test_context_shares_tool_runs_the_evaluation_trials(learned, tmp_path, capsys):
    from appl.eval.context_shares import context_shares, main

    _, _, policy, _ = learned
    path = str(policy.save(tmp_path / "appld.pt"))
    lines: list[str] = []
    shares = context_shares(path, "gen:seed=1", "barn-challenge", trials=1, log=lines.append)
    assert len(lines) == 1 and lines[0].startswith("gen:1: ")
    assert shares and sum(shares.values()) == pytest.approx(1.0) and set(shares) <= {str(k) for k in policy.library}
    assert main([path, "gen:seed=1", "--trials", "0"]) == 2
    assert main([str(tmp_path / "missing.pt"), "gen:seed=1"]) == 2
    assert "not found" in capsys.readouterr().err


def test_learner_contract_gives_a_policy_with_its_lineage_and_refuses_the_wrong_data(learned):
    from appl.learners.base import LearnerError, get_learner
    from appl.policies.base import ParameterPolicy
    from appl.policies.lineage import segments_digest

    _, seg, _, _ = learned
    demo = sub_segment(seg, 0, 200)
    demo.kind = "demonstration"
    cfg = APPLDConfig(cma=CMAConfig(popsize=4, maxiter=1, workers=1), classifier_epochs=2)
    policy = get_learner("appld")([demo], cfg, log=lambda *_: None)
    assert isinstance(policy, ParameterPolicy)
    lin = policy.meta["lineage"]
    assert lin["learner"] == "appld" and lin["data"][0]["sha256"] == segments_digest([demo])
    assert lin["config"]["cma"]["maxiter"] == 1 and lin["seed"] == 0 and "numpy" in lin["versions"]
    with pytest.raises(LearnerError, match="one demonstration; the data holds 2"):
        get_learner("appld")([demo, demo], cfg)
    other = sub_segment(seg, 0, 50)
    other.kind = "intervention"
    with pytest.raises(LearnerError, match="APPLD learns from one demonstration; the data holds 0"):
        get_learner("appld")([other], cfg)
    with pytest.raises(LearnerError, match="APPLI learns from intervention and observation segments"):
        get_learner("appli")([demo], None)
    with pytest.raises(LearnerError, match="unknown learner"):
        get_learner("appq")
