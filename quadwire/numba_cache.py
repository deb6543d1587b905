"""numba's on-disk cache, keyed by the whole source tree.

numba checks a cached kernel only against the file the kernel is defined in. A kernel that
reads a constant or calls a kernel of another module (the wire layout of `quadwire.wire`,
the plant's environment kernels) keeps the old machine code after that other module changes:
after an update the split autopilot refused every sample ("SAMPLE refused") until the cache
files were deleted by hand. So the cache lives in a folder named after the numba version and
the size and modification time of every source file of the four packages: any change to any
of them starts a fresh cache (compiled once, ~1 min), and no run ever loads stale code.

``NUMBA_CACHE_DIR`` set by the user wins. Only the newest `KEEP` folders are kept.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

PACKAGES = ("quadwire", "sitl", "autopilot", "gcs_tools")
KEEP = 3


def source_key(root: Path, packages=PACKAGES, numba_version: str = "") -> str:
    """A 16-hex-digit key of the ``*.py`` files under `root`/<package> (path, size, mtime)."""
    h = hashlib.sha256(numba_version.encode())
    for package in packages:
        base = root / package
        if not base.is_dir():
            continue
        for dirpath, dirnames, filenames in os.walk(base):
            dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
            for name in sorted(filenames):
                if name.endswith(".py"):
                    st = os.stat(os.path.join(dirpath, name))
                    rel = os.path.relpath(os.path.join(dirpath, name), root)
                    h.update(f"{rel}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def _numba_version() -> str:
    """numba's installed copy (its path and modification time): a reinstall or upgrade changes
    it. Found without importing numba (importlib.metadata costs ~0.1 s here)."""
    import importlib.util
    spec = importlib.util.find_spec("numba")
    if spec is None or spec.origin is None:
        return ""
    return f"{spec.origin}\0{os.stat(spec.origin).st_mtime_ns}"


def cache_root() -> Path:
    """Where the keyed folders live: $XDG_CACHE_HOME/quadpilot/numba (~/.cache/...)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "quadpilot" / "numba"


def configure() -> None:
    """Set ``NUMBA_CACHE_DIR`` for this process and its children, unless the user set it.

    Must run before numba is imported (numba reads the variable then); every package of ours
    imports `quadwire` first, whose ``__init__`` calls this.
    """
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    root = Path(__file__).resolve().parent.parent
    folder = cache_root() / source_key(root, numba_version=_numba_version())
    try:
        fresh = not folder.is_dir()
        folder.mkdir(parents=True, exist_ok=True)
        if fresh:
            _prune(folder.parent)
    except OSError:
        return   # no writable home: numba's default (next to the sources)
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    if "numba" in sys.modules:   # imported before us: numba's locator reads its config per kernel
        sys.modules["numba"].config.CACHE_DIR = str(folder)


def _prune(parent: Path) -> None:
    """Remove all but the newest `KEEP` cache folders."""
    folders = sorted((p for p in parent.iterdir() if p.is_dir()), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in folders[KEEP:]:
        shutil.rmtree(old, ignore_errors=True)
