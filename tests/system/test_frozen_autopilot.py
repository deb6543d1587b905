"""Issue 24's kill matrix, the autopilot:STOP cell: a stopped autopilot (SIGSTOP) cannot say so
itself, and in lockstep the whole simulation holds with it, so a GCS saw only heartbeat
silence. The launcher watches its children's process state and tells the ground stations in
the vehicle's name, once when the autopilot is frozen and once when it runs again."""
from __future__ import annotations

import os
import signal
import sys
import time

import pytest
from sitl_process import GroundStation, M, free_port
from test_split import spawn  # noqa: F401  (the fixture: launched processes, always killed)

from quadwire.transport import free_port_pair

PY = sys.executable


def _paced_vehicle(spawn):
    """`sitl up` paced to 1x with a GCS link, ready and heartbeating: (launched, ground station)."""
    gcs_port, port = free_port(), free_port_pair()
    gcs = GroundStation(gcs_port)
    up = spawn([PY, "-m", "gcs_tools.launcher", "up", "--speed", "1", "--controller", "ekf-lqr",
                "--port", str(port), "--vehicle", f"v{port}", "--gcs", f"127.0.0.1:{gcs_port}"])
    gcs.connect()
    up.wait_line(r"\[plant\] autopilot ready after", 30)
    gcs.recv("HEARTBEAT", timeout=10)
    return up, gcs


def test_a_stopped_autopilot_is_reported_to_the_gcs_within_1_s_and_so_is_its_return(spawn):
    up, gcs = _paced_vehicle(spawn)
    try:
        pid = up.child_pids()["autopilot"]
        os.kill(pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        frozen = gcs.recv("STATUSTEXT", lambda m: m.text.startswith("Autopilot frozen"), 5)
        t_frozen = time.monotonic() - t_stop
        time.sleep(1.0)
        os.kill(pid, signal.SIGCONT)
        t_cont = time.monotonic()
        back = gcs.recv("STATUSTEXT", lambda m: m.text.startswith("Autopilot running again"), 5)
        t_back = time.monotonic() - t_cont
        gcs.recv("HEARTBEAT", timeout=5)  # the autopilot itself talks again
    finally:
        gcs.close()
    print(f"autopilot SIGSTOP: GCS told after {t_frozen:.3f} s; SIGCONT: after {t_back:.3f} s ({back.text!r})")
    assert frozen.severity == M.MAV_SEVERITY_EMERGENCY
    assert frozen.text == "Autopilot frozen: stopped by a signal"
    assert back.severity == M.MAV_SEVERITY_NOTICE
    assert back.text.endswith(" s") and 1.0 <= float(back.text.split()[-2]) < 3.0
    assert t_frozen < 1.0 and t_back < 1.0
    assert "[sitl] autopilot frozen (pid" in up.output


@pytest.mark.slow
def test_a_stopped_launcher_is_reported_to_the_gcs_by_the_autopilot(spawn):
    """The kill matrix's launcher:STOP cell: the vehicle flies on (its processes do not need the
    launcher), but Ctrl-C and the output forwarding are gone, so the autopilot says so."""
    up, gcs = _paced_vehicle(spawn)
    try:
        os.kill(up.proc.pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        try:
            frozen = gcs.recv("STATUSTEXT", lambda m: m.text.startswith("Launcher frozen"), 5)
            t_frozen = time.monotonic() - t_stop
            time.sleep(1.0)
        finally:
            os.kill(up.proc.pid, signal.SIGCONT)
        back = gcs.recv("STATUSTEXT", lambda m: m.text.startswith("Launcher running again"), 5)
    finally:
        gcs.close()
    print(f"launcher SIGSTOP: GCS told after {t_frozen:.3f} s ({frozen.text!r}); then {back.text!r}")
    assert frozen.severity == M.MAV_SEVERITY_WARNING and frozen.text == "Launcher frozen: stopped by a signal"
    assert back.severity == M.MAV_SEVERITY_INFO and 1.0 <= float(back.text.split()[-2]) < 3.0
    assert t_frozen < 1.0
