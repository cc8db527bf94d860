"""`appl ui` in a real browser (Debian's chromium driven by Playwright): a scripted person drives a
demonstration, takes over once, gives feedback, learns, deploys and watches the new policy; plus garbage and
oversized messages, a dropped connection, a killed server and two tabs. Prints the frame rate, the input-to-motion
latency and the real-time factor it measured.

Skipped when playwright or chromium is missing, unless APPL_REQUIRE_BROWSER=1 (CI sets it): then that fails."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest
from ui_harness import browser_missing, chromium, frame, health, median, open_page, ui_server, wait_for

from appl.datasets.interaction import InteractionDataset

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("browser")]  # one browser test at a time (their figures)
_why = browser_missing()
if _why:
    if os.environ.get("APPL_REQUIRE_BROWSER") == "1":
        raise RuntimeError(f"APPL_REQUIRE_BROWSER=1 but {_why}")
    pytest.skip(_why, allow_module_level=True)


@pytest.fixture(scope="module")
def browser():
    with chromium() as b:
        yield b


@pytest.fixture(autouse=True)
def _close_pages(browser):
    """Close each test's pages: an open page keeps rendering (and reconnecting) and takes CPU from what follows."""
    yield
    for context in browser.contexts:
        context.close()


def hold(page, key: str, seconds: float) -> None:
    page.keyboard.down(key)
    page.wait_for_timeout(int(seconds * 1000))
    page.keyboard.up(key)


def wait_mode(page, mode: str, timeout: float = 10.0) -> None:
    wait_for(page, f"window.appl.S.frame && window.appl.S.frame.mode === {json.dumps(mode)}", timeout, f"mode {mode}")


def wait_sim(page, seconds: float, timeout: float = 30.0) -> None:
    t0 = frame(page)["t"]
    wait_for(page, f"window.appl.S.frame.t >= {t0 + seconds}", timeout, f"{seconds} s of simulated time")


def test_the_whole_loop_in_chromium(tmp_path, browser):
    """Drive, take over, give feedback, learn (APPLD, APPLI; one cancelled), deploy, compare: the saved data and
    the page agree."""
    shot = os.environ.get("APPL_UI_SCREENSHOT")
    with ui_server(tmp_path, "gen:seed=0", ("--time-limit", "40")) as (url, _):
        page = open_page(browser, url)
        assert page.inner_text("#worldname") == "gen:0"
        # the world picker: a course from the list
        page.select_option("#picks", "course:appld")
        wait_for(page, "window.appl.S.world && window.appl.S.world.name === 'course:appld'", 20, "the new world")
        # 1. a demonstration with the keyboard; latency from key press (standing still) to motion in the page
        page.evaluate("() => { const s = document.querySelector('#vmax'); s.value = '0.5'; }")
        page.click("#drive")
        wait_mode(page, "drive")
        for _ in range(5):
            hold(page, "w", 0.5)
            wait_for(page, "Math.abs(window.appl.S.frame.vel[0]) < 0.02", 5, "the robot to stop")
        page.keyboard.down("w")
        wait_sim(page, 3.0)
        hold(page, "a", 0.3)
        hold(page, "d", 0.3)
        wait_sim(page, 2.0)
        page.keyboard.up("w")
        lat = page.evaluate("window.appl.stats.latencies")
        assert len(lat) >= 5, lat
        page.click("#stop")
        wait_mode(page, "idle")
        wait_for(page, "document.querySelector('#dataset').textContent.includes('1 demonstration')", 10)
        # 2. the policy drives; take over (Type B, rewind 2 s), drive through, hand back; thumbs and the slider
        page.click("#watch")
        wait_mode(page, "auto")
        wait_sim(page, 4.0)
        # the figures, while the policy drives at 1x: frames drawn and data frames received per second (2 s)
        view_fps = page.evaluate("({draw: window.appl.stats.drawFps, data: window.appl.stats.fps})")
        rtf = frame(page)["stats"]["rtf"]
        page.keyboard.press("+")
        wait_sim(page, 0.5)
        page.keyboard.press("2")
        wait_mode(page, "takeover")
        wait_for(page, "document.querySelector('#rec').textContent.includes('type B')", 5, "the takeover shown")
        hold(page, "w", 2.0)
        page.keyboard.press("h")
        wait_mode(page, "auto")
        wait_sim(page, 1.0)
        page.keyboard.press("-")
        page.evaluate("() => { const s = document.querySelector('#score'); s.value = '0.7';"
                      " s.dispatchEvent(new Event('change')); }")
        wait_for(page, "window.appl.S.frame.feedback.scores === 1 && window.appl.S.frame.feedback.down === 1", 5)
        wait_sim(page, 1.0)
        page.click("#stop")
        wait_mode(page, "idle")
        # what was saved, read with the library the learners use
        ds = InteractionDataset(tmp_path / "ds.appldata")
        kinds = [e["kind"] for e in ds.index["segments"]]
        assert kinds.count("demonstration") == 1 and kinds.count("intervention") == 1, kinds
        demo = ds.segments("demonstration")[0]
        assert len(demo) >= 100 and demo.meta["driver"] == "browser" and demo.meta["world"] == "course:appld"
        assert demo.action[:, 0].max() > 0.45 and demo.action[:, 1].max() > 1.0 and demo.action[:, 1].min() < -1.0
        assert demo.scan.shape[1] == 720 and len(demo.plan(len(demo) - 1)) > 0
        iv = ds.segments("intervention")[0]
        assert iv.meta["type"] == "B" and iv.meta["rewind"] == 2.0 and len(iv) >= 20
        assert iv.meta["reset_t"] < iv.meta["t"] and np.all(np.diff(iv.t) > 0)
        watched = ds.segments("observation")
        fb = np.concatenate([s.feedback for s in watched])
        assert (fb == 1).sum() == 1 and (fb == -1).sum() == 1, fb
        scores = [s.meta.get("scores") for s in watched if s.meta.get("ui_feedback") and s.meta.get("scores")]
        assert scores and scores[0][0][1] == 0.7
        # the observation before the takeover ends where the robot was put back
        first_obs = next(s for s in watched if not s.meta.get("before_takeover"))
        assert first_obs.t[-1] < iv.meta["reset_t"]
        # 3. learn: one cancelled run, then APPLD and APPLI to the end (tiny budgets: seconds, not minutes)
        page.select_option("#budget", "tiny")
        page.click("#learn_appld")
        wait_for(page, "document.querySelector('#jobstate').textContent.includes('running')", 10)
        page.click("#cancel")
        wait_for(page, "document.querySelector('#jobstate').textContent.includes('cancelled')", 15)
        for learner in ("appli", "appld"):
            t_learn = time.monotonic()
            page.click(f"#learn_{learner}")
            wait_for(page, "document.querySelector('#jobstate').textContent.includes('running')", 10)
            wait_for(page, "/: (done|error)/.test(document.querySelector('#jobstate').textContent)", 240,
                     f"{learner} to finish")
            state = page.inner_text("#jobstate")
            assert "done" in state and f"{learner}-" in state, state + page.inner_text("#joblog")
            print(f"\nUI: {learner} (tiny budget) learned in {time.monotonic() - t_learn:.1f} s wall")
        assert (tmp_path / "ds.appldata" / "policies" / "appld-1.pt").exists()  # the cancelled run left no file
        # 4. deploy: the new policy drives in the view; old vs new run side by side on the same world
        page.click("#deploy")
        wait_for(page, "window.appl.S.frame.policy === 'appld-1.pt' && window.appl.S.frame.mode === 'auto'", 60)
        wait_sim(page, 3.0)
        f = frame(page)
        assert f["t"] >= 3.0 and len(page.evaluate("window.appl.S.trail")) > 20
        t_cmp = time.monotonic()
        wait_for(page, "document.querySelectorAll('#compare figcaption').length === 2", 240, "old vs new")
        print(f"\nUI: old vs new compared in {time.monotonic() - t_cmp:.1f} s more wall")
        caps = page.locator("#compare figcaption").all_inner_texts()
        assert caps[0].startswith("old: default") and caps[1].startswith("new: appld-1.pt"), caps
        assert all(c.rstrip().endswith(" s") for c in caps)
        # 5. APPLE: thumbs while the new (library) policy drives, then learn from them (tiny budget)
        page.click("#watch")  # a new trial (the deployed run may still be going: wait for the clock to restart)
        wait_for(page, "window.appl.S.frame.mode === 'auto' && window.appl.S.frame.t < 1.0", 10, "the new trial")
        wait_sim(page, 4.0)
        page.click("#up")
        wait_sim(page, 1.5)
        page.click("#down")
        wait_sim(page, 1.0)
        page.click("#stop")
        wait_mode(page, "idle")
        fbs = InteractionDataset(tmp_path / "ds.appldata").segments("feedback")
        last = fbs[-1]
        assert last.meta["feedback_type"] == "discrete" and last.meta["policy"] == "appld-1.pt", last.meta
        assert last.feedback_value.tolist() == [1.0, 0.0] and np.all(last.arm >= 0) and last.theta.shape[1] == 8
        page.click("#learn_apple")
        wait_for(page, "/apple.*: (done|error)/.test(document.querySelector('#jobstate').textContent)", 240,
                 "apple to finish")
        state = page.inner_text("#jobstate")
        assert "done" in state and "apple-" in state, state + page.inner_text("#joblog")
        assert (tmp_path / "ds.appldata" / "policies" / "apple-1.pt").exists()
        st = view_fps
        print(f"\nUI FIGURES (course:appld, 1x, chromium headless): page draws {st['draw']:.0f} fps, receives "
              f"{st['data']:.0f} frames/s; input-to-motion latency median {median(lat):.0f} ms "
              f"(max {max(lat):.0f} ms, n={len(lat)}); real-time factor {rtf:.2f}; compare: {caps}")
        # sanity bounds that hold on a loaded machine too; the figures against the targets (100 ms, 20 fps, 1x)
        # come from benchmarks/ui_figures.py
        assert median(lat) < 500, lat
        assert st["data"] >= 10 and st["draw"] >= 10 and rtf > 0.8, (st, rtf)
        if shot:
            page.screenshot(path=shot, full_page=True)
        assert page.inner_text("#errors") == ""


def test_garbage_oversized_and_flooding_messages_are_refused_in_the_page(tmp_path, browser):
    with ui_server(tmp_path, "gen:seed=1") as (url, _):
        page = open_page(browser, url)
        send = "t => window.appl.sendRaw(t)"
        page.evaluate(send, "this is not json")
        page.evaluate(send, json.dumps({"type": "teleport", "x": 1}))
        page.evaluate(send, json.dumps({"type": "drive", "v": 1e9, "w": 0}))
        page.evaluate(send, json.dumps({"type": "drive", "v": "fast", "w": 0}))
        page.evaluate(send, json.dumps({"type": "speed", "value": 100}))
        page.evaluate(send, json.dumps({"type": "world", "spec": "../../etc/passwd"}))
        page.evaluate(send, json.dumps({"type": "takeover", "kind": "A"}))  # not while idle
        page.evaluate(send, json.dumps({"type": "feedback", "value": 1, "extra": [1] * 10}))
        page.evaluate(send, "x" * 10_000)
        page.evaluate(send, "[" * 3000)
        expected = ["not valid JSON", "unknown message type", "drive.v = 1e+09 is out of range [-2, 2]",
                    "drive.v must be a number", "speed.value = 100 is out of range", "outside",
                    "take over works while the robot drives itself", "unknown field 'extra'", "message too large"]
        wait_for(page, f"window.appl.stats.errors.length >= {len(expected)}", 10, "all the refusals")
        errors = page.evaluate("window.appl.stats.errors")
        for e in expected:
            assert any(e in x for x in errors), (e, errors)
        assert page.inner_text("#errors")  # shown in the page
        # a flood: refused over the rate, the session stays up and answers
        page.evaluate("() => { for (let i = 0; i < 400; i++) window.appl.send({type: 'pause', paused: false}); }")
        wait_for(page, "window.appl.stats.errors.some(e => e.includes('too many messages'))", 10)
        # over the WebSocket limit (1 MB): the connection is closed, the page reconnects, the server lives
        page.evaluate(send, json.dumps({"type": "world", "spec": "y" * 1_000_000}))
        wait_for(page, "window.appl.stats.reconnects >= 1 && window.appl.S.connected", 15, "the reconnect")
        page.click("#watch")
        wait_mode(page, "auto")
        wait_sim(page, 1.0)
        assert health(url)["ok"]


def test_disconnect_mid_drive_stops_the_robot_and_a_killed_server_keeps_the_data(tmp_path, browser):
    with ui_server(tmp_path, "course:appld") as (url, proc):
        watcher = open_page(browser, url)
        driver = open_page(browser, url)
        driver.evaluate("() => { document.querySelector('#vmax').value = '0.6'; }")  # stays in the open region
        driver.click("#drive")
        wait_mode(driver, "drive")
        driver.keyboard.down("w")
        wait_for(watcher, "window.appl.S.frame.vel[0] > 0.5", 10, "the watching tab to see the motion")
        # the watching tab sends nothing of its own: the speed holds (a tab sending zeros would stop it)
        speeds = []
        for _ in range(10):
            watcher.wait_for_timeout(100)
            speeds.append(frame(watcher)["cmd"][0])
        # (a tab sending zeros would stop it in every sample; on a loaded machine a late drive message can miss
        # the 0.5 s hold for a sample or two)
        sends = driver.evaluate("window.appl.stats.driveSends")
        gaps = np.diff(sends) if len(sends) > 1 else np.zeros(1)
        assert sum(v > 0.55 for v in speeds) >= 7, (speeds, f"largest gaps between drive messages (ms): "
                                                    f"{np.sort(gaps)[-5:].round().tolist()}")
        # the page's connection drops while the key is held: the robot stops once the drive hold (0.5 s) expires
        driver.evaluate("() => { window.appl.S.backoff = 3000; window.appl.S.ws.close(); }")
        t_drop = time.monotonic()
        wait_for(watcher, "Math.abs(window.appl.S.frame.vel[0]) < 0.02", 5, "the robot to stop")
        stopped_after = time.monotonic() - t_drop
        assert stopped_after < 1.5, stopped_after
        # it reconnects by itself and drives again (the key is still held)
        wait_for(driver, "window.appl.S.connected && window.appl.stats.reconnects >= 1", 15, "the reconnect")
        wait_for(watcher, "window.appl.S.frame.vel[0] > 0.5", 10, "motion after the reconnect")
        wait_sim(watcher, 1.0)
        steps = frame(watcher)["rec"]["steps"]
        print(f"\nUI: dropped connection stopped the robot after {stopped_after:.2f} s; {steps} steps recorded")
        proc.send_signal(signal.SIGKILL)  # no shutdown: only the journal survives
        proc.wait(timeout=10)
        watcher.wait_for_timeout(300)
        steps = frame(watcher)["rec"]["steps"]  # the last frame the server sent: steps recorded before the kill
        driver.keyboard.up("w")
    with ui_server(tmp_path, "course:appld") as (url, _):
        ds = InteractionDataset(tmp_path / "ds.appldata")
        segs = ds.segments("demonstration")
        assert len(segs) == 1 and segs[0].meta.get("recovered") is True
        # at most the last second (20 steps at 20 Hz, +1 for the frame in flight) is lost
        assert steps - 21 <= len(segs[0]) <= steps + 1, (len(segs[0]), steps)
        print(f"UI: killed server: {len(segs[0])} of {steps} steps recovered from the journal")


def test_two_tabs_see_and_drive_the_same_session(tmp_path, browser):
    with ui_server(tmp_path, "gen:seed=2") as (url, _):
        a = open_page(browser, url)
        b = open_page(browser, url)
        a.click("#watch")
        wait_mode(b, "auto")
        wait_sim(b, 1.0)
        b.click("#up")
        wait_for(a, "window.appl.S.frame.feedback.up === 1", 5, "tab A to see tab B's thumbs up")
        b.click("#pause")
        wait_for(a, "window.appl.S.frame.paused === true", 5)
        t = frame(a)["t"]
        a.wait_for_timeout(500)
        assert frame(a)["t"] == t
        a.click("#pause")
        wait_sim(b, 0.5)
        assert health(url)["clients"] == 2


FAKE_GAMEPAD = """
window.__pad = {axes: [0, 0, 0, 0], buttons: Array.from({length: 16}, () => ({pressed: false, value: 0}))};
navigator.getGamepads = () => [{id: 'fake pad', index: 0, connected: true, axes: window.__pad.axes,
                                buttons: window.__pad.buttons}];
"""


def test_a_gamepad_drives_and_its_buttons_give_feedback(tmp_path, browser):
    """The browser's Gamepad API (a scripted pad in place of navigator.getGamepads): the left stick drives, button
    0 is a thumbs up."""
    with ui_server(tmp_path, "course:appld") as (url, _):
        page = browser.new_page()
        page.add_init_script(FAKE_GAMEPAD)
        page.goto(url)
        wait_for(page, "window.appl.S.connected && window.appl.S.frame", 30)
        assert "fake pad" in page.inner_text("#pad")
        page.click("#drive")
        wait_mode(page, "drive")
        page.evaluate("() => { window.__pad.axes[1] = -1.0; }")  # stick forward: full top speed (1 m/s)
        wait_for(page, "window.appl.S.frame.vel[0] > 0.9", 10, "the stick to drive")
        page.evaluate("() => { window.__pad.axes[1] = 0; window.__pad.axes[0] = 0.5; }")  # right, half
        wait_for(page, "window.appl.S.frame.vel[1] < -0.8 && Math.abs(window.appl.S.frame.vel[0]) < 0.05", 10)
        page.evaluate("() => { window.__pad.axes[0] = 0; window.__pad.buttons[0].pressed = true; }")
        wait_for(page, "window.appl.S.frame.feedback.up === 1", 5, "button 0 as a thumbs up")
        page.click("#stop")
        wait_mode(page, "idle")
        demo = InteractionDataset(tmp_path / "ds.appldata").segments("demonstration")[0]
        assert demo.action[:, 0].max() == pytest.approx(1.0) and demo.action[:, 1].min() == pytest.approx(-1.0)
        assert (demo.feedback == 1).sum() == 1
