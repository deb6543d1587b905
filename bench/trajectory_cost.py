"""Cost of the outer loops' reference: `Trajectory.sample_grid` (one vectorised call for a grid
of times, what a log or a plot samples) against `Trajectory.sample` asked one time at a
time (what the 100 Hz outer loop asks), in one run, on a 65 s trajectory (take-off legs and a
lemniscate of 6 periods) at 10 ms. Prints both per sample and their ratio (was a timed test,
`test_sample_grid_is_fast`, until session 17: speed is a bench's figure, not a test's).

    python bench/trajectory_cost.py
"""
from __future__ import annotations

import math
import time

import numpy as np

from autopilot.control.trajectories import Trajectory


def _best(f, rounds: int = 5) -> float:
    best = math.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    tr = Trajectory.from_waypoints([0, 6, 18, 24], [[0, 0, 0], [0, 0, 20], [32, 32, 20], [32, 32, 20]])
    tr.append_lemniscate(3.0, periods=6, ramp=2.0)
    times = np.arange(6500) * 0.01
    grid = _best(lambda: tr.sample_grid(times))
    few = times[::50]
    one = _best(lambda: [tr.sample(float(t)) for t in few]) / len(few)
    print(f"sample_grid: {grid / len(times) * 1e6:.2f} us a sample ({grid * 1e3:.1f} ms for {len(times)})")
    print(f"one time at a time: {one * 1e6:.2f} us a sample; ratio {one / (grid / len(times)):.1f}x")


if __name__ == "__main__":
    main()
