"""In-process real-time factor of the closed loop, both inner loops, one run.

    python bench/closed_loop.py [--scenario surveillance] [--repeat 3]

Flies the scenario (65 s of simulated time for the paper's) with each controller and prints
the real-time factor (simulated seconds per wall second), best of --repeat runs, after one
warm-up flight that compiles the kernels. Targets on the 2-core CI machine: LMI >= 200x,
EKF-LQR >= 40x. The last line gives the LMI/EKF-LQR speed ratio measured in this run.
"""
from __future__ import annotations

import argparse
import time

from gcs_tools.paper import retuned_gains
from gcs_tools.paper_flights import load_scenario
from gcs_tools.simulate import simulate


def flight_seconds(scenario, controller: str) -> float:
    """Wall time of one flight with the shipped retuned gains and the scenario's fault."""
    fc = scenario.flight_controller(controller, gains=retuned_gains(scenario, controller))
    plant = scenario.plant(seed=0)
    t0 = time.perf_counter()
    log = simulate(plant, fc, scenario.n_steps())
    elapsed = time.perf_counter() - t0
    if log.diverged:
        raise RuntimeError(f"{controller} diverged in the benchmark flight: {log.divergence}")
    return elapsed


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="surveillance")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    factors = {}
    for controller, target in (("lmi", 200.0), ("ekf_lqr", 40.0)):
        flight_seconds(scenario, controller)  # warm-up: numba kernels, design cache
        best = min(flight_seconds(scenario, controller) for _ in range(args.repeat))
        factors[controller] = scenario.duration / best
        verdict = "meets" if factors[controller] >= target else "MISSES"
        print(f"{controller:8s} {scenario.duration:.0f} s flight in {best:.3f} s: "
              f"{factors[controller]:.0f}x real time ({verdict} the {target:.0f}x target)")
    print(f"lmi/ekf_lqr speed ratio: {factors['lmi'] / factors['ekf_lqr']:.2f}")


if __name__ == "__main__":
    main()
