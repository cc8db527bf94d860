"""Keyboard teleoperation in the terminal: drive the simulated Jackal yourself and record a demonstration or an
intervention segment (`appl record`).

Keys: w / s = faster / slower (steps of 0.1 m/s), a / d = turn left / right (steps of 0.3 rad/s), space = stop,
x = straighten, q = finish. The simulation runs in real time (or `speed` x real time) at the controller rate; a
status line shows time, speed, distance to the goal and the nearest obstacle.
"""

from __future__ import annotations

import os
import select
import sys
import time
from collections.abc import Iterator

import numpy as np

from appl.datasets.interaction import Segment, SegmentRecorder
from appl.episode.runner import EpisodeConfig, Simulation
from appl.humans.record import record_tick
from appl.world.world import World


class KeyboardDriver:
    """Turns key presses into a (v, w) command that holds until changed."""

    def __init__(self, max_v: float = 2.0, max_w: float = 2.0):
        self.v = 0.0
        self.w = 0.0
        self.max_v = max_v
        self.max_w = max_w
        self.quit = False

    def key(self, k: str) -> None:
        if k == "w":
            self.v = min(self.v + 0.1, self.max_v)
        elif k == "s":
            self.v = max(self.v - 0.1, -0.5)
        elif k == "a":
            self.w = min(self.w + 0.3, self.max_w)
        elif k == "d":
            self.w = max(self.w - 0.3, -self.max_w)
        elif k == " ":
            self.v = self.w = 0.0
        elif k == "x":
            self.w = 0.0
        elif k == "q":
            self.quit = True


def fd_keys(fd: int) -> Iterator[str]:
    """Non-blocking key presses from file descriptor `fd`: each step yields every key waiting ('' when none),
    so a burst ("wwwww") is read at once. Reading the descriptor itself (not a buffered file object) matters:
    select() sees only what the descriptor still holds, not what a Python buffer has already taken from it.
    The end of the input ends the iterator."""
    while True:
        ready, _, _ = select.select([fd], [], [], 0)
        if not ready:
            yield ""
            continue
        data = os.read(fd, 4096)
        if not data:
            return
        yield data.decode("utf-8", errors="ignore")


def terminal_keys() -> Iterator[str]:
    """Non-blocking key presses from the terminal (cbreak mode), '' when none is pending (see fd_keys)."""
    import termios
    import tty

    fd = sys.stdin.fileno()
    old = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        yield from fd_keys(fd)
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


def drive_with_keys(world: World, keys: Iterator[str], kind: str = "demonstration", seed: int = 0,
                    config: EpisodeConfig | None = None, speed: float = 1.0, status=None,
                    realtime: bool = True) -> tuple[Segment, str]:
    """Run the simulation with a keyboard driver until the goal, a collision, the time limit or 'q'."""
    cfg = config or EpisodeConfig()
    sim = Simulation(world, seed, cfg)
    drv = KeyboardDriver()
    meta = {"world": world.name, "seed": seed, "nav_bounds": list(world.bounds), "driver": "keyboard"}
    if kind == "intervention":
        meta["type"] = "A"
    rec = SegmentRecorder(kind, meta)
    wall0 = time.perf_counter()
    while not sim.done and not drv.quit:
        for _ in range(8):  # drain pending keys: each item may hold several (a burst)
            k = next(keys, "q")
            if not k:
                break
            for ch in k:
                drv.key(ch)
        if drv.quit:
            break
        t = sim.t
        scan, pose, vel = record_tick(sim, rec, world.goal, lambda *_: (drv.v, drv.w))
        if status:
            d = float(np.hypot(*(np.array(world.goal) - pose[:2])))
            status(f"\rt {t:6.1f} s  v {vel[0]:5.2f} m/s  w {vel[1]:5.2f} rad/s  goal {d:5.1f} m  "
                   f"nearest {float(np.min(scan)):4.2f} m   ")
        if realtime:
            lag = wall0 + sim.t / speed - time.perf_counter()
            if lag > 0:
                time.sleep(lag)
    seg = rec.segment()
    outcome = sim.outcome or "stopped"
    seg.meta.update(outcome=outcome, time=sim.t)
    return seg, outcome
