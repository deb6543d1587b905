"""The bare flight-controller shell after a stall (issue 22): a paper flight on the real-time
split (`sitl up --scenario`), its autopilot (`autopilot.shells.fc_shell.FcShell`) stopped by
SIGSTOP for --stop seconds at --at seconds (wall), then flown to the end.

    python bench/fc_stall.py                        # surveillance, LMI, 0.3 s at 3 s, 3 runs
    python bench/fc_stall.py --stop 0.05 0.3 --runs 2
    FC_STALL_VERBOSE=1 python bench/fc_stall.py --runs 1   # with each run's output

Printed per run: how long the plant cut the thrust (simulated time from the cut to the
autopilot's first command after it), the plant's summary figures (commands late, steps without
a command on time, the waits for the autopilot and their wall time) and the largest distance
of the flown position from the one-process flight of the same seed in the 2 s after the cut
and over the whole flight [m]. The load average is printed first and after each run: the
figures move with it.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from gcs_tools.paper_flights import load_scenario  # noqa: E402
from gcs_tools.simulate import simulate  # noqa: E402
from quadwire.transport import free_port_pair  # noqa: E402


def _children(pid: int) -> dict[str, int]:
    """The launcher's processes by role, from their command lines."""
    out = subprocess.run(["ps", "-eo", "pid,ppid,args"], capture_output=True, text=True).stdout
    found = {}
    for line in out.splitlines()[1:]:
        p, ppid, args = line.split(None, 2)
        if int(ppid) == pid:
            found["autopilot" if " autopilot" in args else "plant"] = int(p)
    return found


def run_once(scenario: str, controller: str, at: float, stop: float, work: str, duration: float) -> dict:
    """One flight of `duration` s, the autopilot stopped `stop` s at `at` s of wall time after its start."""
    port = free_port_pair()
    log = os.path.join(work, f"flight{port}.npz")
    argv = [sys.executable, "-m", "gcs_tools.launcher", "up", "--scenario", scenario, "--controller", controller,
            "--port", str(port), "--vehicle", f"b{port}", "--log", log, "--duration", str(duration)]
    up = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO)
    lines = []
    for line in up.stdout:
        lines.append(line)
        if "flying run" in line:
            break
    time.sleep(at)
    pid = _children(up.pid)["autopilot"]
    os.kill(pid, signal.SIGSTOP)
    time.sleep(stop)
    os.kill(pid, signal.SIGCONT)
    lines += up.stdout.readlines()
    up.wait(60)
    text = "".join(lines)
    figures = dict(re.findall(r"(late|missing|overruns) (\d+)", text.split("real time", 1)[-1]))
    waits = re.search(r"waited for the autopilot (\d+) times \(([\d.]+) s\)", text)
    cut = re.findall(r"thrust cut at t = ([\d.]+) s", text)
    back = re.findall(r"autopilot back at t = ([\d.]+) s", text)
    return dict(text=text, log=log, late=figures.get("late"), steps_missing=figures.get("missing"),
                waits=waits and waits.groups(), cut=float(back[0]) - float(cut[0]) if cut and back else 0.0,
                t_cut=float(cut[0]) if cut else None)


def distance(log: str, scenario: str, controller: str, t_stop: float) -> tuple[float, float]:
    """Largest distance of the flown position from the one-process flight's [m]: in the 2 s after
    simulation time `t_stop`, and over the whole flight."""
    flown = np.load(log)
    s = load_scenario(scenario)
    t = flown["t"]
    ref = np.asarray(simulate(s.plant(seed=0), s.flight_controller(controller.replace("-", "_")), len(t)).state)
    n = min(len(t), len(ref))
    t = t[:n]
    d = np.linalg.norm(flown["state"][:n, :3] - ref[:n, :3], axis=1)
    after = (t >= t_stop) & (t < t_stop + 2.0)
    return float(d[after].max()) if after.any() else float("nan"), float(d.max())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="surveillance")
    ap.add_argument("--controller", default="lmi")
    ap.add_argument("--at", type=float, default=3.0, help="wall seconds after 'flying run' (default 3)")
    ap.add_argument("--stop", type=float, nargs="+", default=[0.3], help="SIGSTOP lengths [s] (default 0.3)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=8.0, help="seconds flown (default 8)")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f}; {args.scenario}, {args.controller}, stop at {args.at:g} s wall")
    with tempfile.TemporaryDirectory() as work:
        for stop in args.stop:
            for i in range(args.runs):
                r = run_once(args.scenario, args.controller, args.at, stop, work, args.duration)
                if os.environ.get("FC_STALL_VERBOSE"):
                    print(r["text"])
                near, whole = distance(r["log"], args.scenario, args.controller, r["t_cut"] or args.at)
                waits = f"{r['waits'][0]} ({r['waits'][1]} s)" if r["waits"] else "none"
                print(f"stop {stop:g} s run {i}: thrust cut {r['cut'] * 1e3:.0f} ms (simulated); plant: late "
                      f"{r['late']}, steps without a command on time {r['steps_missing']}, waits {waits}; "
                      f"off the one-process flight: {near:.3f} m in the 2 s after, {whole:.3f} m overall "
                      f"(load {os.getloadavg()[0]:.1f})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
