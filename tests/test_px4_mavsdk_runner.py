"""tools/px4_mavsdk_tests.py: a test case whose vehicle is gone ends soon, with the vehicle's reason.

PX4's tester times its waits on the autopilot's clock, so when `sitl up` exits mid-test (a
diverged flight stops the plant) the clock stops and the test waits forever: it used to hold a
core of this shared machine for the whole --timeout (900 s) and be reported as a timeout. Real
processes here: a "vehicle" that exits and a "test" that never ends on its own.
"""
import importlib.util
import subprocess
import sys
import time
from pathlib import Path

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
