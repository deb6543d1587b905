"""tools/px4_mavsdk_tests.py: a test case whose vehicle is gone ends soon, with the vehicle's reason.

PX4's tester times its waits on the autopilot's clock, so when `sitl up` exits mid-test (a
diverged flight stops the plant) the clock stops and the test waits forever: it used to hold a
core of this shared machine for the whole --timeout (900 s) and be reported as a timeout. Real
processes here: a "vehicle" that exits and a "test" that never ends on its own.
"""
import importlib.util
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("px4_mavsdk_tests", ROOT / "tools" / "px4_mavsdk_tests.py")
runner = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(runner)


def _start(code: str, out) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", code], stdout=out, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _vehicle_and_test(tmp_path, vehicle_code: str, test_code: str):
    """The "sitl up" and the "test" processes, their output in tmp_path's sitl.log and test.log."""
    with open(tmp_path / "sitl.log", "w") as sitl_log:
        sitl = _start(vehicle_code, sitl_log)
    with open(tmp_path / "test.log", "w") as test_log:
        test = _start(test_code, test_log)
    return sitl, test


def test_vehicle_gone_stops_the_test_after_the_grace(tmp_path):
    sitl, test = _vehicle_and_test(
        tmp_path, "import sys; print('[sitl] FAILED: plant exited with status 4'); sys.exit(4)",
        "import time; print('waiting on the autopilot clock', flush=True); time.sleep(600)")
    t0 = time.monotonic()
    result, reason = runner.wait_for_test(test, sitl, timeout_s=120.0, grace_s=2.0,
                                          sitl_log=tmp_path / "sitl.log")
    waited = time.monotonic() - t0
    assert test.poll() is not None                       # stopped, not left running
    assert result == "failed"
    assert reason == "sitl up exited (status 4) before the test ended: [sitl] FAILED: plant exited with status 4"
    assert 2.0 <= waited < 20.0                          # the grace, not the timeout


def test_a_test_that_ends_by_itself_keeps_its_result(tmp_path):
    sitl, test = _vehicle_and_test(tmp_path, "import time; time.sleep(60)", "import sys; sys.exit(1)")
    try:
        assert runner.wait_for_test(test, sitl, timeout_s=60.0, grace_s=2.0,
                                    sitl_log=tmp_path / "sitl.log") == (None, "")
        assert test.returncode == 1
    finally:
        runner._stop(sitl)


def test_timeout_still_stops_a_test_whose_vehicle_runs(tmp_path):
    sitl, test = _vehicle_and_test(tmp_path, "import time; time.sleep(60)", "import time; time.sleep(600)")
    try:
        result, _ = runner.wait_for_test(test, sitl, timeout_s=1.0, grace_s=2.0, sitl_log=tmp_path / "sitl.log")
        assert result == "timeout" and test.poll() is not None
    finally:
        runner._stop(sitl)


def test_geofence_cases_start_as_px4_s_vehicle():
    """PX4's geofence tests fly "forward, north after the take-off" at 5 m/s on half stick: their
    vehicles start facing North with PX4's MPC_VEL_MANUAL (10 m/s) and ground truth in 10 ms
    blocks; other cases keep the defaults."""
    for case in ("test_multicopter_emergency_geofence.py::test_x", "test_multicopter_contingency_geofence.py::y"):
        assert runner.case_options(case) == ["--heading-deg", "0", "--param", "MPC_VEL_MANUAL=10",
                                             "--truth-every", "10"]
    assert runner.case_options("test_multicopter_rtl_with_geofence.py::test_return_direct") == []


def _fake_vehicle(port: int, script) -> threading.Thread:
    """A "vehicle" on real UDP: `script` is (wall delay [s], [pymavlink messages in one datagram])."""
    def run():
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for delay, messages in script:
                time.sleep(delay)
                s.sendto(b"".join(m.pack(mav) for m in messages), ("127.0.0.1", port))
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _heartbeat():
    return mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)


def _sys_status():
    return mavlink2.MAVLink_sys_status_message(0, 0, 0, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0)


def test_a_case_starts_at_the_first_heartbeat_in_any_frame_of_a_datagram():
    """The runner starts a case at the vehicle's first HEARTBEAT on the API link (PX4's tests
    connect so; `sitl up` sends none there before its vehicle answers: fc_process.BOOT_LINKS),
    here the second frame of a datagram after a SYS_STATUS alone."""
    port = runner._free_udp_port()
    _fake_vehicle(port, [(0.2, [_sys_status()]), (1.0, [_sys_status(), _heartbeat()])])
    t0 = time.monotonic()
    assert runner.wait_for_vehicle(port, 10.0)
    waited = time.monotonic() - t0
    assert 1.1 <= waited < 5.0, waited   # the heartbeat's 1.2 s, not the SYS_STATUS's 0.2 s


def test_a_vehicle_that_sends_no_heartbeat_is_not_started():
    port = runner._free_udp_port()
    _fake_vehicle(port, [(0.1, [_sys_status()]), (0.3, [_sys_status(), _sys_status()])])
    t0 = time.monotonic()
    assert not runner.wait_for_vehicle(port, 1.5)
    assert 1.5 <= time.monotonic() - t0 < 4.0
