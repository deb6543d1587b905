"""numba's cache folder is keyed by the whole source tree (quadwire.numba_cache): a change to
any module, not only the one a kernel is defined in, gives a fresh folder."""
import os
import subprocess
import sys
from pathlib import Path

from quadwire import numba_cache


def _tree(root: Path) -> Path:
    for rel in ("quadwire/wire.py", "sitl/plant.py", "autopilot/control/inner_loop.py"):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text("X = 1\n")
    (root / "sitl/__pycache__").mkdir()
    return root


def test_the_key_changes_with_any_module_and_only_then(tmp_path):
    root = _tree(tmp_path)
    key = numba_cache.source_key(root)
    assert len(key) == 16 and numba_cache.source_key(root) == key
    (root / "sitl/__pycache__/plant.cpython-311.nbi").write_bytes(b"cache")   # caches do not count
    assert numba_cache.source_key(root) == key
    wire = root / "quadwire/wire.py"
    wire.write_text("X = 22\n")            # another module than the kernel's: a new key
    changed = numba_cache.source_key(root)
    assert changed != key
    os.utime(wire, ns=(1, 1))
    assert numba_cache.source_key(root) not in (key, changed)
    assert numba_cache.source_key(root, numba_version="0.68.1") != numba_cache.source_key(root)


def _cache_dir(env: dict) -> str:
    code = "import autopilot, os, numba; print(os.environ['NUMBA_CACHE_DIR'], numba.config.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_every_process_of_the_tree_uses_its_keyed_folder_and_a_users_setting_wins(tmp_path):
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path))
    env.pop("NUMBA_CACHE_DIR", None)
    ours, numbas = _cache_dir(env)
    assert ours == numbas
    assert Path(ours).parent == tmp_path / "quadpilot" / "numba" and Path(ours).is_dir()
    assert _cache_dir(env)[0] == ours       # the same tree: the same folder
    mine = str(tmp_path / "mine")
    assert _cache_dir(dict(env, NUMBA_CACHE_DIR=mine)) == [mine, mine]


def test_only_the_newest_folders_are_kept(tmp_path):
    for i in range(5):
        (tmp_path / f"k{i}").mkdir()
        os.utime(tmp_path / f"k{i}", (i, i))
    numba_cache._prune(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k2", "k3", "k4"]
