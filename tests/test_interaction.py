"""Interaction data: recording a simulated teleoperator, the dataset format, its errors."""

import dataclasses
import json

import numpy as np
import pytest

from appl.datasets.interaction import DatasetError, InteractionDataset, SegmentRecorder
from appl.episode.runner import EpisodeConfig
from appl.humans.record import record_drive
from appl.humans.teleop import HumanTraits, SimulatedTeleoperator
from appl.world.courses import make_course


@pytest.fixture(scope="module")
def demo():
    w = make_course(["open", "corridor"], seed=0)
    teleop = SimulatedTeleoperator(w, HumanTraits(), seed=0)
    return w, record_drive(w, teleop.command, seed=0, config=EpisodeConfig(time_limit=60))


def test_simulated_teleoperator_reaches_the_goal_and_is_recorded(demo):
    w, (seg, outcome) = demo
    assert outcome == "success" and len(seg) > 50
    assert seg.scan.shape == (len(seg), 720) and len(seg.plan(len(seg) // 2)) > 0
    assert 0.25 < np.mean(seg.action[:, 0]) and seg.action[:, 0].max() <= HumanTraits().max_speed * 1.3


def test_slower_where_narrow(demo):
    from appl.world.courses import region_at

    w, (seg, _) = demo
    kinds = [region_at(w, x, y) for x, y in seg.pose[:, :2]]
    v = seg.vel[:, 0]
    open_v = v[[k == "open" for k in kinds]]
    corr_v = v[[k == "corridor" for k in kinds]]
    assert open_v.mean() > 1.3 * corr_v.mean()


def test_dataset_round_trip_append_and_corruption(demo, tmp_path):
    _, (seg, _) = demo
    ds = InteractionDataset(tmp_path / "d.appldata", laser={"beams": 720}, create=True)
    ds.append(seg)
    seg.meta["type"] = "A"
    seg.kind = "intervention"
    ds.append(seg)
    back = InteractionDataset(tmp_path / "d.appldata")
    assert len(back) == 2 and np.array_equal(back.segment(0).scan, seg.scan)
    assert back.segment(1).meta["type"] == "A" and len(back.segments("intervention")) == 1
    # a truncated segment file is rejected with its name
    f = tmp_path / "d.appldata" / "seg_00001.npz"
    f.write_bytes(f.read_bytes()[:100])
    with pytest.raises(DatasetError, match="seg_00001.npz.*truncated"):
        back.segment(1)
    assert len(back.segment(0)) == len(seg)  # earlier data intact
    (tmp_path / "d.appldata" / "dataset.json").write_text("{not json")
    with pytest.raises(DatasetError, match="not valid JSON"):
        InteractionDataset(tmp_path / "d.appldata")
    with pytest.raises(DatasetError, match="no dataset.json"):
        InteractionDataset(tmp_path / "missing")


def test_empty_and_inconsistent_recordings_are_rejected():
    with pytest.raises(DatasetError, match="empty"):
        SegmentRecorder("demonstration").segment()
    r = SegmentRecorder("intervention")
    r.add(0.0, np.ones(720), (0, 0, 0), (0, 0), (0.5, 0), (1, 0))
    with pytest.raises(DatasetError, match="type 'A' or 'B'"):
        r.segment()
    r = SegmentRecorder("demonstration")
    r.add(0.0, np.ones(720), (0, 0, 0), (0, 0), (float("nan"), 0), (1, 0))
    with pytest.raises(DatasetError, match="NaN"):
        r.segment()
    assert json.dumps({"ok": 1})


def test_simulated_intervener_takes_over_when_the_robot_is_too_slow():
    from appl.humans.intervener import InterventionRules, SimulatedIntervener
    from appl.policies.base import FixedPolicy

    w = make_course(["open", "corridor"], seed=0)
    person = SimulatedIntervener(w, rules=InterventionRules(slow_ratio=0.7, slow_seconds=2.0, segment_seconds=3.0,
                                                            max_interventions=2), seed=0)
    segs, res = person.watch(FixedPolicy(), seed=0, config=EpisodeConfig(time_limit=40))
    assert 1 <= len(segs) <= 2 and all(s.kind == "intervention" for s in segs)
    assert segs[0].meta["type"] == "B" and len(segs[0].meta["reset_state"]) == 3
    assert segs[0].action[:, 0].max() > 0.5  # the person drives faster than the default's 0.5 m/s
    for s in segs:
        s.validate()


def test_watched_stretches_are_recorded_as_observations_without_changing_the_run(tmp_path):
    from appl.humans.intervener import InterventionRules, SimulatedIntervener
    from appl.policies.base import FixedPolicy

    w = make_course(["open", "corridor"], seed=0)
    rules = InterventionRules(slow_ratio=0.5, slow_seconds=2.0, segment_seconds=3.0, max_interventions=2)
    cfg = EpisodeConfig(time_limit=40)
    plain, res_plain = SimulatedIntervener(w, rules=rules, seed=0).watch(FixedPolicy(), seed=0, config=cfg)
    observed = []
    segs, res = SimulatedIntervener(w, rules=rules, seed=0).watch(FixedPolicy(), seed=0, config=cfg,
                                                                  observed=observed)
    assert len(segs) == len(plain) >= 1 and res.time == res_plain.time
    for a, b in zip(segs, plain):
        np.testing.assert_array_equal(a.action, b.action)
    # one intervention (about 10 s in); the robot then reaches the goal: watched before and after it
    assert len(observed) == 2 and all(o.kind == "observation" for o in observed)
    assert observed[-1].t[-1] > segs[-1].meta["t"] + rules.segment_seconds
    # nothing from the quiet margin before a trigger (the problem was building up there) is kept as "fine"
    triggers = [s.meta["t"] for s in segs]
    for o in observed:
        o.validate()
        for t in triggers:
            assert not (t - rules.quiet_margin() <= o.t).any() or (o.t > t).all()
    # the robot drove itself in the observations: the actions are the planner's commands, within its limits
    assert np.abs(observed[0].action[:, 0]).max() <= 0.5 + 1e-9
    data = InteractionDataset(tmp_path / "d", create=True)
    for seg in segs + observed:
        data.append(seg)
    again = InteractionDataset(tmp_path / "d")
    assert [again.segment(i).kind for i in range(len(again))] == [s.kind for s in segs + observed]


def test_type_a_intervention_when_stuck():
    from appl.humans.intervener import InterventionRules, SimulatedIntervener
    from appl.policies.base import FixedPolicy

    w = make_course(["open"], seed=0)
    crawl = FixedPolicy({"max_vel_x": 0.2, "max_vel_theta": 0.314})
    person = SimulatedIntervener(w, rules=InterventionRules(type_b=False, stuck_progress=1.5, stuck_seconds=4.0,
                                                            segment_seconds=2.0, max_interventions=1), seed=0)
    segs, _ = person.watch(crawl, seed=0, config=EpisodeConfig(time_limit=40))
    assert len(segs) == 1 and segs[0].meta["type"] == "A"
    # the problem began when progress stalled (4 s before the trigger, here right after the start); the reset is
    # `lookback` s before that (here: the start), and the person drives on until past where the robot was stuck
    meta, rules = segs[0].meta, person.rules
    assert meta["onset"] == pytest.approx(meta["t"] - 4.0)
    at = {k: person._progress(*meta[k][:2]) for k in ("reset_state", "trigger_state")}
    assert at["reset_state"] == pytest.approx(0.0, abs=1e-6) and at["trigger_state"] > 0.5
    assert person._progress(*segs[0].pose[-1, :2]) >= at["trigger_state"] + rules.pass_margin - 0.1  # last tick
    # the previous rule: `lookback` s before the trigger, into the stall, for exactly `segment_seconds`
    before = SimulatedIntervener(w, rules=dataclasses.replace(rules, reset_from="trigger"), seed=0)
    old, _ = before.watch(crawl, seed=0, config=EpisodeConfig(time_limit=40))
    assert before._progress(*old[0].meta["reset_state"][:2]) > 0.3
    assert old[0].t[-1] - old[0].t[0] == pytest.approx(rules.segment_seconds, abs=0.11)
    with pytest.raises(ValueError, match="reset_from"):
        InterventionRules(reset_from="later")


def test_stuck_reset_is_lookback_seconds_before_the_stall_and_observations_stop_there():
    from appl.humans.intervener import InterventionRules, SimulatedIntervener
    from appl.policies.base import FixedPolicy

    class SlowsDown(FixedPolicy):  # drives at 0.5 m/s for 5 policy steps (5 s), then crawls at 0.2 m/s
        def __call__(self, obs):
            self.calls = getattr(self, "calls", 0) + 1
            return self.space.validate({"max_vel_x": 0.5 if self.calls <= 5 else 0.2}, "raise")

    w = make_course(["open"], seed=0)
    rules = InterventionRules(type_b=False, stuck_progress=0.8, stuck_seconds=3.0, segment_seconds=2.0,
                              max_interventions=1)
    person = SimulatedIntervener(w, rules=rules, seed=0)
    observed = []
    segs, _ = person.watch(SlowsDown(), seed=0, config=EpisodeConfig(time_limit=30), observed=observed)
    assert len(segs) == 1 and segs[0].meta["type"] == "A"
    meta = segs[0].meta
    assert meta["t"] > 5.0 + 1.0  # fired after the slow-down, with the stall window reaching back before it
    assert meta["onset"] == pytest.approx(meta["t"] - rules.stuck_seconds)
    # the reset is the last recorded tick at or before onset - lookback
    assert meta["onset"] - rules.lookback - 0.06 < meta["reset_t"] <= meta["onset"] - rules.lookback + 1e-9
    assert person._progress(*meta["reset_state"][:2]) > 0.5  # the robot had driven before that point
    # nothing watched from the reset point up to the trigger is kept as fine
    assert observed and all(not ((o.t >= meta["reset_t"]) & (o.t <= meta["t"])).any() for o in observed)


def test_keyboard_driver_records_what_the_keys_say():
    from appl.humans.keyboard import drive_with_keys

    w = make_course(["open"], seed=0)
    keys = iter(["w"] * 5 + [""] * 40 + ["a", ""] + [""] * 10 + ["q"])
    seg, outcome = drive_with_keys(w, keys, seed=0, realtime=False)
    assert outcome == "stopped" and len(seg) > 40
    assert np.isclose(seg.action[10, 0], 0.5) and np.isclose(seg.action[-1, 1], 0.3)
    assert seg.pose[-1, 0] > seg.pose[0, 0] + 0.5


def test_record_cli_appends_to_a_dataset(tmp_path):
    from appl.cli import main

    out = tmp_path / "d.appldata"
    assert main(["record", "course:open+corridor", "--driver", "teleop", "--out", str(out)]) == 0
    assert main(["record", "course:open+corridor", "--driver", "teleop", "--seed", "1", "--out", str(out)]) == 0
    assert len(InteractionDataset(out)) == 2
