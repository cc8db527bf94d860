"""`appl export FILE --onnx`: the graph gives the policy's parameters; other kinds are a one-line error."""

from pathlib import Path

import numpy as np
import pytest

ort = pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")

from appl.cli import main  # noqa: E402
from appl.policies.files import load_policy  # noqa: E402

APPLR = Path(__file__).resolve().parents[1] / "src" / "appl" / "data" / "applr.pt"


def test_onnx_export_matches_the_policy(tmp_path, capsys):
    out = tmp_path / "applr.onnx"
    assert main(["export", str(APPLR), "--onnx", str(out), "--check", "40"]) == 0
    assert "matches" in capsys.readouterr().out and out.with_suffix(".json").exists()
    pol = load_policy(APPLR)
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(1)
    scan = rng.uniform(0.1, 5.0, (3, 720))
    scan[:, :50] = np.inf  # no return
    ang = rng.uniform(-np.pi, np.pi, (3, 1))
    prev = rng.uniform(pol.space.low, pol.space.high, (3, pol.space.dim))
    got = sess.run(["theta"], {"scan": scan.astype(np.float32), "local_goal_angle": ang.astype(np.float32),
                               "prev_theta": prev.astype(np.float32)})[0]
    from appl.policies.base import MetaObservation

    for i in range(3):
        obs = MetaObservation(0.0, scan[i].astype(np.float32).astype(np.float64), np.zeros(720), np.zeros(3),
                              np.zeros(2), np.zeros(2), float(np.float32(ang[i, 0])),
                              prev[i].astype(np.float32).astype(np.float64))
        want = pol(obs)
        ints = np.array([p.integer for p in pol.space.params], dtype=float)  # a rounding tie may differ by one
        assert np.all(np.abs(got[i] - want) <= 1e-4 * (pol.space.high - pol.space.low) + ints)
        assert np.abs(got[i] - want)[ints == 0].max() <= 1e-4 * (pol.space.high - pol.space.low).max()
        assert np.all(got[i] >= pol.space.low - 1e-6) and np.all(got[i] <= pol.space.high + 1e-6)


def test_onnx_export_of_another_kind_is_one_line(tmp_path, capsys):
    from appl.nav.params import APPL_SPACE
    from appl.policies.context import appld_mlp
    from appl.policies.library import ParameterLibraryPolicy

    lib = tmp_path / "lib.pt"
    ParameterLibraryPolicy("appld", {1: APPL_SPACE.default}, appld_mlp(718, 1), APPL_SPACE).save(lib)
    assert main(["export", str(lib), "--onnx"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "covers neural policies" in err[0]
    assert not (tmp_path / "lib.onnx").exists()
