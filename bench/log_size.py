"""Flight log size: the .ulg of a flight at the default profile and at QP_LOG_FULL 1, in one run.

    python bench/log_size.py                 # 20 s flown in process per profile, scaled to 145 s
    python bench/log_size.py --seconds 60
    python bench/log_size.py --demo          # and the real `gcs demo` (its 145 s flight), default profile

In process: the one-process SITL (`gcs_tools.standalone.make_simulation`) with the vehicle's
own logger (`attach_flight_logs`, as `sitl up` and the standalone vehicle log), armed, a
take-off to 5 m, then hovering; step boundaries every 10 ms. A log's size grows with the
time flown, not with the path (fixed-size rows at fixed rates), so the bytes per simulated
second times 145 s is the demo's log (the demo flies 145 s from arming to disarm). Printed:
what was measured (bytes, seconds) and the scaled figure. Goal (issue 23): the demo's .ulg
<= 6 MB at the default profile (it was 54 MB, quadpilot_* as doubles at 1 kHz).
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
DEMO_S = 145.0


def fly_logged(seconds: float, full: bool, root: Path) -> tuple[int, float]:
    """(bytes of the .ulg, simulated seconds it covers) of an in-process flight."""
    from autopilot.logs.log_store import attach_flight_logs
    from autopilot.mavlink.dialect import mavlink2 as M
    from autopilot.parameters import ParameterRegistry
    from gcs_tools.standalone import make_simulation

    class NoEndpoint:
        tap = None

    params = ParameterRegistry()
    params.set("QP_LOG_FULL", int(full))
    sim = make_simulation(params, seed=1)
    sim.logger = attach_flight_logs(sim.vehicle, NoEndpoint(), root, 0.0)
    t_armed = None
    for b in range(int(round((seconds + 0.5) * 100))):
        if b == 50:
            for msg in (M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
                        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan,
                                                       math.nan, math.nan, params["QP_HOME_ALT"] + 5.0)):
                assert sim.handle(msg, 0.0)[0].result == M.MAV_RESULT_ACCEPTED
            t_armed = sim.t
        sim.run_steps(10)
        sim.poll(0.0)
        sim.logger.observe(sim.t, sim.vehicle)
    sim.logger.close()
    ulg, = root.rglob("*.ulg")
    return ulg.stat().st_size, sim.t - t_armed


def demo_size() -> int:
    with tempfile.TemporaryDirectory() as out:
        subprocess.run([sys.executable, "-m", "gcs_tools.cli", "demo", "--out", out], check=True, cwd=HERE,
                       env=dict(os.environ, PYTHONPATH=str(HERE)), stdout=subprocess.DEVNULL)
        return (Path(out) / "flight.ulg").stat().st_size


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds flown per profile")
    ap.add_argument("--demo", action="store_true", help="also run `gcs demo` and print its flight.ulg")
    args = ap.parse_args(argv)
    print(f"{'profile':34s} {'measured':>22s} {'per s':>10s} {'x 145 s (demo)':>16s}")
    for label, full in (("default (QP_LOG_FULL 0)", False), ("full (QP_LOG_FULL 1, 1 kHz doubles)", True)):
        with tempfile.TemporaryDirectory() as d:
            size, flown = fly_logged(args.seconds, full, Path(d))
        print(f"{label:34s} {size / 1e6:9.2f} MB in {flown:6.2f} s {size / flown / 1e3:7.1f} kB "
              f"{size / flown * DEMO_S / 1e6:13.2f} MB")
    if args.demo:
        print(f"gcs demo flight.ulg (default profile, measured): {demo_size() / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
