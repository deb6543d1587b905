"""tools/rewrite_imports.py: the old flat autopilot names become the rooms' names, once.

The other branches run it after merging the rooms, so it must rewrite every form the tree uses
(imports, `-m` strings, dotted prose, file paths) and change nothing the second time.
"""
import importlib.util
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("rewrite_imports", ROOT / "tools" / "rewrite_imports.py")
rewrite_imports = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rewrite_imports)
REWRITER = rewrite_imports.Rewriter(rewrite_imports.load_moves())

CASES = [
    ("from autopilot.vehicle import Vehicle, default_inner_loop_factory",
     "from autopilot.vehicle.vehicle import Vehicle, default_inner_loop_factory"),
    ("from autopilot.vehicle import navigator, commander", "from autopilot.vehicle import navigator, commander"),
    ("import autopilot.vehicle", "import autopilot.vehicle.vehicle"),
    ("from autopilot import frames", "from autopilot import frames"),
    ("from autopilot import lmi_design as L", "from autopilot.control import lmi_design as L"),
    ("    from autopilot import lmi_design", "    from autopilot.control import lmi_design"),
    ("from autopilot import fc_process, frames  # noqa",
     "from autopilot.shells import fc_process  # noqa\nfrom autopilot import frames  # noqa"),
    ('cmd = [sys.executable, "-m", "autopilot.fc_process"]',
     'cmd = [sys.executable, "-m", "autopilot.shells.fc_process"]'),
    ("`autopilot.vehicle.Vehicle`, autopilot.mavlink_endpoint.poll, autopilot.mavlink.dialect",
     "`autopilot.vehicle.vehicle.Vehicle`, autopilot.shells.mavlink_endpoint.poll, autopilot.mavlink.dialect"),
    ("the room autopilot.vehicle", "the room autopilot.vehicle"),
    ("autopilot/fc_process.py autopilot/designs/x.npz autopilot/vehicle.py autopilot/frames.py",
     "autopilot/shells/fc_process.py autopilot/control/designs/x.npz autopilot/vehicle/vehicle.py autopilot/frames.py"),
    ('autopilot = "autopilot.fc_process:main"', 'autopilot = "autopilot.shells.fc_process:main"'),
]


@pytest.mark.parametrize("old, new", CASES)
def test_rewrites_once(old, new):
    assert REWRITER.rewrite(old) == new
    assert REWRITER.rewrite(new) == new


def test_every_moved_module_exists_and_the_tree_is_rewritten():
    """Each new name of the table is a module (or the designs folder) of the tree, and a second
    run over the tracked files changes nothing."""
    for old, new in rewrite_imports.load_moves().items():
        path = ROOT / new.replace(".", "/")
        assert path.with_suffix(".py").is_file() or path.is_dir(), new
        assert not (ROOT / old.replace(".", "/")).with_suffix(".py").exists(), old
    files = subprocess.run(["git", "ls-files", "autopilot", "sitl", "gcs_tools", "quadwire", "tests", "bench",
                            "docs", "*.md", "pyproject.toml"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    for name in files:
        if name.endswith(".npz") or name == "tests/test_rewrite_imports.py":
            continue
        try:
            text = (ROOT / name).read_text()
        except UnicodeDecodeError:
            continue      # figures
        assert REWRITER.rewrite(text) == text, name
