"""In-process real-time factor of the closed loop, both inner loops, both runners, one run.

    python bench/closed_loop.py [--scenario surveillance] [--repeat 3]

Flies the scenario (65 s of simulated time for the paper's) with each controller, once on the
fused compiled loop (`gcs_tools.flight_loop`, what `simulate` runs) and once on the per-step
runner (`simulate(..., fused=False)`, today's path before issue 23), and prints the real-time
factor (simulated seconds per wall second, best of --repeat runs, after one warm-up flight that
compiles or loads the kernels), the fused/per-step ratio and whether both logs are the same to
the bit. Targets on the 2-core CI machine (issue 23): LMI >= 1,500x, EKF-LQR >= 800x on the
fused loop. The first line gives the machine's load (the wall figures scale with it; the
factors per CPU second of the process, also printed, much less).
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from gcs_tools.paper import retuned_gains
from gcs_tools.paper_flights import load_scenario
from gcs_tools.simulate import simulate

TARGETS = {"lmi": 1500.0, "ekf_lqr": 800.0}
LOG_ARRAYS = ("t", "state", "sample", "command", "setpoints", "wrench", "omega_d", "estimate")


def flight(scenario, controller: str, fused: bool):
    """(wall time [s], CPU time [s], log) of one flight with the shipped retuned gains and the
    scenario's fault."""
    fc = scenario.flight_controller(controller, gains=retuned_gains(scenario, controller))
    plant = scenario.plant(seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    log = simulate(plant, fc, scenario.n_steps(), fused=fused)
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    if log.diverged:
        raise RuntimeError(f"{controller} diverged in the benchmark flight: {log.divergence}")
    return elapsed, cpu, log


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="surveillance")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    factors = {}
    for controller, target in TARGETS.items():
        per, cpu, logs = {}, {}, {}
        for fused in (True, False):
            flight(scenario, controller, fused)  # warm-up: numba kernels, design cache
            runs = [flight(scenario, controller, fused) for _ in range(args.repeat)]
            per[fused] = scenario.duration / min(t for t, _, _ in runs)
            cpu[fused] = scenario.duration / min(c for _, c, _ in runs)
            logs[fused] = runs[0][2]
        same = all(np.array_equal(getattr(logs[True], a), getattr(logs[False], a)) for a in LOG_ARRAYS)
        factors[controller] = per[True]
        verdict = "meets" if per[True] >= target else "MISSES"
        print(f"{controller:8s} {scenario.duration:.0f} s flight: fused {per[True]:6.0f}x real time ({verdict} the "
              f"{target:.0f}x target), per-step {per[False]:4.0f}x, fused/per-step {per[True] / per[False]:.2f}, "
              f"logs {'bit-identical' if same else 'DIFFER'}; per CPU second: fused {cpu[True]:.0f}x, "
              f"per-step {cpu[False]:.0f}x")
    print(f"lmi/ekf_lqr speed ratio (fused): {factors['lmi'] / factors['ekf_lqr']:.2f}")


if __name__ == "__main__":
    main()
