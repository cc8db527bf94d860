"""A script read from stdin cannot start spawned workers: the evaluation runs in process instead of hanging."""

import subprocess
import sys

SCRIPT = """
import warnings
from appl.policies.registry import fixed_spec
from appl.eval.runner import evaluate
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    run = evaluate([fixed_spec("default")], "applr-paper", worlds_spec="gen:0-1", trials=1, workers=2,
                   out_dir=OUT, progress=False)
print(sum(1 for _ in open(run / "rows.csv")) - 1, any("stdin" in str(w.message) for w in caught))
"""


def test_stdin_script_evaluates_in_process(tmp_path):
    src = SCRIPT.replace("OUT", repr(str(tmp_path / "run")))
    out = subprocess.run([sys.executable, "-"], input=src, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["2", "True"]
