"""`appl record`: keyboard bursts are read at once; the teleop driver honours --kind."""

from __future__ import annotations

import os

import numpy as np

from appl.cli import main
from appl.datasets.interaction import InteractionDataset
from appl.world.courses import make_course


def test_a_burst_of_keys_is_read_in_one_tick():
    from appl.humans.keyboard import drive_with_keys, fd_keys

    read_end, write_end = os.pipe()
    try:
        os.write(write_end, b"wwwww")  # five presses arrive together, like a held key or a fast typist
        keys = fd_keys(read_end)
        assert next(keys) == "wwwww" and next(keys) == ""
        os.write(write_end, b"wwwwwa")

        def session():
            for _ in range(30):
                yield next(keys)
            yield "q"

        seg, outcome = drive_with_keys(make_course(["open"], seed=0), session(), seed=0, realtime=False)
        assert outcome == "stopped" and len(seg) > 20
        assert np.allclose(seg.action[0], [0.5, 0.3])  # every press of the burst counts from the first tick
        os.close(write_end)
        write_end = -1
        assert list(fd_keys(read_end)) == []  # the end of the input ends the keys
    finally:
        os.close(read_end)
        if write_end >= 0:
            os.close(write_end)


def test_teleop_records_an_intervention_when_asked(tmp_path):
    out = tmp_path / "d.appldata"
    argv = ["record", "course:open+corridor", "--driver", "teleop", "--kind", "intervention", "--out", str(out)]
    assert main(argv) == 0
    seg = InteractionDataset(out).segment(0)
    assert seg.kind == "intervention" and seg.meta["type"] == "A" and seg.meta["driver"] == "teleop"
