"""Scenario-test speed (issue 11), in one run.

    python bench/scenarios.py [--jobs 2] [--repeat 2] [--no-dask] [--mission-only] [--profile]
    python bench/scenarios.py --mission-only --against REV_OR_TREE [--rounds 3]

1. The embedded real-time factor of a 3-minute mission (simulated seconds per wall second, best
   of --repeat after a warm-up flight that compiles the kernels and loads the LMI design).
   Goal: at least 300x (issue 23; issue 11 asked 100x, ArduPilot autotest's SIM_SPEEDUP). The
   same mission with the vehicle's 1 kHz steps one at a time (`gcs_tools.vehicle_loop.FUSED`
   off), in turns with the fused loop: the fused loop's speed-up per CPU second, and the CPU the
   steps take a boundary in each.
2. The shipped scenarios (`gcs scenario run --all`) run in --jobs parallel processes, over the
   same runs one after another on this machine: the ratio of wall times. Goal: at most 0.6 on
   2 cores.
3. The same runs through a local Dask cluster (`distributed.LocalCluster`, --jobs worker
   processes of one thread), over the serial time.

Every run must pass (a failing run is reported and makes the exit status 1).

--mission-only --against REV (a commit of this repository, unpacked with git archive) or TREE:
the fused 3-minute mission in this tree and in the other, in turns (--rounds, each a child process
of this script on the tree's code, after the warm-up flight and one untimed run of the mission):
CPU and wall microseconds a boundary, of which the 1 kHz steps' CPU, the real-time factors, the
sha256 of the mission's MAVLink log (the same in both: the same bytes on the wire), the load
average beside each round, and the ratio of the medians.

--profile: only the 3-minute mission, once more with a timer around each part of the 10 ms
boundary (`PARTS`): wall microseconds a boundary per part (inclusive, its sub-parts indented
below it, "rest" what its sub-parts leave), and calls a boundary. The timers cost ~0.3 us a
call, so the parts add up to a little more than the untimed boundary. --profile --against TREE
first times the same parts in TREE (a child process of this script on TREE's code; a part TREE
lacks reads "-"), then here, side by side with the ratio.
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

GOAL_X = 300
"""The embedded mission's goal [x real time]: issue 23's (issue 11 asked 100x)."""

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


PARTS = (
    (0, "boundary (EmbeddedBackend.boundary)", "gcs_tools.scenario_tests.embedded", "EmbeddedBackend", "boundary"),
    (1, "1 kHz steps (Simulation.run_steps)", "gcs_tools.standalone", "Simulation", "run_steps"),
    (2, "fused kernel call (vehicle_loop.run)", "gcs_tools.vehicle_loop", None, "run"),
    (1, "Simulation.poll", "gcs_tools.standalone", "Simulation", "poll"),
    (2, "Vehicle.take_sensors", "autopilot.vehicle.vehicle", "Vehicle", "take_sensors"),
    (3, "SensorReadings.take", "autopilot.vehicle.sensor_readings", "SensorReadings", "take"),
    (3, "NavigationEkf.window", "autopilot.estimation.estimator", "NavigationEkf", "window"),
    (3, "Navigation._fusable", "autopilot.vehicle.navigation", "Navigation", "_fusable"),
    (2, "Simulation.apply_faults", "gcs_tools.standalone", "Simulation", "apply_faults"),
    (2, "Vehicle.ground_truth", "autopilot.vehicle.vehicle", "Vehicle", "ground_truth"),
    (2, "Vehicle.poll", "autopilot.vehicle.vehicle", "Vehicle", "poll"),
    (3, "Navigation.boundary", "autopilot.vehicle.navigation", "Navigation", "boundary"),
    (3, "Failsafes.check", "autopilot.vehicle.failsafes", "Failsafes", "check"),
    (3, "Commander.check_authority", "autopilot.vehicle.commander", "Commander", "check_authority"),
    (3, "Commander.update", "autopilot.vehicle.commander", "Commander", "update"),
    (3, "HealthReport.update", "autopilot.vehicle.health_report", "HealthReport", "update"),
    (3, "EventSender.poll", "autopilot.mavlink.events", "EventSender", "poll"),
    (3, "HomePosition.update", "autopilot.vehicle.home_position", "HomePosition", "update"),
    (3, "MessageBuilder.observe", "autopilot.vehicle.messages", "MessageBuilder", "observe"),
    (3, "TelemetryScheduler.due", "autopilot.mavlink.telemetry", "TelemetryScheduler", "due"),
    (3, "MessageBuilder.build_stream", "autopilot.vehicle.messages", "MessageBuilder", "build_stream"),
    (1, "EmbeddedBackend._pack", "gcs_tools.scenario_tests.embedded", "EmbeddedBackend", "_pack"),
    (1, "GroundStation.receive_frames", "gcs_tools.scenario_tests.ground", "GroundStation", "receive_frames"),
    (1, "GroundStation.tick", "gcs_tools.scenario_tests.ground", "GroundStation", "tick"),
    (1, "Timeline (the scenario's hook)", "gcs_tools.scenario_tests.engine", "Timeline", "__call__"),
)
"""(depth, label, module, class or None for a module function, attribute) of the parts `--profile` times."""


def measure_parts() -> dict:
    """The 3-minute mission once, each of `PARTS` timed (after the warm-up and one untimed run):
    {"boundaries", "t_end", "wall", "us": per part wall us a boundary (None: not in this tree),
    "calls": per part calls a boundary}."""
    import importlib
    import importlib.util
    run_scenario(parse_text(WARMUP), EmbeddedBackend)
    sc = parse_text(MISSION_3MIN)
    run_scenario(sc, EmbeddedBackend)
    totals = [[0.0, 0] for _ in PARTS]
    saved, missing = [], set()

    def timer(fn, acc):
        clock = time.perf_counter

        def timed(*a, **kw):
            t0 = clock()
            try:
                return fn(*a, **kw)
            finally:
                acc[0] += clock() - t0
                acc[1] += 1
        return timed
    for i, ((_depth, _label, module, cls, attr), acc) in enumerate(zip(PARTS, totals)):
        top = importlib.import_module(module.split(".")[0])
        spec = importlib.util.find_spec(module)
        if spec is None or not str(spec.origin).startswith(os.path.dirname(top.__file__)):
            missing.add(i)   # a module another tree does not have (not main's, through its editable install)
            continue
        owner = importlib.import_module(module)
        owner = owner if cls is None else getattr(owner, cls, None)
        if owner is None or attr not in vars(owner):
            missing.add(i)   # a part another tree does not have
            continue
        saved.append((owner, attr, vars(owner)[attr]))
        setattr(owner, attr, timer(getattr(owner, attr), acc))
    try:
        t0 = time.perf_counter()
        res = run_scenario(sc, EmbeddedBackend)
        wall = time.perf_counter() - t0
    finally:
        for owner, attr, fn in reversed(saved):
            setattr(owner, attr, fn)
    n = totals[0][1]
    return {"boundaries": n, "t_end": res.t_end, "wall": wall,
            "us": [None if i in missing else s / n * 1e6 for i, (s, _c) in enumerate(totals)],
            "calls": [c / n for _s, c in totals]}


def print_parts(columns: list[tuple[str, dict]]) -> None:
    """`measure_parts` results side by side (the last column's calls a boundary), with each
    part's "rest" (what its timed sub-parts leave), and the last column over the first."""
    for name, m in columns:
        print(f"--profile {name}: {m['boundaries']} boundaries, {m['t_end']:.1f} s simulated in {m['wall']:.2f} s "
              f"with the timers ({m['wall'] / m['boundaries'] * 1e6:.0f} us a boundary)")
    head = "".join(f"{os.path.basename(name.rstrip('/'))[-12:]:>13s}" for name, _m in columns)
    ratio = "  last/first" if len(columns) > 1 else ""
    print(f"  wall us a boundary, inclusive{'':14s}{head}{ratio}  (calls a boundary)")

    def row(label, depth, values, calls):
        cells = "".join("            -" if v is None else f"{v:13.1f}" for v in values)
        r = ""
        if len(values) > 1 and values[0] and values[-1] is not None:
            r = f"{values[-1] / values[0]:12.2f}"
        calls = "" if calls is None else f"  ({calls:.2f})"
        print(f"  {'  ' * depth}{label:{42 - 2 * depth}s}{cells}{r}{calls}")
    for i, (depth, label, *_rest) in enumerate(PARTS):
        row(label, depth, [m["us"][i] for _n, m in columns], columns[-1][1]["calls"][i])
        stop = next((j for j in range(i + 1, len(PARTS)) if PARTS[j][0] <= depth), len(PARTS))
        inner = [j for j in range(i + 1, stop) if PARTS[j][0] == depth + 1]
        if inner:
            rest = [None if m["us"][i] is None else m["us"][i] - sum(m["us"][j] or 0.0 for j in inner)
                    for _n, m in columns]
            row("rest", depth + 1, rest, None)


def profile_boundary(against=None) -> None:
    """`--profile`: this tree's parts; with `against` (another tree) that tree's first, in a
    child process of this script with its PYTHONPATH, then this tree's, side by side."""
    if against is None:
        print_parts([("this tree", measure_parts())])
        return
    import json
    import subprocess
    out = subprocess.run([sys.executable, __file__, "--profile-json"], env=dict(os.environ, PYTHONPATH=str(against)),
                         cwd=against, capture_output=True, text=True, check=True).stdout
    other = json.loads(out.strip().splitlines()[-1])
    print_parts([(str(against), other), ("this tree", measure_parts())])


def mission_once() -> dict:
    """The fused 3-minute mission once, after the warm-up flight and one untimed run (the
    process's one-offs): wall and CPU seconds, the 1 kHz steps' CPU, boundaries, digest."""
    from gcs_tools import standalone
    run_scenario(parse_text(WARMUP), EmbeddedBackend)
    sc = parse_text(MISSION_3MIN)
    run_scenario(sc, EmbeddedBackend)
    steps_cpu = [0.0]
    run_steps = standalone.Simulation.run_steps

    def timed_steps(sim, n):
        c = time.process_time()
        run_steps(sim, n)
        steps_cpu[0] += time.process_time() - c
    standalone.Simulation.run_steps = timed_steps
    try:
        load = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_scenario(sc, EmbeddedBackend)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        standalone.Simulation.run_steps = run_steps
    if not res.passed:
        raise RuntimeError(f"the benchmark mission failed: {res.failures()}")
    n = round(res.t_end / 0.01)
    return {"t_end": res.t_end, "wall": wall, "cpu": cpu, "boundaries": n, "load": load,
            "wall_us": wall / n * 1e6, "cpu_us": cpu / n * 1e6, "steps_cpu_us": steps_cpu[0] / n * 1e6,
            "digest": res.digest}


def _tree_of(against: str) -> tuple[str, str | None]:
    """(tree, temporary folder to remove or None): `against` itself if it is a folder, else a
    commit of this repository unpacked into a temporary folder (git archive)."""
    if os.path.isdir(against):
        return against, None
    import subprocess
    import tempfile
    tmp = tempfile.mkdtemp(prefix="scenarios-")
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    archive = subprocess.run(["git", "-C", here, "archive", against], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
    return tmp, tmp


def mission_against(against: str, rounds: int) -> int:
    """`--mission-only --against`: the mission in this tree and `against`, in turns."""
    import json
    import shutil
    import statistics
    import subprocess
    tree, tmp = _tree_of(against)
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    trees = [(against, tree), ("this tree", here)]
    runs = {name: [] for name, _t in trees}
    try:
        for r in range(rounds):
            for name, t in trees:
                out = subprocess.run([sys.executable, os.path.abspath(__file__), "--mission-json"],
                                     env=dict(os.environ, PYTHONPATH=t), cwd=t, capture_output=True, text=True,
                                     check=True).stdout
                m = json.loads(out.strip().splitlines()[-1])
                runs[name].append(m)
                print(f"round {r + 1} {name:>12s}: {m['t_end']:.1f} s simulated in {m['wall']:.2f} s wall, "
                      f"{m['cpu']:.2f} s CPU: {m['cpu_us']:.0f} us CPU a boundary "
                      f"(1 kHz steps {m['steps_cpu_us']:.0f}), "
                      f"{m['wall_us']:.0f} us wall; load {m['load']:.2f}", flush=True)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    med = {name: {k: statistics.median(m[k] for m in ms) for k in ("cpu_us", "wall_us", "steps_cpu_us")}
           for name, ms in runs.items()}
    print(f"medians of {rounds} rounds; load average now {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{'':34s}{against[-12:]:>14s}{'this tree':>14s}")
    for label, key in (("CPU us a boundary", "cpu_us"), ("  of which the 1 kHz steps", "steps_cpu_us"),
                       ("  the rest (Python around them)", None), ("wall us a boundary", "wall_us")):
        vals = [m["cpu_us"] - m["steps_cpu_us"] if key is None else m[key] for m in med.values()]
        print(f"{label:34s}" + "".join(f"{v:14.1f}" for v in vals))
    for name, m in med.items():
        print(f"{name:>12s}: {1e4 / m['cpu_us']:.0f}x real time per CPU second "
              f"(goal {GOAL_X}x: {1e4 / GOAL_X:.0f} us a boundary)")
    digests = [sorted({m["digest"] for m in ms}) for ms in runs.values()]
    print(f"mission log sha256: {' / '.join(','.join(d)[:16] for d in digests)}: "
          f"{'the same bytes on the wire' if digests[0] == digests[1] else 'DIFFERENT bytes'}")
    a, b = med["this tree"]["cpu_us"], med[against]["cpu_us"]
    print(f"CPU a boundary, this tree over {against}: {a / b:.3f} ({b / a:.2f}x faster)")
    return 0 if digests[0] == digests[1] else 1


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
    ap.add_argument("--profile", action="store_true", help="only the mission, each part of its boundary timed")
    ap.add_argument("--against", default=None, metavar="TREE",
                    help="with --profile: another tree's parts first (e.g. a git archive of an older commit); "
                    "with --mission-only: a tree or a commit (REV) of this repository, the mission in turns")
    ap.add_argument("--rounds", type=int, default=3, help="with --mission-only --against: rounds in turns")
    ap.add_argument("--profile-json", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--mission-json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.mission_json:
        import json
        print(json.dumps(mission_once()))
        return 0
    if args.mission_only and args.against:
        return mission_against(args.against, args.rounds)
    if args.profile_json:
        import json
        print(json.dumps(measure_parts()))
        return 0
    if args.profile:
        profile_boundary(args.against)
        return 0
    print(f"cores: {os.cpu_count()} (allowed {len(os.sched_getaffinity(0))}); jobs {args.jobs}")

    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (other work on the cores "
          "slows every figure below)")
    stepped = realtime_factor(args.repeat, fused=False)
    factor, sim_s, wall_s, cpu_factor, steps_s = realtime_factor(args.repeat)
    print(f"1. embedded 3-minute mission: {sim_s:.1f} s simulated in {wall_s:.2f} s = {factor:.0f}x real time "
          f"(goal >= {GOAL_X}x: {'met' if factor >= GOAL_X else 'NOT met'}); per CPU second {cpu_factor:.0f}x")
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
