"""CHAMP segmentation recovers the changepoints of a synthetic piecewise signal."""

import numpy as np
import pytest

from appl.learners.champ import ChampParams, _sor, champ


def test_recovers_changepoints_of_a_piecewise_signal():
    rng = np.random.default_rng(0)
    cps = [0, 60, 140, 200, 290]
    levels = [(0.0, 0.1), (1.0, 0.1), (1.0, 0.6), (-0.5, 0.2)]
    y = np.concatenate([rng.normal(m, s, (b - a, 2)) for (a, b), (m, s) in zip(zip(cps[:-1], cps[1:]), levels)])
    segs = champ(y, ChampParams(len_mean=70, len_sigma=40, min_seg_len=10, max_particles=60, resamp_particles=40))
    found = [s.start for s in segs[1:]]
    assert len(segs) == 4, [(s.start, s.end) for s in segs]
    for true, got in zip(cps[1:-1], found):
        assert abs(true - got) <= 4
    assert segs[0].start == 0 and segs[-1].end == len(y) - 1
    assert segs[1].mean == pytest.approx([1.0, 1.0], abs=0.1)


def test_model_selection_between_classes():
    rng = np.random.default_rng(1)
    y = np.concatenate([rng.normal(0, 0.2, 80), rng.normal(0, 1.0, 80)])
    segs = champ(y, ChampParams(len_mean=80, len_sigma=30, min_seg_len=10, models=("gauss", "gauss0")))
    assert len(segs) == 2 and abs(segs[1].start - 80) <= 6


def test_stratified_optimal_resampling_keeps_the_heavy_particles():
    rng = np.random.default_rng(0)
    logw = np.log(np.array([0.5, 0.3] + [0.2 / 98] * 98))
    keep = _sor(logw, 10, rng)
    assert 0 in keep and 1 in keep and 8 <= len(keep) <= 12


def test_bad_signals_are_rejected():
    with pytest.raises(ValueError, match="NaN"):
        champ(np.array([0.0, np.nan, 1.0, 2.0]))
    with pytest.raises(ValueError, match="at least"):
        champ(np.array([1.0]), ChampParams(min_seg_len=2))


def test_ruptures_option_recovers_the_same_changepoints():
    pytest.importorskip("ruptures")
    from appl.learners.champ import segment_ruptures

    rng = np.random.default_rng(0)
    cps = [0, 60, 140, 200, 290]
    levels = [(0.0, 0.1), (1.0, 0.1), (1.0, 0.6), (-0.5, 0.2)]
    y = np.concatenate([rng.normal(m, s, (b - a, 2)) for (a, b), (m, s) in zip(zip(cps[:-1], cps[1:]), levels)])
    spans = segment_ruptures(y, min_size=10)
    assert len(spans) == 4 and spans[0][0] == 0 and spans[-1][1] == len(y) - 1
    for true, (start, _) in zip(cps[1:-1], spans[1:]):
        assert abs(true - start) <= 5
