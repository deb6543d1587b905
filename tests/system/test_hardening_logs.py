"""The kill matrix (issue 13, break 5): plant, autopilot or launcher x SIGTERM or SIGKILL x real
time or lockstep. The plant streams its `--log` to disk as it flies (`sitl.cycle.RowStream`,
bounded memory); in every cell the log left behind is readable (`sitl.plant_process.read_log`:
the .npz, or the stream if the plant was SIGKILLed) and holds every step up to the last ground
truth block an observer heard before the kill (blocks of 100 ms), with no process left over."""
from __future__ import annotations

import contextlib
import errno
import os
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from sitl_process import M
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
@pytest.mark.slow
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


# --------------------------------------------------------------------------- log write faults (issue 24, item 6)

def _tmpfs(path, size: str):
    """A tmpfs of `size` mounted at `path` (skips without the right to mount); unmount with `_umount`."""
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {r.stderr.decode().strip()}")
    return path


def _umount(path) -> None:
    subprocess.run(["umount", "-l", str(path)], capture_output=True)


def _texts(gcs) -> list[str]:
    return [m.text for m in gcs.log if m.get_type() == "STATUSTEXT"]


def _logging_bits(gcs) -> list[tuple[bool, bool]]:
    """(present, healthy) of SYS_STATUS's logging bit, every SYS_STATUS received in order."""
    bit = M.MAV_SYS_STATUS_LOGGING
    return [(bool(m.onboard_control_sensors_present & bit), bool(m.onboard_control_sensors_health & bit))
            for m in gcs.log if m.get_type() == "SYS_STATUS"]


def test_log_file_full_disk_keeps_the_bytes_and_resumes(tmp_path):
    """A LogFile on a full 64 kB tmpfs: write() and flush() return at once, the error is the OS's
    (ENOSPC), the bytes wait in memory; once space is freed the retry writes them all, in order."""
    from autopilot.logs.log_store import RETRY_S, LogFile
    disk = _tmpfs(tmp_path / "disk", "64k")
    try:
        filler = disk / "filler"
        fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
        with contextlib.suppress(OSError):  # fill the disk
            while True:
                os.write(fd, b"\0" * 4096)
        os.close(fd)
        log = LogFile(disk / "a.ulg")
        data = bytes(range(256)) * 160  # 40 kB
        t0 = time.perf_counter()
        log.write(data)
        log.flush()
        assert time.perf_counter() - t0 < 0.01
        end = time.monotonic() + 2
        while log.error is None and time.monotonic() < end:
            time.sleep(0.01)
        assert log.error == os.strerror(errno.ENOSPC)
        assert 0 < log.pending <= len(data)
        filler.unlink()
        end = time.monotonic() + RETRY_S + 2
        while log.pending and time.monotonic() < end:
            time.sleep(0.02)
        assert log.pending == 0 and log.error is None
        log.close()
        assert log.wait(2)
        assert (disk / "a.ulg").read_bytes() == data
    finally:
        _umount(disk)


def test_log_file_put_back_when_its_folder_is_removed(tmp_path):
    """The folder of an open LogFile removed: within CHECK_S (+ slack) the file is back at its path
    with every byte written before and after."""
    from autopilot.logs.log_store import CHECK_S, LogFile
    folder = tmp_path / "logs" / "2026-01-01"
    folder.mkdir(parents=True)
    log = LogFile(folder / "a.tlog")
    log.write(b"before ")
    log.flush()
    time.sleep(0.05)
    shutil.rmtree(tmp_path / "logs")
    t0 = time.monotonic()
    while log.restored == 0 and time.monotonic() - t0 < 2:
        time.sleep(0.005)
    assert log.restored == 1 and time.monotonic() - t0 < CHECK_S + 0.2
    log.write(b"after")
    log.close()
    assert log.wait(2)
    assert (folder / "a.tlog").read_bytes() == b"before after"


def _fly_and_watch(gcs, timeout: float = 60.0) -> None:
    from test_flight_logs import _fly_short_mission
    _fly_short_mission(gcs, alt=3.0, north=3.0, timeout=timeout)


def test_full_disk_is_told_once_and_the_vehicle_flies_on(tmp_path):
    """The log folder on a 256 kB tmpfs (the .ulg fills it in a few seconds of flight): the
    standalone vehicle flies its whole mission and disarms, alive; "Logging failed: No space left
    on device" comes once, SYS_STATUS's logging bit turns unhealthy (present from the start)."""
    from sitl_process import GroundStation, standalone
    # 256 kB, not the 1 MB of #24: since #23's 50 Hz float32 quadpilot_* topics this flight's
    # whole .ulg is ~470 kB (it was ~6 MB) and its .tlog ~110 kB, so 1 MB never filled.
    disk = _tmpfs(tmp_path / "logs", "256k")
    try:
        with standalone("--log-dir", str(disk), speed=10) as (proc, gcs_port, _api):
            gcs = GroundStation(gcs_port)
            try:
                gcs.connect()
                _fly_and_watch(gcs)
                gcs.recv("SYS_STATUS", timeout=5)
                assert proc.poll() is None
            finally:
                gcs.close()
        failed = [t for t in _texts(gcs) if t.startswith("Logging failed")]
        assert failed == ["Logging failed: No space left on device"], _texts(gcs)
        bits = _logging_bits(gcs)
        assert bits[0] == (True, True) and (True, False) in bits, bits
    finally:
        _umount(disk)


@pytest.mark.slow
def test_file_size_limit_is_told_and_the_vehicle_flies_on(tmp_path):
    """RLIMIT_FSIZE of 256 kB on the vehicle (``ulimit -f``): EFBIG ("File too large") is told
    once and the mission is flown to the end; the .ulg ends at the limit."""
    from sitl_process import GroundStation, free_port
    logs = tmp_path / "logs"
    gcs_port, api_port = free_port(), free_port()
    # 256 kB, not the 512 kB of #24: since #23's 50 Hz float32 quadpilot_* topics this flight's
    # whole .ulg is ~470 kB (it was ~6 MB), so 512 kB was never reached.
    limit = 256 << 10

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    cmd = [sys.executable, "-m", "gcs_tools.standalone", "--speed", "10", "--controller", "ekf_lqr",
           "--gcs", f"127.0.0.1:{gcs_port}", "--api", f"127.0.0.1:{api_port}", "--log-dir", str(logs)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=limited)
    gcs = GroundStation(gcs_port)
    try:
        gcs.connect()
        _fly_and_watch(gcs)
        assert proc.poll() is None
    finally:
        gcs.close()
        proc.terminate()
        err = proc.communicate(timeout=20)[1].decode()
    assert "Traceback" not in err, err
    failed = [t for t in _texts(gcs) if t.startswith("Logging failed")]
    assert failed == ["Logging failed: File too large"], _texts(gcs)
    (ulg,) = logs.glob("*/*.ulg")
    assert ulg.stat().st_size == limit


@pytest.mark.slow
def test_removed_log_folder_is_told_within_a_second_and_nothing_is_lost(tmp_path):
    """The whole log folder removed in flight: "Log folder removed: log restored" within 1 s of
    the removal; the .ulg after the flight holds the whole flight (pyulog reads it; its last
    vehicle_status is disarmed, its rows reach the landing)."""
    from pyulog import ULog
    from sitl_process import GroundStation, standalone
    logs = tmp_path / "logs"
    with standalone("--log-dir", str(logs), speed=5) as (_proc, gcs_port, _api):
        gcs = GroundStation(gcs_port)
        try:
            gcs.connect()
            from test_flight_logs import _fly_short_mission
            _fly_short_mission(gcs, alt=3.0, north=3.0, wait_disarm=False)
            time.sleep(1.0)
            shutil.rmtree(logs)
            t0 = time.monotonic()
            gcs.recv("STATUSTEXT", lambda m: m.text == "Log folder removed: log restored", 5)
            told_s = time.monotonic() - t0
            gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not gcs.armed(m), 60)
            time.sleep(0.5)
        finally:
            gcs.close()
    assert told_s < 1.0, told_s
    assert [t for t in _texts(gcs) if t.startswith("Logging failed")] == []
    assert _texts(gcs).count("Log folder removed: log restored") == 1  # one text for the pair
    (ulg,) = logs.glob("*/*.ulg")
    u = ULog(str(ulg))
    status = next(d for d in u.data_list if d.name == "vehicle_status").data
    assert status["arming_state"][-1] == 1  # disarmed: the log reaches the end of the flight
    pos = next(d for d in u.data_list if d.name == "vehicle_local_position").data
    t = pos["timestamp"] * 1e-6
    assert np.all(np.diff(t) > 0) and np.max(np.diff(t)) < 0.2  # no gap where the folder went
    print(f"removal told after {told_s * 1e3:.0f} ms; .ulg {ulg.stat().st_size} bytes, rows to t = {t[-1]:.2f} s")


def test_a_sigkilled_launcher_leaves_no_key_behind(spawn, tmp_path, monkeypatch):
    """The run key lives in an unlinked file held by the launcher's descriptor: readable through
    the printed /proc/<pid>/fd path while the run lives (the processes authenticate with it), no
    named key file anywhere in the temporary folder, and after a SIGKILL of the launcher the key
    is gone (no file to clean up, nothing to read)."""
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # the launcher's temporary folder: ours alone
    port = free_port_pair()
    up = spawn([PY, "-m", "gcs_tools.launcher", "up", "--realtime", "--controller", "ekf-lqr", "--port", str(port),
                "--vehicle", f"k{port}", "--gcs", "", "--api", "", "--no-log"])
    _, m = up.wait_line(r"\[sitl\] bus key: (\S+)", 60)
    path = m.group(1)
    assert path.startswith(f"/proc/{up.proc.pid}/fd/"), path
    assert len(transport.read_bus_key(path)) == 16
    assert list(tmp_path.iterdir()) == []
    pids = up.child_pids()
    up.wait_line(r"messages signed and checked", 60)
    os.kill(up.proc.pid, signal.SIGKILL)
    up.wait(10)
    assert not os.path.exists(path)
    end = time.monotonic() + 20
    while time.monotonic() < end and any(_alive(p) for p in pids.values()):
        time.sleep(0.05)
    assert not any(_alive(p) for p in pids.values())
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("who,sig,text", [
    ("plant", "TERM", "Simulator stopped"),
    pytest.param("autopilot", "TERM", "Autopilot stopped (SIGTERM)", marks=pytest.mark.slow),
    pytest.param("plant", "STOP", "Simulation on hold: no sensor sample for 0.5 s", marks=pytest.mark.slow)])
def test_the_gcs_is_told_within_a_second_when_a_process_stops(spawn, who, sig, text):
    """The kill matrix's cells where the autopilot can still speak (bench/fault_matrix.py has all):
    a SIGTERMed plant or autopilot, a SIGSTOPped lockstep plant: a STATUSTEXT within 1 s."""
    from sitl_process import GroundStation, free_port
    gcs_port, port = free_port(), free_port_pair()
    gcs = GroundStation(gcs_port)
    up = spawn([PY, "-m", "gcs_tools.launcher", "up", "--controller", "ekf-lqr", "--port", str(port),
                "--vehicle", f"s{port}", "--gcs", f"127.0.0.1:{gcs_port}", "--api", "", "--no-log", "--grace", "1"])
    try:
        gcs.connect()
        pids = up.child_pids()
        gcs.recv("ATTITUDE", lambda m: m.time_boot_ms > 1000, 30)
        t0 = time.monotonic()
        os.kill(pids[who], getattr(signal, f"SIG{sig}"))
        try:
            got = gcs.recv("STATUSTEXT", lambda m: m.text.startswith(text), 5)
            told_s = time.monotonic() - t0
        finally:
            if sig == "STOP":
                os.kill(pids[who], signal.SIGCONT)
    finally:
        gcs.close()
    limit = 1.0 + (0.5 if sig == "STOP" else 0.0)  # a pause is a pause after PAUSED_AFTER_S (0.5 s)
    assert told_s < limit, (got.text, told_s)
    print(f"{who} SIG{sig}: {got.text!r} after {told_s * 1e3:.0f} ms")
