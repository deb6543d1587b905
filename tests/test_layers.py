"""The house rules, checked: one-way layers (import-linter contracts in pyproject.toml) and
the lint rule set (ruff, same file). A back-arrow or a lint finding fails the suite."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*argv):
    return subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_import_contracts_hold():
    out = _run(str(Path(sys.executable).with_name("lint-imports")), "--no-cache")
    assert out.returncode == 0, out.stdout + out.stderr
    kept = re.search(r"Contracts: (\d+) kept, (\d+) broken", out.stdout)
    assert kept and int(kept.group(1)) >= 3 and int(kept.group(2)) == 0, out.stdout


def test_a_back_arrow_breaks_a_contract(tmp_path):
    """The contracts can fail: a copy of the tree in which the plant imports the autopilot."""
    import shutil
    for pkg in ("quadwire", "sitl", "autopilot", "gcs_tools"):
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.npz"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    ground = tmp_path / "sitl" / "ground.py"
    ground.write_text(ground.read_text() + "\nfrom autopilot import frames  # noqa: E402,F401\n")
    out = subprocess.run([str(Path(sys.executable).with_name("lint-imports")), "--no-cache"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300, env={"PYTHONPATH": str(tmp_path), "PATH": ""})
    assert out.returncode != 0
    assert "The simulator imports nothing of ours but the wire contract BROKEN" in out.stdout, out.stdout
    assert "sitl.ground -> autopilot.frames" in out.stdout, out.stdout


@pytest.mark.parametrize("tree", ["quadwire", "sitl", "autopilot", "gcs_tools", "tests", "bench"])
def test_ruff_finds_nothing(tree):
    out = _run(sys.executable, "-m", "ruff", "check", "--no-cache", tree)
    assert out.returncode == 0, out.stdout + out.stderr
