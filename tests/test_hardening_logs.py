"""The kill matrix (issue 13, break 5): plant, autopilot or launcher x SIGTERM or SIGKILL x real
time or lockstep. The plant streams its `--log` to disk as it flies (`sitl.cycle.RowStream`,
bounded memory); in every cell the log left behind is readable (`sitl.plant_process.read_log`:
the .npz, or the stream if the plant was SIGKILLed) and holds every step up to the last ground
truth block an observer heard before the kill (blocks of 100 ms), with no process left over."""
from __future__ import annotations

import os
import signal
import sys
import threading
import time

import numpy as np
import pytest
from test_split import spawn  # noqa: F401  (the fixture: launched processes, always killed)

from quadwire import transport, wire
from quadwire.transport import free_port_pair
from sitl.plant_process import read_log, stream_path

PY = sys.executable
FAST = {("plant", "KILL", "realtime"), ("launcher", "KILL", "lockstep"), ("autopilot", "KILL", "realtime"),
        ("launcher", "TERM", "realtime")}
CELLS = [(who, sig, clock) for who in ("plant", "autopilot", "launcher") for sig in ("TERM", "KILL")
         for clock in ("realtime", "lockstep")]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is not running
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("who,sig,clock", [
    c if c in FAST else pytest.param(*c, marks=pytest.mark.slow) for c in CELLS])
def test_kill_matrix_leaves_a_readable_log(spawn, tmp_path, who, sig, clock):
    port = free_port_pair()
    log = str(tmp_path / "flight.npz")
    clock_args = ["--realtime"] if clock == "realtime" else ["--speed", "2"]
    up = spawn([PY, "-m", "gcs_tools.launcher", "up", *clock_args, "--controller", "ekf-lqr", "--port", str(port),
                "--vehicle", f"k{port}", "--gcs", "", "--api", "", "--log", log, "--grace", "1"])
    keys = wire.Keys(f"k{port}")
    last_t = [None]
    lock = threading.Lock()

    def on_truth(sample):
        _run, _k0, rows = wire.decode_truth(sample.payload.to_bytes())
        with lock:
            last_t[0] = float(rows[-1, wire.TRUTH_T])

    session = transport.open_session(transport.make_config(transport.observer_endpoints(port)))
    try:
        session.declare_subscriber(keys.truth, on_truth)
        pids = up.child_pids()
        up.wait_line(r"\[plant\] autopilot ready", 60)
        time.sleep(1.5)
        with lock:
            heard = last_t[0]
        target = {"plant": pids["plant"], "autopilot": pids["autopilot"], "launcher": up.proc.pid}[who]
        os.kill(target, getattr(signal, f"SIG{sig}"))
        if who != "launcher":
            up.wait(30)
        end = time.monotonic() + 30
        while time.monotonic() < end and any(_alive(p) for p in pids.values()):
            time.sleep(0.05)
        assert not any(_alive(p) for p in pids.values()), f"a process outlived the kill:\n{up.output}"
    finally:
        session.close()
    assert heard is not None, up.output
    flight = read_log(log)
    t = flight["t"]
    assert len(t) and np.all(np.diff(t) > 0)
    assert t[-1] >= heard - 1e-9, (t[-1], heard, up.output[-1500:])  # nothing the bus saw is missing
    assert flight["state"].shape == (len(t), 12) and np.isfinite(flight["state"]).all()
    if os.path.exists(log):  # the plant finished its log: the stream was folded into it
        assert not os.path.exists(stream_path(log))
    else:
        assert who == "plant" and sig == "KILL", up.output[-1500:]
    print(f"{who} SIG{sig} {clock}: log to t = {t[-1]:.3f} s, last truth heard {heard:.3f} s, "
          f"{'npz' if os.path.exists(log) else 'stream'}")
