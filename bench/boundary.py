"""The 10 ms boundary's cost, and its bytes, in this tree and another, in one run.

    python bench/boundary.py                        # this tree
    python bench/boundary.py --against /work/main   # and main, in turns, side by side
    python bench/boundary.py --against-rev eb2c538  # and that commit of this repository (git archive)

Per tree, in a fresh interpreter (PYTHONPATH the tree):

* the 3-minute embedded mission of bench/scenarios.py (after its warm-up flight and one
  untimed run of it, which pays the process's one-offs: the scipy.interpolate import and the
  corner shapes of its turns, 1-2 s that made up most of the first run's CPU per boundary):
  real-time factor, wall time per boundary, and the sha256 of its MAVLink log (both
  directions, every frame and its simulation time: the same digest in both trees = the same
  bytes on the wire);
* the session of tests/autopilot/mavlink/test_wire_recording.py: every stream on, the links of
  `sitl up` (the API link on PX4's onboard profile), so the boundary a user of `sitl up` with
  QGC and MAVSDK pays: wall time per boundary and the session's digest;
* the parts the issue names, per call: `TelemetryScheduler.due` at 100 Hz boundaries with
  `sitl up`'s links and the rates the scenario ground station asks for on the GCS link (some
  faster, most off), `GeodeticOrigin.to_global` (pymap3d before issue 23) and the embedded
  backend's finiteness check.

Medians over --rounds; the trees take turns so a swing of the host's load hits both. On a
loaded host the wall figures move with the load; the CPU figures (the process's CPU time per
boundary) move less.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, math, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
from scenarios import MISSION_3MIN, WARMUP
from gcs_tools.scenario_tests.embedded import EmbeddedBackend
from gcs_tools.scenario_tests.engine import run_scenario
from gcs_tools.scenario_tests.schema import parse_text
from autopilot.frames import GeodeticOrigin
from autopilot.mavlink.telemetry import TelemetryScheduler

run_scenario(parse_text(WARMUP), EmbeddedBackend)
run_scenario(parse_text(MISSION_3MIN), EmbeddedBackend)   # its one-offs (scipy.interpolate, the corners' shapes)
t0, c0 = time.perf_counter(), time.process_time()
res = run_scenario(parse_text(MISSION_3MIN), EmbeddedBackend)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
assert res.passed, res.failures()

def per_call(fn, n):
    t0 = time.perf_counter()
    for k in range(n):
        fn(k)
    return (time.perf_counter() - t0) / n * 1e6

sys.path.insert(0, sys.argv[2])
from test_wire_recording import record
from autopilot.mavlink.telemetry import ONBOARD_RATES_HZ
from gcs_tools.scenario_tests.ground import GroundStation
record()
t0, c0 = time.perf_counter(), time.process_time()
session = record()
session_wall, session_cpu = time.perf_counter() - t0, time.process_time() - c0

sched = TelemetryScheduler()            # sitl up's links: 0 GCS, 1 API (onboard profile)
sched.links = [0, 1]
sched.use_profile(1, ONBOARD_RATES_HZ)
for mid, hz in GroundStation.STREAMS_HZ.items():   # what a ground station asks on its link
    sched.set_interval(mid, 1e6 / hz, 0.0, link=0)
for mid in GroundStation.STREAMS_OFF:
    sched.set_interval(mid, -1, 0.0, link=0)
o = GeodeticOrigin(47.397742, 8.545594, 488.0)
state = np.linspace(0.0, 1.0, 12)
check_old = lambda k: np.all(np.isfinite(state))
check_new = lambda k: all(map(math.isfinite, state.tolist()))
print(json.dumps({"factor": res.t_end / wall, "us_per_boundary": wall / (res.t_end / 0.01) * 1e6,
                  "cpu_factor": res.t_end / cpu, "cpu_us_per_boundary": cpu / (res.t_end / 0.01) * 1e6,
                  "session_cpu_us": session_cpu / (session.t_end / 0.01) * 1e6,
                  "digest": res.digest[:16],
                  "session_us": session_wall / (session.t_end / 0.01) * 1e6, "session_digest": session.digest[:16],
                  "due_us": per_call(lambda k: sched.due(k * 0.01), 20000),
                  "to_global_us": per_call(lambda k: o.to_global(0.1 * k, 5.0, 10.0), 2000),
                  "isfinite_numpy_us": per_call(check_old, 20000), "isfinite_scalar_us": per_call(check_new, 20000)}))
"""

ROWS = (("3-min mission, x real time", "factor", "{:.0f}"), ("us per 10 ms boundary", "us_per_boundary", "{:.0f}"),
        ("  per CPU second, x real time", "cpu_factor", "{:.0f}"),
        ("  CPU us per boundary", "cpu_us_per_boundary", "{:.0f}"),
        ("every stream, 2 links [us/bnd]", "session_us", "{:.0f}"),
        ("  CPU us per boundary", "session_cpu_us", "{:.0f}"),
        ("TelemetryScheduler.due [us]", "due_us", "{:.2f}"),
        ("GeodeticOrigin.to_global [us]", "to_global_us", "{:.2f}"),
        ("np.all(np.isfinite(x)) [us]", "isfinite_numpy_us", "{:.2f}"),
        ("scalar isfinite [us]", "isfinite_scalar_us", "{:.2f}"))


def measure(tree: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(HERE / "bench"), str(HERE / "tests/autopilot/mavlink")],
                         env=dict(os.environ, PYTHONPATH=str(tree)),
                         cwd=tree, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--against", type=Path, default=None, help="another tree (e.g. /work/main)")
    ap.add_argument("--against-rev", default=None, metavar="REV",
                    help="a commit of this repository instead, unpacked into a temporary tree (git archive)")
    args = ap.parse_args(argv)
    if args.against_rev is None:
        return compare([HERE] + ([args.against.resolve()] if args.against else []), args.rounds)
    tmp = Path(tempfile.mkdtemp(prefix="boundary-"))
    try:
        archive = subprocess.run(["git", "-C", str(HERE), "archive", args.against_rev], check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
        print(f"{args.against_rev} unpacked into {tmp}")
        return compare([HERE, tmp], args.rounds)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def compare(trees: list[Path], rounds: int) -> int:
    """Every tree measured `rounds` times, in turns; the medians side by side."""
    runs = {t: [] for t in trees}
    for _ in range(rounds):
        for t in trees:
            runs[t].append(measure(t))
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; medians of {rounds} rounds")
    print(f"{'':32s}" + "".join(f"{str(t):>26s}" for t in trees))
    for label, key, fmt in ROWS:
        print(f"{label:32s}" + "".join(f"{fmt.format(statistics.median(r[key] for r in runs[t])):>26s}" for t in trees))
    same = True
    for label, key in (("mission log sha256 (16 hex)", "digest"), ("session log sha256 (16 hex)", "session_digest")):
        digests = [sorted({r[key] for r in runs[t]}) for t in trees]
        print(f"{label:32s}" + "".join(f"{','.join(d):>26s}" for d in digests))
        same = same and all(d == digests[0] for d in digests)
    if len(trees) > 1:
        print("same bytes on the wire: " + ("yes" if same else "NO"))
        a, b = (statistics.median(r["cpu_us_per_boundary"] for r in runs[t]) for t in trees[:2])
        print(f"CPU us per boundary of the mission, this tree over the other: {a / b:.2f} ({b / a:.2f}x faster)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
