"""A fresh clone's first flights with and without `gcs warmup`, wall and CPU seconds.

    python bench/warmup.py            # HEAD of this tree, cloned twice into a temporary folder

Two clones of HEAD (numba's cache empty in both). In the first, two first flights start side by
side, as the test suite's two workers did: each a fresh interpreter flying the vehicle of
`tests/helpers/mavlink_helpers.Driver` (EKF-LQR, sensors, take-off to 5 m and hover), so each
compiles what it needs. In the second, `python -m gcs_tools.warmup` first (its jobs on every
core), then the same two flights side by side, which only load the cache. Printed: the wall
time of each phase and the CPU seconds of the processes (user + system), and the ratio of the
wall times. The host's load moves both alike only roughly: read the CPU seconds too.
"""
from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
FLIGHT = """
import sys
sys.path.insert(0, 'tests/helpers')
from mavlink_helpers import Driver, hover
d = Driver()
hover(d, 5.0)
"""


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _clone(parent: Path, name: str) -> Path:
    tree = parent / name
    subprocess.run(["git", "clone", "-q", str(HERE), str(tree)], check=True)
    return tree


def _timed(tree: Path, commands: list[list[str]]) -> tuple[float, float]:
    """Run `commands` side by side in `tree`; (wall, CPU) seconds."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONUNBUFFERED="1")
    cpu0, t0 = _cpu(), time.perf_counter()
    procs = [subprocess.Popen(c, cwd=tree, env=env, stdout=subprocess.DEVNULL) for c in commands]
    for p in procs:
        if p.wait() != 0:
            raise SystemExit(f"{p.args} failed ({p.returncode})")
    return time.perf_counter() - t0, _cpu() - cpu0


def main() -> int:
    flights = [[sys.executable, "-c", FLIGHT]] * 2
    with tempfile.TemporaryDirectory(prefix="qp-warmup-") as tmp:
        cold = _clone(Path(tmp), "cold")
        wall_cold, cpu_cold = _timed(cold, flights)
        print(f"two first flights side by side, no warm-up: {wall_cold:6.1f} s wall, {cpu_cold:6.1f} s CPU",
              flush=True)
        warm = _clone(Path(tmp), "warm")
        wall_w, cpu_w = _timed(warm, [[sys.executable, "-m", "gcs_tools.warmup"]])
        print(f"gcs warmup (every job, every core):          {wall_w:6.1f} s wall, {cpu_w:6.1f} s CPU", flush=True)
        wall_f, cpu_f = _timed(warm, flights)
        print(f"then the two first flights side by side:     {wall_f:6.1f} s wall, {cpu_f:6.1f} s CPU", flush=True)
        print(f"flights after the warm-up / without it: {wall_f / wall_cold:.3f} wall, "
              f"{cpu_f / cpu_cold:.3f} CPU; warm-up + flights / without: "
              f"{(wall_w + wall_f) / wall_cold:.3f} wall", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
