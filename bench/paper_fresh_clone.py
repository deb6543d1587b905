"""`gcs paper --json` on a fresh clone: its wall and CPU time, and that it tunes nothing.

    python bench/paper_fresh_clone.py [--jobs N] [--scheduler ADDRESS] [--rev HEAD] [--against REV] [--rounds N]

Clones this checkout (`git clone`, so no numba cache comes along; HOME is a fresh folder, so
no user tuning cache either, matplotlib's font cache kept) into a temporary folder, runs `gcs paper --json` there and
prints the wall time, the CPU time of it and its worker processes, the machine's load before and
after, whether any tuning ran and whether the JSON equals a second, warm run's. Target (issue
23): <= 20 s wall on a quiet 2-core machine, no tuning run.

`--against REV` measures another commit in turns with `--rev` (`--rounds` each, a fresh clone
every time: on a shared machine the load changes between runs), says whether both print the
same JSON, and ends with the best fresh and warm wall time of each and their ratio.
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


def measure(rev: str, extra: list[str]) -> dict:
    """One fresh-clone run of `rev` and a warm one in the same clone: their figures and JSON."""
    with tempfile.TemporaryDirectory() as tmp:
        clone, home = Path(tmp) / "clone", Path(tmp) / "home"
        home.mkdir()
        sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", rev], check=True, capture_output=True,
                             text=True).stdout.strip()  # of this checkout (committed work only)
        subprocess.run(["git", "clone", "-q", "--no-checkout", str(ROOT), str(clone)], check=True)
        subprocess.run(["git", "-C", str(clone), "checkout", "-q", sha], check=True)
        load0 = os.getloadavg()
        wall, cpu, out, err = run_paper(clone, home, extra)
        load1 = os.getloadavg()
        warm_wall, warm_cpu, warm_out, _ = run_paper(clone, home, extra)
    return {"rev": rev, "sha": sha[:10], "load": (load0[0], load1[0]), "wall": wall, "cpu": cpu,
            "tuned": "tuning outer gains" in err, "warm_wall": warm_wall, "warm_cpu": warm_cpu,
            "json": json.loads(out), "same": json.loads(out) == json.loads(warm_out)}


def report(m: dict) -> None:
    print(f"{m['rev']} ({m['sha']}): load average before {m['load'][0]:.2f}, after {m['load'][1]:.2f} "
          f"on {os.cpu_count()} cores")
    print(f"  fresh clone: gcs paper --json {m['wall']:.1f} s wall, {m['cpu']:.1f} s CPU (with its workers); "
          f"{'TUNED (the shipped cache missed)' if m['tuned'] else 'no tuning run'}; "
          f"{'meets' if m['wall'] <= 20.0 else 'MISSES'} the 20 s target")
    print(f"  warm (numba cache): {m['warm_wall']:.1f} s wall, {m['warm_cpu']:.1f} s CPU; same JSON: {m['same']}",
          flush=True)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--scheduler", default=None)
    parser.add_argument("--rev", default="HEAD", help="the commit to clone")
    parser.add_argument("--against", default=None, help="another commit, measured in turns with --rev")
    parser.add_argument("--rounds", type=int, default=1, help="runs of each commit (in turns with --against)")
    args = parser.parse_args(argv)
    extra = ["--jobs", str(args.jobs)] if args.jobs else []
    extra += ["--scheduler", args.scheduler] if args.scheduler else []
    revs = [args.rev] + ([args.against] if args.against else [])
    runs = {rev: [] for rev in revs}
    for _ in range(max(1, args.rounds)):
        for rev in revs:
            m = measure(rev, extra)
            runs[rev].append(m)
            report(m)
    if args.against:
        a, b = runs[args.rev], runs[args.against]
        print(f"same JSON from both: {all(m['json'] == b[0]['json'] for m in a + b)}")
        for key, what in (("wall", "fresh"), ("warm_wall", "warm")):
            best_a, best_b = min(m[key] for m in a), min(m[key] for m in b)
            print(f"best {what} wall: {args.rev} {best_a:.1f} s, {args.against} {best_b:.1f} s "
                  f"(ratio {best_b / best_a:.2f})")


if __name__ == "__main__":
    main()
