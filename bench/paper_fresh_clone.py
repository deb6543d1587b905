"""`gcs paper --json` on a fresh clone: its wall and CPU time, and that it tunes nothing.

    python bench/paper_fresh_clone.py [--jobs N] [--scheduler ADDRESS] [--rev HEAD] [--against REV] [--rounds N]
                                      [--phases]

Clones this checkout (`git clone`, so no numba cache comes along; HOME is a fresh folder, so
no user tuning cache either, matplotlib's font cache kept) into a temporary folder, runs `gcs paper --json` there and
prints the wall time, the CPU time of it and its worker processes, the machine's load before and
after, whether any tuning ran and whether the JSON equals a second, warm run's. Target (issue
23): <= 20 s wall on a quiet 2-core machine, no tuning run.

`--against REV` measures another commit in turns with `--rev` (`--rounds` each, a fresh clone
every time: on a shared machine the load changes between runs), says whether both print the
same JSON, and ends with the best fresh and warm wall time of each and their ratio.

`--phases` runs each `gcs paper` through `bench/paper_phases.py` (this checkout's) and prints
where the CPU seconds went per process: numba's compilation, the flights, the flight plots (with
their two flights each), the figures, the report's process before its workers start and the rest;
the sum of the fresh runs' compilation and the PNGs' digests (the same in every run?).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import paper_phases  # noqa: E402  (this checkout's, whatever commit is measured)


def run_paper(clone: Path, home: Path, extra: list[str], trace: Path | None = None) -> tuple[float, float, str, str]:
    """(wall [s], CPU of it and its children [s], stdout, stderr) of one `gcs paper --json`
    (through `paper_phases.py`, recording into `trace`, if given)."""
    env = dict(os.environ, PYTHONPATH=str(clone), HOME=str(home))
    fonts = Path.home() / ".cache" / "matplotlib"  # a user's own font cache (not the clone's business)
    if fonts.is_dir():
        env.setdefault("MPLCONFIGDIR", str(fonts))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    program = ["-m", "gcs_tools.cli"]
    if trace is not None:
        env["QP_PAPER_TRACE"] = str(trace)
        program = [str(ROOT / "bench" / "paper_phases.py")]
    proc = subprocess.run([sys.executable, *program, "paper", "--json", *extra], cwd=clone, env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"gcs paper failed:\n{proc.stderr[-3000:]}")
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return wall, cpu, proc.stdout, proc.stderr


def measure(rev: str, extra: list[str], phases: bool = False) -> dict:
    """One fresh-clone run of `rev` and a warm one in the same clone: their figures, JSON and
    (with `phases`) the CPU split of each."""
    with tempfile.TemporaryDirectory() as tmp:
        clone, home = Path(tmp) / "clone", Path(tmp) / "home"
        home.mkdir()
        sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", rev], check=True, capture_output=True,
                             text=True).stdout.strip()  # of this checkout (committed work only)
        subprocess.run(["git", "clone", "-q", "--no-checkout", str(ROOT), str(clone)], check=True)
        subprocess.run(["git", "-C", str(clone), "checkout", "-q", sha], check=True)
        traces = [Path(tmp) / "fresh.trace", Path(tmp) / "warm.trace"] if phases else [None, None]
        load0 = os.getloadavg()
        wall, cpu, out, err = run_paper(clone, home, extra, traces[0])
        load1 = os.getloadavg()
        pngs = png_digests(clone / "out" / "paper")  # gcs paper's default --out
        pixels = pixel_digests(clone / "out" / "paper")
        warm_wall, warm_cpu, warm_out, _ = run_paper(clone, home, extra, traces[1])
        split = [paper_phases.phases(t) for t in traces] if phases else None
    return {"rev": rev, "sha": sha[:10], "load": (load0[0], load1[0]), "wall": wall, "cpu": cpu,
            "tuned": "tuning outer gains" in err, "warm_wall": warm_wall, "warm_cpu": warm_cpu,
            "json": json.loads(out), "same": json.loads(out) == json.loads(warm_out), "pngs": pngs, "pixels": pixels,
            "phases": split}


def png_digests(folder: Path) -> dict:
    """{file name: SHA-256} of the PNGs in `folder`."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob("*.png"))}


def pixel_digests(folder: Path) -> dict:
    """{file name: SHA-256 of its decoded pixels (size, mode, RGBA bytes)} of the PNGs in
    `folder`: the same picture whatever zlib level wrote it."""
    from PIL import Image
    out = {}
    for p in sorted(folder.glob("*.png")):
        with Image.open(p) as im:
            out[p.name] = hashlib.sha256(repr((im.size, im.mode)).encode() + im.tobytes()).hexdigest()
    return out


def phase_line(split: dict) -> str:
    """One run's CPU split, e.g. 'parent 3.7 (before pool 1.6, figures 1.6) | worker 17.9 (compile 4.9, ...)'."""
    def fmt(d: dict) -> str:
        return ", ".join(f"{k.replace('_', ' ')} {v:.1f}" for k, v in sorted(d.items(), key=lambda kv: -kv[1])
                         if k != "total" and abs(v) >= 0.05)
    parts = [f"parent {split['parent'].get('total', 0.0):.1f} ({fmt(split['parent'])})"]
    parts += [f"worker {sum(v for k, v in w.items() if k != 'lock_wait_wall'):.1f} ({fmt(w)})"
              for w in split["workers"]]
    return " | ".join(parts)


def report(m: dict) -> None:
    print(f"{m['rev']} ({m['sha']}): load average before {m['load'][0]:.2f}, after {m['load'][1]:.2f} "
          f"on {os.cpu_count()} cores")
    print(f"  fresh clone: gcs paper --json {m['wall']:.1f} s wall, {m['cpu']:.1f} s CPU (with its workers); "
          f"{'TUNED (the shipped cache missed)' if m['tuned'] else 'no tuning run'}; "
          f"{'meets' if m['wall'] <= 20.0 else 'MISSES'} the 20 s target")
    print(f"  warm (numba cache): {m['warm_wall']:.1f} s wall, {m['warm_cpu']:.1f} s CPU; same JSON: {m['same']}",
          flush=True)
    if m["phases"]:
        for what, split in zip(("fresh", "warm"), m["phases"]):
            print(f"  CPU s, {what}: {phase_line(split)}", flush=True)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--scheduler", default=None)
    parser.add_argument("--rev", default="HEAD", help="the commit to clone")
    parser.add_argument("--against", default=None, help="another commit, measured in turns with --rev")
    parser.add_argument("--rounds", type=int, default=1, help="runs of each commit (in turns with --against)")
    parser.add_argument("--phases", action="store_true", help="where the CPU went, per process (paper_phases.py)")
    args = parser.parse_args(argv)
    extra = ["--jobs", str(args.jobs)] if args.jobs else []
    extra += ["--scheduler", args.scheduler] if args.scheduler else []
    revs = [args.rev] + ([args.against] if args.against else [])
    runs = {rev: [] for rev in revs}
    for _ in range(max(1, args.rounds)):
        for rev in revs:
            m = measure(rev, extra, args.phases)
            runs[rev].append(m)
            report(m)
    if args.against:
        a, b = runs[args.rev], runs[args.against]
        print(f"same JSON from both: {all(m['json'] == b[0]['json'] for m in a + b)}; "
              f"same PNGs to the byte: {all(m['pngs'] == b[0]['pngs'] for m in a + b)}, "
              f"same pixels: {all(m['pixels'] == b[0]['pixels'] for m in a + b)} ({len(b[0]['pngs'])} files)")
        for key, what in (("wall", "fresh"), ("warm_wall", "warm")):
            best_a, best_b = min(m[key] for m in a), min(m[key] for m in b)
            print(f"best {what} wall: {args.rev} {best_a:.1f} s, {args.against} {best_b:.1f} s "
                  f"(ratio {best_b / best_a:.2f})")
        for key, what in (("cpu", "fresh"), ("warm_cpu", "warm")):
            best_a, best_b = min(m[key] for m in a), min(m[key] for m in b)
            print(f"best {what} CPU: {args.rev} {best_a:.1f} s, {args.against} {best_b:.1f} s "
                  f"(ratio {best_b / best_a:.2f})")


if __name__ == "__main__":
    main()
