"""Compile the flight code once, on every core, before the first flight (``gcs warmup``).

quadpilot's 1 kHz path is numba kernels cached on disk (``cache=True``, beside the sources in
``__pycache__``). A fresh clone has no cache: the first flight compiles them, about two minutes
of one core on a 2-core machine (the navigation EKF's window alone 45-60 s, the sensors 30 s,
each fused loop 10-40 s), and every process that starts before the cache is written compiles
them again. The test suite's workers did so side by side, each the same kernels, and the
vehicles they spawned a third time.

:func:`warm_up` compiles them once, the jobs spread over processes, each job the smallest
call that compiles one group of kernels (JOBS, in the order they start: the longest and the
ones the others build on first): the navigation EKF, the sensors, the vehicle's fused loop for
each inner loop, the in-process runner's fused loop for each inner loop and plant, the split
shells' bus kernels. A job whose kernel numba's cache already holds for its current source
(`cached`) is skipped. The kernels and the flights are the code's own; nothing reaches a link,
and nothing the disk but numba's cache.

Run by the test suite's conftest before its workers start (``QP_WARMUP=0`` skips it).
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context

__all__ = ["JOBS", "cached", "warm_up", "main"]


def _navigation_ekf() -> None:
    from autopilot.estimation.estimator import NavigationEkf
    NavigationEkf()   # binds ekf_window: compiled here


def _sensors() -> None:
    from sitl.plant import vehicle_plant
    from sitl.sensors import vehicle_sensors
    vehicle_sensors(vehicle_plant(0), 0).warm_up()


def _bus() -> None:
    """The split shells' kernels: the plant's cycle, the bus's tags and step checks."""
    from autopilot.parameters import ParameterRegistry
    from autopilot.shells.vehicle_warm_up import warm_up_vehicle
    from sitl.cycle import warm_up
    from sitl.plant import vehicle_plant
    warm_up(vehicle_plant(0), 100)
    warm_up_vehicle(ParameterRegistry(), n_steps=60)


def _vehicle(ctrl: int, tuning: int) -> None:
    """The one-process SITL's fused loop (`gcs_tools.vehicle_loop`) for one inner loop."""
    from autopilot import parameters as P
    from autopilot.parameters import ParameterRegistry
    from gcs_tools.standalone import make_simulation
    # QP_ATT_SRC 0 or 1 compile the same fused loop (the attitude filter steps in it on a flag)
    sim = make_simulation(ParameterRegistry(overrides={P.QP_CTRL: ctrl, P.QP_TUNING: tuning, P.QP_ATT_SRC: 0}))
    for _ in range(3):
        sim.run_steps(10)
        sim.poll(sim.t)


def _paper(controller: str, wind: bool, predictor: bool = False) -> None:
    """The in-process runner's fused loop (`gcs_tools.flight_loop`): a paper flight of 50 steps,
    in still air or with wind, with the paper's or the delay predictor's inner loop."""
    from autopilot.control.flight_controller import FlightController
    from gcs_tools.paper_flights import load_scenario
    from gcs_tools.simulate import simulate
    from quadwire.plant_config import TURBULENCE_LEVELS, Environment
    from sitl.plant import vehicle_plant
    scenario = load_scenario("surveillance")
    if predictor:
        from autopilot.control.attitude_model import AttitudeModel
        from autopilot.control.predictor_loop import PredictorStateFeedback
        lmi = scenario.inner_factory("lmi")()
        inner = PredictorStateFeedback(lmi.K, lmi.H_e, 3, AttitudeModel.from_params(), prefilter=True)
        fc = FlightController(inner, scenario.gains("ekf_lqr"), scenario.trajectory())
    else:
        fc = scenario.flight_controller(controller)
    if wind:
        plant = vehicle_plant(seed=0, environment=Environment(wind_speed=3.0,
                                                              turbulence=TURBULENCE_LEVELS["light"]))
    else:
        plant = scenario.plant(seed=0)
    simulate(plant, fc, 50)


JOBS = {
    # name: (job, args, the kernel whose disk cache says the job is done, compile seconds on a
    # fresh clone, one quiet core). They start in this order: the navigation EKF and the sensors
    # first, as every vehicle job builds both (a vehicle job started beside them would compile
    # them a second time, in parallel).
    "navigation EKF": (_navigation_ekf, (), "autopilot.estimation.ekf:ekf_window", 47.0),
    "sensors": (_sensors, (), "sitl.sensors:sensor_step", 28.0),
    "paper LMI": (_paper, ("lmi", False), "gcs_tools.flight_loop:_fly_lmi_still_air", 23.0),
    "vehicle EKF-LQR": (_vehicle, (1, 1), "gcs_tools.vehicle_loop:_run_ekf", 40.0),
    "paper EKF-LQR": (_paper, ("ekf_lqr", False), "gcs_tools.flight_loop:_fly_ekf_still_air", 21.0),
    "vehicle EKF-LQR predictor": (_vehicle, (1, 2), "gcs_tools.vehicle_loop:_run_ekf_predictor", 14.0),
    "split bus": (_bus, (), "sitl.cycle:command_cycle", 14.0),
    "paper predictor": (_paper, ("lmi", False, True), "gcs_tools.flight_loop:_fly_predictor", 11.0),
    "vehicle LMI": (_vehicle, (0, 1), "gcs_tools.vehicle_loop:_run_lmi", 8.0),
    "vehicle LMI predictor": (_vehicle, (0, 2), "gcs_tools.vehicle_loop:_run_predictor", 7.0),
    "paper LMI in wind": (_paper, ("lmi", True), "gcs_tools.flight_loop:_fly_lmi", 7.0),
    "paper EKF-LQR in wind": (_paper, ("ekf_lqr", True), "gcs_tools.flight_loop:_fly_ekf", 5.0),
}


def cached(kernel: str) -> bool:
    """Whether numba's disk cache holds a compiled version of `kernel` ("module:function") for
    its current source (numba's own index, which it drops when the source file changed)."""
    module, name = kernel.split(":")
    try:
        index = getattr(importlib.import_module(module), name)._cache._cache_file._load_index()
    except (AttributeError, OSError, EOFError):   # numba's internals moved: compile, as without
        return False
    return bool(index)


def _run(name: str) -> tuple[str, float, bool]:
    """One job in a pool process: (name, seconds, whether it compiled: False if cached)."""
    job, args, kernel, _cost = JOBS[name]
    t0 = time.perf_counter()
    if cached(kernel):
        return name, time.perf_counter() - t0, False
    job(*args)
    return name, time.perf_counter() - t0, True


def warm_up(jobs: int | None = None, progress=print) -> float:
    """Run the jobs of JOBS whose kernel is not cached, in `jobs` processes (default: the cores),
    in JOBS' order; returns the wall time [s]. `progress(str)` hears each job done. A job that
    fails raises (its kernel would fail the flight the same way)."""
    jobs = max(1, jobs or os.cpu_count() or 1)
    t0 = time.perf_counter()
    names = [name for name, (_job, _args, kernel, _cost) in JOBS.items() if not cached(kernel)]
    if not names:
        return time.perf_counter() - t0
    # spawn: fresh interpreters (the caller, pytest's controller, may hold threads and sessions)
    with ProcessPoolExecutor(max_workers=min(jobs, len(names)), mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(_run, name) for name in names]
        for i, done in enumerate(as_completed(futures), 1):
            name, seconds, compiled = done.result()
            progress(f"warm-up {i}/{len(names)}: {name} {seconds:.1f} s" + ("" if compiled else " (cached)"))
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gcs warmup", description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=None, help="processes (default: the cores)")
    args = ap.parse_args(argv)
    if args.jobs is not None and not 1 <= args.jobs <= 64:
        ap.error(f"argument --jobs: {args.jobs} is not in [1, 64]")
    done = []
    wall = warm_up(args.jobs, progress=lambda s: (done.append(s), print(s, flush=True)))
    print(f"warm-up: {len(done)} of {len(JOBS)} jobs run in {wall:.1f} s"
          + ("" if done else " (all cached)"), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
