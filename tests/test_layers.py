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
    assert kept and int(kept.group(1)) >= 6 and int(kept.group(2)) == 0, out.stdout


BACK_ARROWS = [
    # (file that gets the import, the import, the contract that must break, the arrow it reports)
    ("sitl/ground.py", "from autopilot import frames", "The simulator imports nothing of ours but the wire contract",
     "sitl.ground -> autopilot.frames"),
    ("autopilot/control/inner_loop.py", "from autopilot.vehicle import commander",
     "The paper's mathematics imports no vehicle, logs, protocol, parameters or shell",
     "autopilot.control.inner_loop -> autopilot.vehicle.commander"),
    ("autopilot/mavlink/telemetry.py", "from autopilot.logs import tlog",
     "The autopilot's rooms import downwards", "autopilot.mavlink.telemetry -> autopilot.logs.tlog"),
]


@pytest.mark.parametrize("target, line, contract, arrow", BACK_ARROWS, ids=[a[0] for a in BACK_ARROWS])
def test_a_back_arrow_breaks_a_contract(tmp_path, target, line, contract, arrow):
    """The contracts can fail: a copy of the tree with one import against the layers or rooms."""
    import shutil
    for pkg in ("quadwire", "sitl", "autopilot", "gcs_tools"):
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.npz"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    source = tmp_path / target
    source.write_text(source.read_text() + f"\n{line}  # noqa: E402,F401\n")
    out = subprocess.run([str(Path(sys.executable).with_name("lint-imports")), "--no-cache"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300, env={"PYTHONPATH": str(tmp_path), "PATH": ""})
    assert out.returncode != 0
    text = " ".join(out.stdout.split())      # lint-imports wraps long contract names
    verdict = re.search(re.escape(contract) + r"[^.]*? (KEPT|BROKEN)", text)
    assert verdict and verdict.group(1) == "BROKEN", out.stdout
    assert arrow in text, out.stdout


@pytest.mark.parametrize("tree", ["quadwire", "sitl", "autopilot", "gcs_tools", "tests", "bench"])
def test_ruff_finds_nothing(tree):
    out = _run(sys.executable, "-m", "ruff", "check", "--no-cache", tree)
    assert out.returncode == 0, out.stdout + out.stderr
