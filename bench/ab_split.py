"""A/B of the split lockstep flight: two checkouts of quadpilot taking turns on one CPU.

    git worktree add /tmp/before HEAD~1
    python bench/ab_split.py /tmp/before .            # 6 rounds x 20,000 steps
    python bench/ab_split.py /tmp/before . --rounds 10

The way `bench/lockstep.py` compares the flight with a ping-pong, for a change of the
flight itself: both versions' flights run at once, pinned to the same CPU, stopped and
continued in turns of 10 ms, so the host's swings hit both alike; who starts alternates
from round to round. Each checkout runs its own code (`python -m gcs_tools.launcher` from its
directory, its own numba cache; `gcs_tools.launcher`, or `sitl.launcher` in checkouts from
before the layers moved). Prints the 10/50/90th percentiles of the step time per
block of 100 steps over all rounds, each version's, and last the p50 difference B - A.
Two copies of the same tree differ by up to ~1 us at p10 and ~2 us at p50 here.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import lockstep  # noqa: E402  (the Group and result helpers)


def start(tree: str, steps: int, cpu: int, scenario: str, controller: str, log: str):
    argv = lockstep.split_argv(steps, True, cpu, scenario, controller, log, tree=os.path.abspath(tree))
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=os.path.abspath(tree))
    lines: list[str] = []
    for line in proc.stdout:
        lines.append(line)
        m = re.search(r"plant pid (\d+), autopilot pid (\d+)", line)
        if m:
            group = lockstep.Group((int(m.group(1)), int(m.group(2))), running=True)
            return proc, group, lines, lockstep._drain(proc.stdout, lines)
    proc.wait()
    raise RuntimeError(f"{tree}: the flight did not start:\n" + "".join(lines))


def one_round(trees, order, steps, cpu, scenario, controller, slice_s):
    """Per-block step times [s] of both trees' flights, run taking turns."""
    with tempfile.TemporaryDirectory() as tmp:
        logs = [os.path.join(tmp, f"{i}.npz") for i in range(2)]
        runs = {}
        for i in order:
            runs[i] = start(trees[i], steps, cpu, scenario, controller, logs[i])
            if len(runs) == 1:
                runs[i][1].stop()
        turn, other = runs[order[1]][1], runs[order[0]][1]
        procs = {runs[i][1]: runs[i][0] for i in runs}
        while True:
            time.sleep(slice_s)
            done_turn, done_other = procs[turn].poll() is not None, procs[other].poll() is not None
            if done_turn and done_other:
                turn.stop()
                break
            if not (done_turn or done_other) or done_turn:
                turn.stop()
                other.cont()
                turn, other = other, turn
        out = []
        for i in range(2):
            proc, group, lines, drain = runs[i]
            drain.join(timeout=5)
            if proc.returncode != 0:
                raise RuntimeError(f"{trees[i]}: flight failed ({proc.returncode}):\n" + "".join(lines))
            out.append(lockstep.split_result(logs[i], "".join(lines), group)[2])
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", help="checkout A (a directory with sitl/, autopilot/, gcs_tools/)")
    ap.add_argument("b", help="checkout B")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--cpu", type=int, default=None, help="default: the launcher's idlest CPU")
    ap.add_argument("--slice-ms", type=float, default=10.0)
    ap.add_argument("--scenario", default="surveillance")
    ap.add_argument("--controller", default="lmi")
    args = ap.parse_args()
    trees = (args.a, args.b)
    blocks = ([], [])
    for r in range(args.rounds):
        cpu = args.cpu if args.cpu is not None else lockstep.transport.default_cpu()
        a, b = one_round(trees, (0, 1) if r % 2 == 0 else (1, 0), args.steps, cpu, args.scenario,
                         args.controller, args.slice_ms * 1e-3)
        blocks[0].append(a)
        blocks[1].append(b)
        print(f"round {r + 1} (CPU {cpu}): median per step A {np.median(a) * 1e6:.1f} us, "
              f"B {np.median(b) * 1e6:.1f} us", flush=True)
    q = [np.percentile(np.concatenate(x), (10, 50, 90)) * 1e6 for x in blocks]
    for name, tree, (p10, p50, p90) in zip("AB", trees, q):
        print(f"{name} {tree}: per block of {lockstep.BLOCK}, 10/50/90th percentile "
              f"{p10:.1f} / {p50:.1f} / {p90:.1f} us")
    print(f"B - A at the 10th percentile: {q[1][0] - q[0][0]:+.2f} us a step")
    print(f"B - A at the median: {q[1][1] - q[0][1]:+.2f} us a step")


if __name__ == "__main__":
    main()
