"""Scenario-test speed (issue 11), in one run.

    python bench/scenarios.py [--jobs 2] [--repeat 2] [--no-dask] [--mission-only]

1. The embedded real-time factor of a 3-minute mission (simulated seconds per wall second, best
   of --repeat after a warm-up flight that compiles the kernels and loads the LMI design).
   Goal: at least 100x (ArduPilot autotest's SIM_SPEEDUP). The same mission with the vehicle's
   1 kHz steps one at a time (`gcs_tools.vehicle_loop.FUSED` off), in turns with the fused loop:
   the fused loop's speed-up per CPU second, and the CPU the steps take a boundary in each.
2. The shipped scenarios (`gcs scenario run --all`) run in --jobs parallel processes, over the
   same runs one after another on this machine: the ratio of wall times. Goal: at most 0.6 on
   2 cores.
3. The same runs through a local Dask cluster (`distributed.LocalCluster`, --jobs worker
   processes of one thread), over the serial time.

Every run must pass (a failing run is reported and makes the exit status 1).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from gcs_tools.scenario_tests.embedded import EmbeddedBackend
from gcs_tools.scenario_tests.engine import run_scenario
from gcs_tools.scenario_tests.runner import expand, run_all, shipped_files
from gcs_tools.scenario_tests.schema import parse_text

MISSION_3MIN = """\
name: bench_3min
description: A 3-minute survey - take-off to 15 m, a 30 m x 10 m lawnmower, return, land.
duration: 300
mission:
  items:
    - takeoff: {alt: 15}
    - waypoint: {north: 30, east: 0, alt: 15}
    - waypoint: {north: 30, east: 10, alt: 15}
    - waypoint: {north: 0, east: 10, alt: 15}
    - waypoint: {north: 0, east: 20, alt: 15}
    - rtl
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.1, do: mission}
checks:
  items_reached: all
  landed_disarmed: {by_s: 300}
  failsafe: none
"""

WARMUP = """\
name: bench_warmup
duration: 12
mission:
  items:
    - takeoff: {alt: 3}
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.1, do: mission}
"""


def realtime_factor(repeat: int, fused: bool = True) -> tuple[float, float, float, float, float]:
    """(best factor, simulated seconds, wall seconds of the best run, simulated seconds per CPU
    second of that run, CPU seconds of its 1 kHz steps a boundary) of the 3-minute mission, with
    the vehicle's steps fused (`gcs_tools.vehicle_loop`) or one at a time."""
    from gcs_tools import standalone, vehicle_loop
    run_scenario(parse_text(WARMUP), EmbeddedBackend)
    sc = parse_text(MISSION_3MIN)
    best = None
    steps_cpu = [0.0, 0]
    run_steps = standalone.Simulation.run_steps

    def timed_steps(sim, n):
        c = time.process_time()
        run_steps(sim, n)
        steps_cpu[0] += time.process_time() - c
        steps_cpu[1] += 1
    vehicle_loop.FUSED = fused
    standalone.Simulation.run_steps = timed_steps
    try:
        for _ in range(repeat):
            steps_cpu[:] = [0.0, 0]
            t0, c0 = time.perf_counter(), time.process_time()
            res = run_scenario(sc, EmbeddedBackend)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            if not res.passed:
                raise RuntimeError(f"the benchmark mission failed: {res.failures()}")
            if best is None or wall < best[2]:
                best = (res.t_end / wall, res.t_end, wall, res.t_end / cpu, steps_cpu[0] / max(steps_cpu[1], 1))
    finally:
        vehicle_loop.FUSED = True
        standalone.Simulation.run_steps = run_steps
    return best


def _warm_up() -> None:
    run_scenario(parse_text(WARMUP), EmbeddedBackend)


def timed(specs, **kw) -> tuple[float, list[dict]]:
    t0 = time.perf_counter()
    results = run_all(specs, **kw)
    return time.perf_counter() - t0, results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--mission-only", action="store_true", help="only 1. (the 3-minute mission, fused and not)")
    args = ap.parse_args(argv)
    print(f"cores: {os.cpu_count()} (allowed {len(os.sched_getaffinity(0))}); jobs {args.jobs}")

    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (other work on the cores "
          "slows every figure below)")
    stepped = realtime_factor(args.repeat, fused=False)
    factor, sim_s, wall_s, cpu_factor, steps_s = realtime_factor(args.repeat)
    print(f"1. embedded 3-minute mission: {sim_s:.1f} s simulated in {wall_s:.2f} s = {factor:.0f}x real time "
          f"(goal >= 100x: {'met' if factor >= 100 else 'NOT met'}); per CPU second {cpu_factor:.0f}x")
    print(f"   its 1 kHz steps fused (gcs_tools.vehicle_loop): {steps_s * 1e6:.0f} us of CPU a boundary, one at a "
          f"time {stepped[4] * 1e6:.0f} us ({stepped[4] / steps_s:.1f}x); the mission per CPU second "
          f"{cpu_factor:.0f}x fused against {stepped[3]:.0f}x one step at a time ({cpu_factor / stepped[3]:.2f}x)")
    if args.mission_only:
        return 0

    specs = expand(shipped_files())
    sim_total = 0.0
    serial, res_serial = timed(specs, jobs=1)
    sim_total = sum(r["t_end"] for r in res_serial)
    parallel, res_parallel = timed(specs, jobs=args.jobs)
    ratio = parallel / serial
    walls = sorted((r["wall_s"] for r in res_serial), reverse=True)
    lanes = [0.0] * args.jobs
    for w in walls:                      # longest first onto the least loaded lane, as run_all orders them
        lanes[lanes.index(min(lanes))] += w
    bound = max(lanes) / sum(walls)
    print(f"2. shipped scenarios ({len(specs)} runs, {sim_total:.0f} s simulated): serial {serial:.1f} s "
          f"({sim_total / serial:.0f}x), {args.jobs} processes {parallel:.1f} s: ratio {ratio:.2f} "
          f"(goal <= 0.6: {'met' if ratio <= 0.6 else 'NOT met'}); on {args.jobs} free cores the schedule of "
          f"these runs allows {bound:.2f}; load average now {os.getloadavg()[0]:.2f}")
    failed = [r["name"] for r in res_serial + res_parallel if not r["passed"]]

    if not args.no_dask:
        from distributed import LocalCluster
        with LocalCluster(n_workers=args.jobs, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
            from distributed import Client
            with Client(cl.scheduler_address) as client:            # every worker imports and warms up once,
                client.run(_warm_up)                                # as the serial process did in step 1
            dask_s, res_dask = timed(specs, scheduler=cl.scheduler_address)
        print(f"3. local Dask cluster ({args.jobs} worker processes): {dask_s:.1f} s: ratio {dask_s / serial:.2f} "
              f"over serial (goal <= 0.6: {'met' if dask_s / serial <= 0.6 else 'NOT met'})")
        failed += [r["name"] for r in res_dask if not r["passed"]]
    if failed:
        print(f"FAILED runs: {failed}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
