"""The attitude filter in the vehicle's fused loop (issue 23): bench/scenarios.py's embedded
3-minute mission with TUNING_3 (QP_TUNING 3, QP_ATT_SRC 1, MPC_Z_P 5) one step at a time and
fused, and with today's default vehicle fused, in turns, in one run.

    python bench/fused_filter.py [--repeat 2] [--against TREE]

Per configuration (best of --repeat by wall time): the real-time factor, simulated seconds per
CPU second, and the CPU of the 1 kHz steps (`Simulation.run_steps`) a 10 ms boundary.
--against TREE: first the same configurations on TREE's code (a child process with TREE first
on the path; this file needs nothing of this tree), then here, side by side.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from scenarios import MISSION_3MIN, WARMUP  # bench/scenarios.py (this file's directory)

TUNING_3 = {"QP_TUNING": 3, "QP_ATT_SRC": 1, "MPC_Z_P": 5.0}
"""`gcs_tools.fault_delay.TUNING_3` by name (a tree without it runs the same parameters)."""

CONFIGS = (("default vehicle, fused", {}, True), ("TUNING_3, per step", TUNING_3, False),
           ("TUNING_3, fused", TUNING_3, True))


def _vehicle(params: dict) -> str:
    """The scenario's vehicle section setting `params` ("" for none)."""
    if not params:
        return ""
    return "vehicle:\n  params: {" + ", ".join(f"{k}: {v}" for k, v in params.items()) + "}\n"


def measure(repeat: int) -> dict:
    """{config label: (factor, simulated s, wall s, simulated s per CPU s, steps' CPU us a boundary,
    the fallback reason of the last boundary)}, best of `repeat` by wall time, configurations in turns."""
    from gcs_tools import standalone, vehicle_loop
    from gcs_tools.scenario_tests.embedded import EmbeddedBackend
    from gcs_tools.scenario_tests.engine import run_scenario
    from gcs_tools.scenario_tests.schema import parse_text
    steps_cpu = [0.0, 0]
    run_steps = standalone.Simulation.run_steps
    last = {}

    def timed_steps(sim, n):
        c = time.process_time()
        run_steps(sim, n)
        steps_cpu[0] += time.process_time() - c
        steps_cpu[1] += 1
        last["fallback"] = sim.fallback
    best = {}
    standalone.Simulation.run_steps = timed_steps
    try:
        for _label, params, _fused in CONFIGS:   # a warm-up flight each: kernels compiled or loaded
            run_scenario(parse_text(WARMUP + _vehicle(params)), EmbeddedBackend)
        for _ in range(repeat):
            for label, params, fused in CONFIGS:
                vehicle_loop.FUSED = fused
                steps_cpu[:] = [0.0, 0]
                t0, c0 = time.perf_counter(), time.process_time()
                res = run_scenario(parse_text(MISSION_3MIN + _vehicle(params)), EmbeddedBackend)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                if not res.passed:
                    raise RuntimeError(f"{label}: the mission failed: {res.failures()}")
                row = (res.t_end / wall, res.t_end, wall, res.t_end / cpu,
                       steps_cpu[0] / max(steps_cpu[1], 1) * 1e6, last.get("fallback", ""))
                if label not in best or wall < best[label][2]:
                    best[label] = row
    finally:
        vehicle_loop.FUSED = True
        standalone.Simulation.run_steps = run_steps
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--against", default=None, help="another tree, measured first")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    columns = []
    if args.against:
        env = dict(os.environ, PYTHONPATH=os.path.abspath(args.against))
        out = subprocess.run([sys.executable, os.path.abspath(__file__), "--json", "--repeat", str(args.repeat)],
                             env=env, cwd=args.against, check=True, capture_output=True, text=True).stdout
        columns.append((args.against, json.loads(out.strip().splitlines()[-1])))
    here = measure(args.repeat)
    if args.json:
        print(json.dumps(here))
        return 0
    columns.append(("this tree", here))
    for name, rows in columns:
        print(f"{name}:")
        for label, (factor, t_end, wall, per_cpu, steps_us, why) in rows.items():
            print(f"  {label:24s} {factor:6.0f}x real time ({t_end:.1f} s in {wall:.2f} s), {per_cpu:6.0f} "
                  f"simulated s per CPU s, steps {steps_us:5.1f} us CPU a boundary"
                  + (f"  [{why}]" if why else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
