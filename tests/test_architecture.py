"""The layer contract of pyproject.toml ([tool.importlinter]): no module imports from a layer above its own."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("importlinter")


def _lint(config: Path) -> subprocess.CompletedProcess:
    code = ("import sys; from importlinter.cli import lint_imports; "
            f"sys.exit(lint_imports(config_filename={str(config)!r}, no_cache=True))")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)


def test_the_package_keeps_its_layers():
    out = _lint(ROOT / "pyproject.toml")
    assert out.returncode == 0, out.stdout + out.stderr


def test_an_upward_import_breaks_the_contract(tmp_path):
    # the same check with two layers swapped: the simulation loop imports the policies, so putting the policies
    # above it must be reported as broken (the checker can fail)
    text = (ROOT / "pyproject.toml").read_text()
    assert '  "appl.episode",\n  "appl.policies",\n' in text
    swapped = text.replace('  "appl.episode",\n  "appl.policies",\n', '  "appl.policies",\n  "appl.episode",\n')
    cfg = tmp_path / "pyproject.toml"
    cfg.write_text(swapped)
    out = _lint(cfg)
    assert out.returncode != 0 and "BROKEN" in out.stdout and "appl.episode" in out.stdout, out.stdout
