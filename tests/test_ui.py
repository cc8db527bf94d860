"""`appl ui` without a browser: the message checks, the journal, the session's modes and the WebSocket endpoint."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from appl.datasets.interaction import InteractionDataset
from appl.ui.protocol import MAX_BYTES, ProtocolError, RateLimiter, parse_message
from appl.ui.recording import LiveRecording, recover_journal


def test_good_messages_pass_and_bad_ones_name_the_problem():
    assert parse_message(json.dumps({"type": "drive", "v": 1.0, "w": -0.5}))["v"] == 1.0
    assert parse_message('{"type": "takeover", "kind": "B"}')["kind"] == "B"
    bad = {
        "not json": "not valid JSON",
        "[1, 2]": "must be a JSON object",
        '{"type": "fly"}': "unknown message type 'fly'",
        '{"type": "drive", "v": 3, "w": 0}': "drive.v = 3 is out of range [-2, 2]",
        '{"type": "drive", "v": NaN, "w": 0}': "must be finite",
        '{"type": "drive", "v": true, "w": 0}': "must be a number",
        '{"type": "drive", "v": 0}': "missing field 'w'",
        '{"type": "stop", "now": 1}': "unknown field 'now'",
        '{"type": "takeover", "kind": "C"}': "must be one of A, B",
        '{"type": "feedback", "value": 0.5}': "must be an integer",
        '{"type": "pause", "paused": 1}': "must be true or false",
        '{"type": "world", "spec": 5}': "must be a string",
        "x" * (MAX_BYTES + 1): "too large",
        "[" * 2000 + "]" * 2000: "not valid JSON",
    }
    for text, why in bad.items():
        with pytest.raises(ProtocolError, match=why.replace("[", r"\[").replace("(", r"\(")):
            parse_message(text)
    with pytest.raises(ProtocolError, match="binary"):
        parse_message(b"\x00\x01")


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=300), st.binary(max_size=50).map(lambda b: b.decode("latin-1")),
                 st.recursive(st.none() | st.booleans() | st.floats() | st.text(max_size=10),
                              lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4),
                              max_leaves=20).map(json.dumps)))
def test_no_input_gets_past_the_checks_other_than_as_a_protocol_error(text):
    try:
        msg = parse_message(text)
    except ProtocolError:
        return
    assert isinstance(msg, dict) and msg["type"] in ("stop", "handback", "cancel", "deploy")  # the field-less ones


def test_the_rate_limiter_allows_bursts_then_the_sustained_rate():
    now = [0.0]
    lim = RateLimiter(rate=10, burst=20, clock=lambda: now[0])
    assert sum(lim.allow() for _ in range(50)) == 20
    now[0] += 1.0
    assert sum(lim.allow() for _ in range(50)) == 10


def _row(k):
    return (0.05 * k, np.full(720, 2.0, np.float32), [k * 0.01, 0, 0], [0.5, 0], [0.5, 0.1], [5, 0],
            np.array([[0, 0], [1, 1]], float))


def test_the_journal_gives_back_what_a_killed_server_recorded(tmp_path):
    ds = InteractionDataset(tmp_path / "d", laser={"beams": 720}, create=True)
    rec = LiveRecording("observation", {"world": "w", "nav_bounds": [0, 0, 1, 1]}, ds.root, flush_every=0.0)
    for k in range(30):
        rec.add(*_row(k), feedback=1 if k == 7 else 0)
    rec.score(0.3, 0.5)
    # the server dies here: nothing appended, the journal holds every flushed step
    assert len(ds) == 0
    ds2 = InteractionDataset(tmp_path / "d")
    assert recover_journal(ds2) == [0]
    seg = ds2.segment(0)
    assert seg.kind == "observation" and seg.meta["ui_feedback"] is True and len(seg) == 30 and seg.meta["recovered"]
    assert seg.feedback[7] == 1 and seg.meta["scores"] == [[0.3, 0.5]] and len(seg.plan(3)) == 2
    assert recover_journal(InteractionDataset(tmp_path / "d")) == []  # the journal is gone


def test_the_journal_gives_back_apple_feedback_a_killed_server_recorded(tmp_path):
    from appl.ui.recording import FeedbackRecording

    ds = InteractionDataset(tmp_path / "d", laser={"beams": 720}, create=True)
    rec = FeedbackRecording({"world": "w", "nav_bounds": [0, 0, 1, 1], "space": ["a", "b"], "library": [[0, 1], [1, 0]],
                             "policy_period": 0.1}, ds.root, flush_every=0.0)
    for k in range(10):
        rec.add(*_row(k), theta=[k % 2, 1 - k % 2], arm=k % 2)
    rec.signal(0.55, "discrete", 1.0)
    rec.signal(0.75, "discrete", 0.0)
    assert len(ds) == 0  # the server dies here
    ds2 = InteractionDataset(tmp_path / "d")
    assert recover_journal(ds2) == [0]
    seg = ds2.segment(0)
    assert seg.kind == "feedback" and seg.meta["feedback_type"] == "discrete" and seg.meta["recovered"]
    assert seg.arm.tolist() == [k % 2 for k in range(10)] and seg.theta.shape == (10, 2)
    assert seg.feedback_value.tolist() == [1.0, 0.0] and np.allclose(seg.feedback_t, [0.55, 0.75])

def test_a_closed_recording_is_not_recovered_twice(tmp_path):
    ds = InteractionDataset(tmp_path / "d", laser={"beams": 720}, create=True)
    rec = LiveRecording("demonstration", {"nav_bounds": [0, 0, 1, 1]}, ds.root, flush_every=0.0)
    for k in range(5):
        rec.add(*_row(k))
    rec.flush()
    ds.append(rec.segment())  # appended, then the server died before removing the journal
    assert recover_journal(InteractionDataset(tmp_path / "d")) == []
    assert len(InteractionDataset(tmp_path / "d")) == 1


@pytest.fixture
def session(tmp_path):
    from appl.ui.session import Session

    return Session("gen:seed=0", tmp_path / "ds.appldata", root=tmp_path)


def _steps(s, n, cmd=None):
    import time

    for _ in range(n):
        if cmd is not None:
            s.drive = (*cmd, time.monotonic(), 0)
        s.step()


def test_a_takeover_rewinds_records_an_intervention_and_hands_back(session):
    s = session
    with pytest.raises(ProtocolError, match="Watch first"):
        s.handle({"type": "takeover", "kind": "A"})
    s.handle({"type": "start", "mode": "auto"})
    _steps(s, 60)
    pose_2s_ago = [h for h in s.history if h[0] <= s.sim.t - 2.0 + 1e-9][-1]
    s.handle({"type": "takeover", "kind": "A", "rewind": 2.0})
    assert s.mode == "takeover" and s.sim.robot.state.v == 0.0
    assert np.allclose(s.sim.pose(), pose_2s_ago[1:4])
    _steps(s, 30, cmd=(0.5, 0.0))
    s.handle({"type": "handback"})
    assert s.mode == "auto"
    ds = InteractionDataset(s.ds.root)
    iv = ds.segments("intervention")
    assert len(iv) == 1 and iv[0].meta["type"] == "A" and len(iv[0]) == 30
    assert np.allclose(iv[0].action[:, 0], 0.5) and np.allclose(iv[0].meta["reset_state"], pose_2s_ago[1:4])
    obs = ds.segments("observation")[0]
    assert obs.t[-1] < iv[0].meta["reset_t"] and len(obs) == 20  # 3 s watched, the last 2 s rewound


def test_a_dropped_driver_stops_the_robot(session):
    s = session
    s.handle({"type": "start", "mode": "drive"})
    s.handle({"type": "drive", "v": 1.0, "w": 0.0})
    _steps(s, 5)
    assert s.sim.cmd == (1.0, 0.0)
    s.drive = (*s.drive[:2], s.drive[2] - 1.0, 0)  # no message for a second
    _steps(s, 1)
    assert s.sim.cmd == (0.0, 0.0)
    s.handle({"type": "stop"})
    assert InteractionDataset(s.ds.root).segments("demonstration")[0].meta["outcome"] == "stopped"


def test_world_files_outside_the_folder_and_unknown_learners_are_refused(session):
    with pytest.raises(ProtocolError, match="outside"):
        session.handle({"type": "world", "spec": "/etc/hostname"})
    with pytest.raises(ProtocolError, match="unknown learner"):
        session.handle({"type": "learn", "learner": "applx"})
    with pytest.raises(ProtocolError, match="needs at least one demonstration"):
        session.handle({"type": "learn", "learner": "appld", "budget": "tiny"})
    with pytest.raises(ProtocolError, match="nothing to deploy"):
        session.handle({"type": "deploy"})


def test_the_websocket_refuses_bad_messages_and_other_sites(session):
    pytest.importorskip("fastapi")
    from fastapi.testclient import TestClient
    from starlette.websockets import WebSocketDisconnect

    from appl.ui.server import create_app

    with TestClient(create_app(session)) as client:
        with client.websocket_connect("/ws") as ws:
            assert ws.receive_json()["type"] == "world"
            ws.send_text("{oops")
            ws.send_text(json.dumps({"type": "ping", "id": 3}))
            got = [ws.receive_json() for _ in range(20)]
            assert any(m["type"] == "error" and "not valid JSON" in m["message"] for m in got)
            assert {"type": "pong", "id": 3} in got
        with pytest.raises(WebSocketDisconnect):
            with client.websocket_connect("/ws", headers={"origin": "http://evil.example"}) as ws:
                ws.receive_json()
        assert client.get("/").status_code == 200 and "appl ui" in client.get("/").text


def test_a_second_rewind_during_a_takeover_starts_the_intervention_again_further_back(session):
    s = session
    s.handle({"type": "start", "mode": "auto"})
    _steps(s, 100)
    s.handle({"type": "takeover", "kind": "B", "rewind": 1.0})
    first_reset = s.takeover_reset_t
    _steps(s, 10, cmd=(0.4, 0.0))
    s.handle({"type": "rewind", "seconds": 4.0})
    assert s.takeover_reset_t == pytest.approx(first_reset - 3.0, abs=0.051)
    assert len(s.rec) == 0  # the 10 steps after the first reset are dropped
    _steps(s, 15, cmd=(0.4, 0.0))
    s.handle({"type": "handback"})
    ds = InteractionDataset(s.ds.root)
    iv = ds.segments("intervention")[0]
    assert len(iv) == 15 and iv.meta["rewind"] == 4.0 and iv.meta["type"] == "B"
    assert ds.segments("observation")[0].t[-1] < s.takeover_reset_t
    left = {p.name.split("_")[0].split(".")[0] for p in (s.ds.root / "journal").iterdir()}
    assert left == {s.watch.id, s.fbrec.id}  # only the open ones: closed and discarded ones left no journal


def test_the_comparison_runs_both_policies_on_the_same_world_and_seed():
    import queue

    from appl.ui.jobs import compare_job

    q = queue.Queue()
    compare_job(q, "gen:seed=0", None, {"old": None, "new": "fast:max_vel_x=1.5"}, 3, 5.0)
    msgs = []
    while not q.empty():
        msgs.append(q.get())
    what, result = msgs[-1]
    assert what == "done", msgs
    assert result["seed"] == 3 and set(result["runs"]) == {"old", "new"}
    old, new = result["runs"]["old"], result["runs"]["new"]
    assert old["outcome"] == new["outcome"] == "timeout" and old["time"] == 5.0
    # the same start; the faster set got further in the same 5 s
    assert old["path"][0][:2] == new["path"][0][:2]
    assert max(p[2] for p in new["path"]) > max(p[2] for p in old["path"]) + 0.3


@pytest.mark.slow
def test_the_learn_job_reports_progress_and_saves_a_policy_the_server_can_load(tmp_path):
    import queue

    from appl.humans.record import record_drive
    from appl.humans.teleop import SimulatedTeleoperator
    from appl.policies.files import load_policy
    from appl.ui.jobs import learn_job
    from appl.world.registry import resolve_worlds

    world = resolve_worlds("course:open+corridor")[0]
    seg, _ = record_drive(world, SimulatedTeleoperator(world, seed=0).command, 0)
    ds = InteractionDataset(tmp_path / "d", laser={"beams": 720}, create=True)
    ds.append(seg)
    q = queue.Queue()
    learn_job(q, str(ds.root), "appld", "tiny", str(tmp_path / "p.pt"))
    msgs = []
    while not q.empty():
        msgs.append(q.get())
    assert msgs[-1][0] == "done", msgs[-3:]
    progress = [p for what, p in msgs if what == "progress"]
    n = progress[-1][1]
    assert n >= 1 and [p[0] for p in progress] == list(range(1, n + 1))
    assert load_policy(tmp_path / "p.pt").space.names


def _library_policy_file(tmp_path):
    from appl.nav.params import APPL_SPACE
    from appl.policies.context import appld_mlp
    from appl.policies.library import ParameterLibraryPolicy

    lib = {1: APPL_SPACE.default, 2: APPL_SPACE.validate([1.5, 1.2, 8, 8, 0.1, 0.75, 1.0, 0.1], "clip")}
    pol = ParameterLibraryPolicy("appld", lib, appld_mlp(718, 2), APPL_SPACE, window=1)
    return pol.save(tmp_path / "lib.pt")


def test_feedback_while_the_policy_drives_is_saved_as_apple_data_and_learned(tmp_path):
    """Thumbs and the slider while a library policy drives give APPLE's feedback segments (decision steps with
    theta and the library arm; signals 1 / 0 and (s + 1) / 2); the APPLE button learns a discrete policy."""
    import queue

    from appl.policies.feedback import FeedbackPolicy
    from appl.policies.files import load_policy
    from appl.ui.jobs import learn_job
    from appl.ui.session import Session

    s = Session("gen:seed=0", tmp_path / "ds.appldata", policy=str(_library_policy_file(tmp_path)), root=tmp_path)
    s.handle({"type": "start", "mode": "auto"})
    for steps, fb in [(80, 1), (40, -1), (40, 1), (40, None)]:
        _steps(s, steps)
        if fb is not None:
            s.handle({"type": "feedback", "value": fb})
    s.handle({"type": "score", "value": 0.4})
    _steps(s, 20)
    s.handle({"type": "stop"})
    ds = InteractionDataset(s.ds.root)
    fb = ds.segments("feedback")
    assert [f.meta["feedback_type"] for f in fb] == ["discrete", "continuous"]
    disc, cont = fb
    assert len(disc) == 11 and np.allclose(np.diff(disc.t), 1.0)  # one row per decision step (1 s) of 11 s
    assert np.all(disc.arm >= 0) and np.all(disc.arm < 2) and len(disc.meta["library"]) == 2
    assert np.allclose(disc.theta, np.array(disc.meta["library"])[disc.arm])
    assert disc.feedback_value.tolist() == [1.0, 0.0, 1.0] and np.allclose(disc.feedback_t, [4.0, 6.0, 8.0])
    assert cont.feedback_value.tolist() == pytest.approx([0.7]) and len(ds.segments("observation")) == 1
    q = queue.Queue()
    learn_job(q, str(ds.root), "apple", "tiny", str(tmp_path / "apple.pt"))
    msgs = [q.get() for _ in range(q.qsize())]
    assert msgs[-1][0] == "done" and msgs[-1][1]["variant"] == "discrete", msgs[-3:]
    pol = load_policy(tmp_path / "apple.pt")
    assert isinstance(pol, FeedbackPolicy) and np.allclose(pol.library, disc.meta["library"])


def test_apple_refuses_feedback_on_a_policy_that_never_changed_its_parameters(tmp_path):
    import queue

    from appl.ui.jobs import learn_job
    from appl.ui.session import Session

    s = Session("gen:seed=0", tmp_path / "ds.appldata", root=tmp_path)  # the default planner: one fixed set
    s.handle({"type": "start", "mode": "auto"})
    _steps(s, 80)
    s.handle({"type": "feedback", "value": 1})
    _steps(s, 20)
    s.handle({"type": "stop"})
    assert np.all(InteractionDataset(s.ds.root).segments("feedback")[0].arm == -1)
    q = queue.Queue()
    learn_job(q, str(s.ds.root), "apple", "tiny", str(tmp_path / "apple.pt"))
    msgs = [q.get() for _ in range(q.qsize())]
    assert msgs[-1][0] == "error" and "never changed" in msgs[-1][1], msgs[-1]
    assert not (tmp_path / "apple.pt").exists()
