"""`gcs paper --json` on a fresh clone: its wall and CPU time, and that it tunes nothing.

    python bench/paper_fresh_clone.py [--jobs N] [--scheduler ADDRESS] [--rev HEAD]

Clones this checkout (`git clone`, so no numba cache comes along; HOME is a fresh folder, so
no user tuning cache either, matplotlib's font cache kept) into a temporary folder, runs `gcs paper --json` there and
prints the wall time, the CPU time of it and its worker processes, the machine's load before and
after, whether any tuning ran and whether the JSON equals a second, warm run's. Target (issue
23): <= 20 s wall on a quiet 2-core machine, no tuning run.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_paper(clone: Path, home: Path, extra: list[str]) -> tuple[float, float, str, str]:
    """(wall [s], CPU of it and its children [s], stdout, stderr) of one `gcs paper --json`."""
    env = dict(os.environ, PYTHONPATH=str(clone), HOME=str(home))
    fonts = Path.home() / ".cache" / "matplotlib"  # a user's own font cache (not the clone's business)
    if fonts.is_dir():
        env.setdefault("MPLCONFIGDIR", str(fonts))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "paper", "--json", *extra], cwd=clone, env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"gcs paper failed:\n{proc.stderr[-3000:]}")
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return wall, cpu, proc.stdout, proc.stderr


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--scheduler", default=None)
    parser.add_argument("--rev", default="HEAD", help="the commit to clone")
    args = parser.parse_args(argv)
    extra = ["--jobs", str(args.jobs)] if args.jobs else []
    extra += ["--scheduler", args.scheduler] if args.scheduler else []
    with tempfile.TemporaryDirectory() as tmp:
        clone, home = Path(tmp) / "clone", Path(tmp) / "home"
        home.mkdir()
        sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", args.rev], check=True, capture_output=True,
                             text=True).stdout.strip()  # of this checkout (committed work only)
        subprocess.run(["git", "clone", "-q", "--no-checkout", str(ROOT), str(clone)], check=True)
        subprocess.run(["git", "-C", str(clone), "checkout", "-q", sha], check=True)
        load0 = os.getloadavg()
        wall, cpu, out, err = run_paper(clone, home, extra)
        load1 = os.getloadavg()
        warm_wall, warm_cpu, warm_out, _ = run_paper(clone, home, extra)
    tuned = "tuning outer gains" in err
    print(f"load average before {load0[0]:.2f}, after {load1[0]:.2f} on {os.cpu_count()} cores")
    print(f"fresh clone: gcs paper --json {wall:.1f} s wall, {cpu:.1f} s CPU (with its workers); "
          f"{'TUNED (the shipped cache missed)' if tuned else 'no tuning run'}; "
          f"{'meets' if wall <= 20.0 else 'MISSES'} the 20 s target")
    print(f"warm (numba cache): {warm_wall:.1f} s wall, {warm_cpu:.1f} s CPU; same JSON: "
          f"{json.loads(out) == json.loads(warm_out)}")


if __name__ == "__main__":
    main()
