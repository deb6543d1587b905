"""Run PX4's MAVSDK integration tests against `sitl up`, one fresh vehicle per test case.

    python tools/px4_mavsdk_tests.py /work/px4_mavsdk_tests                # every test case
    python tools/px4_mavsdk_tests.py DIR -k offboard --speed 2 --timeout 600
    python tools/px4_mavsdk_tests.py DIR --markdown results.md             # also a table file
    python tools/px4_mavsdk_tests.py DIR -k imu --param QP_NAV_SRC=1       # sitl up --param for each

PX4's tests (PX4-Autopilot ``test/mavsdk_tests``, the Python files) are not ours: fetch them into
a folder outside the project and point this script at it. They need the native MAVSDK 4 binding
(``mavsdk==4.0.6``, import name ``mavsdk`` like the gRPC 3.x one, so it lives in its own venv:
``--python /work/venv-px4/bin/python``). Like PX4's ``mavsdk_test_runner.py``, each test case
gets its own vehicle: `sitl up` on a free Zenoh port and a free API port, the test connects with
``--url udpin://0.0.0.0:PORT`` once the vehicle heartbeats there (`wait_for_vehicle`), the
vehicle is stopped after it. A test case that runs longer
than ``--timeout`` wall seconds is stopped and counted as a timeout. One whose `sitl up` exits
before it ends (a diverged flight stops the plant, and PX4's tester then waits on a stopped
autopilot clock) is stopped 30 s later and counted as failed, with the vehicle's reason. A
script-style test (no pytest test functions, a ``--url`` option: ``test_mavlink_param_validation.py``) is run as a
script with this interpreter, which has pymavlink.

A test case that PX4's CI starts on a vehicle of its own (a start heading, no GNSS fix at boot:
its configs/sih-sitl.json) gets the same from `sitl up` (CASE_OPTIONS). Test cases of airframes
or hardware quadpilot does not simulate are listed as excluded, with
the reason, and not run (``--all`` runs them too). The table printed at the end has one row per
test case: result (passed, failed, error, timeout, excluded) and the first failure's message.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from quadwire.transport import free_port_pair

HERE = Path(__file__).resolve().parent.parent
VEHICLE_GONE_GRACE_S = 30.0
"""Wall seconds a test may run on after its `sitl up` exited, to fail by itself first."""
PAYLOAD_PORT = 14280
"""PX4 SITL instance 0's payload link, which PX4's battery test sends to (fixed in the test)."""

# (substring of the test id, reason): airframes, sensors and simulators quadpilot does not have.
EXCLUDED = (
    ("test_vtol_", "VTOL airframe"),
    ("test_sih_xvert", "VTOL (tailsitter) airframe"),
    ("test_fw_", "fixed-wing airframe"),
    ("test_multicopter_control_allocation", "hexarotor control allocation (SIH/typhoon hexa)"),
    ("test_detected_motor_failure", "hexarotor control allocation (6 motors, CA_FAILURE_MODE)"),
    ("test_undetected_motor_failure", "hexarotor control allocation (6 motors)"),
    ("test_multicopter_optical_flow", "optical flow sensor"),
    ("test_multicopter_takeoff_local", "optical flow vehicle without GNSS (sihsim_quadx_flow)"),
    ("test_calibration", "SIH sensor calibration (simulator_sih orient over the MAVLink shell)"),
    ("test_blind_descent", "SIH thrust parameter SIH_T_MAX"),
    ("test_sih_", "SIH simulator internals"),
    ("test_precision_land", "landing target sensor (vision target)"),
    ("test_multicopter_terrain", "SIH synthetic terrain and a rangefinder"),
    ("test_multicopter_ekf_failover", "two IMUs and two estimator instances (SIH)"),
    ("test_multicopter_gnss_failover", "two GNSS receivers (SIH)"),
)

# (substring of the test id, sitl up options): how PX4's CI starts the vehicle for that test
# (test/mavsdk_tests/configs/sih-sitl.json, the sih_home_yaw filter: PX4_HOME_YAW 2.3562 rad and
# PX4_SIM_GPS_USED 0 in the environment: no GNSS fix at boot, heading 135 deg).
GEOFENCE_CASE_OPTIONS = ("--heading-deg", "0", "--param", "MPC_VEL_MANUAL=10", "--truth-every", "10")
CASE_OPTIONS = (
    ("test_home_yaw_captured", ("--heading-deg", "135", "--param", "SIM_GPS_USED=0")),
    # PX4's SIH vehicle starts facing North (quadpilot's default is the paper's East) and flies
    # PX4's MPC_VEL_MANUAL default, 10 m/s at full stick (quadpilot's default: 5): the geofence
    # tests fly "forward, north after the take-off at Home", at 5 m/s on half stick. They read
    # the ground truth the moment the breach's mode shows (quadpilot sends that HEARTBEAT at
    # once), so it comes in 10 ms blocks (default 100 ms: up to 0.5 m old at 5 m/s), as fresh
    # as SIH's.
    ("test_multicopter_emergency_geofence.py", GEOFENCE_CASE_OPTIONS),
    ("test_multicopter_contingency_geofence.py", GEOFENCE_CASE_OPTIONS),
)

FAIL_LINE = re.compile(r"^(FAILED|ERROR) (\S+)(?: - (.*))?$")


def case_options(test_id: str) -> list[str]:
    """The `sitl up` options PX4's CI starts this test case's vehicle with (CASE_OPTIONS)."""
    return [opt for key, opts in CASE_OPTIONS if key in test_id for opt in opts]


def excluded_reason(test_id: str) -> str | None:
    for key, reason in EXCLUDED:
        if key in test_id:
            return reason
    return None


def collect(python: str, folder: Path, keyword: str | None) -> tuple[list[str], dict[str, str]]:
    """Test ids of the pytest tests and of the script-style tests in `folder`, and the modules
    that failed to import, with pytest's reason."""
    argv = [python, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
            "--continue-on-collection-errors", str(folder)]
    if keyword:
        argv += ["-k", keyword]
    out = subprocess.run(argv, cwd=folder, capture_output=True, text=True)
    ids = [line.strip() for line in out.stdout.splitlines() if "::" in line and " " not in line.strip()]
    errors = {}
    for block in out.stdout.split("ERROR collecting ")[1:]:
        module = block.split()[0]
        reason = next((line[1:].strip() for line in block.splitlines() if line.startswith("E ")), "")
        errors[module] = "collection: " + reason
    if not ids and not errors and out.returncode not in (0, 5):
        raise SystemExit(f"collection failed:\n{out.stdout}\n{out.stderr}")
    for path in sorted(folder.glob("test_*.py")):
        text = path.read_text(errors="replace")
        if "def test_" not in text and "--url" in text and (not keyword or keyword in path.name):
            ids.append(path.name)
    return sorted(set(ids)), errors


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


START_MSGID = 0
"""HEARTBEAT: a case starts at the vehicle's first on the API link, as PX4's tests connect."""


def mavlink2_msgids(data: bytes) -> list[int]:
    """The message ids of the MAVLink 2 frames of one datagram (the vehicle may pack several)."""
    ids, i = [], 0
    while i + 10 <= len(data) and data[i] == 0xFD:
        ids.append(int.from_bytes(data[i + 7:i + 10], "little"))
        i += 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)   # header, payload, CRC, signature
    return ids


def wait_for_vehicle(port: int, timeout_s: float) -> bool:
    """Wait for the vehicle's first HEARTBEAT on the API port (in any frame of a datagram), then
    free the port for the test. A cold `sitl up` (numba compiling) can take longer than the
    tester's 25 s connection timeout, which would fail every first test. The API link's first
    HEARTBEAT is the running vehicle's (`autopilot.shells.fc_process.BOOT_LINKS`: BOOT heartbeats
    only on the ground stations' links, the warm-up flown before it), so PX4's tests, which
    upload a mission or set a parameter at once, are answered (session 23: with BOOT heartbeats
    there and the warm-up at the plant's handshake, 5 of 11 cases timed out at load 7)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("0.0.0.0", port))
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            s.settimeout(left)
            try:
                data = s.recv(65536)
            except TimeoutError:
                return False
            if START_MSGID in mavlink2_msgids(data):
                return True
    return False


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    for sig, wait_s in ((signal.SIGINT, 10), (signal.SIGTERM, 5), (signal.SIGKILL, 5)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


def first_failure(output: str) -> str:
    """The first failure's message: the first `E` line of pytest's report (the exception), else
    its short summary line."""
    for line in output.splitlines():
        if line.startswith("E ") and line[1:].strip():
            return line[1:].strip()
    for line in output.splitlines():
        m = FAIL_LINE.match(line.strip())
        if m and m.group(3):
            return m.group(3).strip()
    for line in output.splitlines():
        if "[\x1b[31mFAIL" in line or "FAIL\x1b" in line:
            return re.sub(r"\x1b\[\d+m", "", line).strip()
    tail = [line for line in output.splitlines() if line.strip()]
    return tail[-1].strip() if tail else ""


def _udp_port_free(port: int) -> bool:
    """Whether UDP `port` on loopback can be bound now (another vehicle may hold it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def run_one(test_id: str, args, folder: Path, log_dir: Path) -> tuple[str, str, float]:
    """Run one test case against a fresh `sitl up`; (result, first failure, wall seconds)."""
    api_port = _free_udp_port()
    sitl_argv = [sys.executable, "-m", "gcs_tools.launcher", "up", "--api", f"127.0.0.1:{api_port}",
                 "--gcs", "", "--no-log", "--port", str(free_port_pair())]
    if args.speed is not None:
        sitl_argv += ["--speed", f"{args.speed:g}"]
    if _udp_port_free(PAYLOAD_PORT):   # PX4 SITL's payload link (test_mavlink_battery_status.py sends there)
        sitl_argv += ["--payload", str(PAYLOAD_PORT)]
    for assignment in args.param:
        sitl_argv += ["--param", assignment]
    sitl_argv += case_options(test_id)
    env = dict(os.environ, PYTHONPATH=str(HERE), PYTHONUNBUFFERED="1")
    safe = re.sub(r"[^\w.-]+", "_", test_id)
    with open(log_dir / f"{safe}.sitl.log", "w") as sitl_log:
        sitl = subprocess.Popen(sitl_argv, cwd=HERE, env=env, stdout=sitl_log, stderr=subprocess.STDOUT,
                                start_new_session=True)
    if not wait_for_vehicle(api_port, args.boot_timeout):
        _stop(sitl)
        return "error", f"no HEARTBEAT from sitl up on the API link in {args.boot_timeout:g} s", 0.0
    if "::" in test_id:
        argv = [args.python, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "--tb=short", "-rfE",
                test_id, "--url", f"udpin://0.0.0.0:{api_port}"]
        if args.speed is not None:
            argv += ["--speed-factor", f"{args.speed:g}"]
    else:
        argv = [sys.executable, str(folder / test_id), "--url", f"udpin:0.0.0.0:{api_port}"]
    t0 = time.monotonic()
    test_log = log_dir / f"{safe}.test.log"
    try:
        with open(test_log, "w") as out:
            test = subprocess.Popen(argv, cwd=folder, stdout=out, stderr=subprocess.STDOUT, text=True,
                                    start_new_session=True, env=dict(os.environ, COLUMNS="400"))
        stopped, reason = wait_for_test(test, sitl, args.timeout, VEHICLE_GONE_GRACE_S,
                                        log_dir / f"{safe}.sitl.log")
    finally:
        _stop(sitl)
    wall_s = time.monotonic() - t0
    output = test_log.read_text()
    if stopped is not None:
        result = stopped
    elif "::" in test_id:
        result = {0: "passed", 1: "failed"}.get(test.returncode, "error")
        if test.returncode == 0 and " skipped" in output and " passed" not in output:
            result = "skipped"
    else:
        result = "passed" if test.returncode == 0 else "failed"
    if result == "timeout":
        reason = f"no result in {args.timeout:g} s; last: {first_failure(output)}"
    elif not reason and result != "passed":
        reason = first_failure(output)
    return result, reason, wall_s


def wait_for_test(test: subprocess.Popen, sitl: subprocess.Popen, timeout_s: float, grace_s: float,
                  sitl_log: Path) -> tuple[str | None, str]:
    """Wait for the test process to end: (None, "") when it ends by itself; ("timeout", "")
    after `timeout_s` wall seconds; ("failed", why) when `sitl up` exited first and the test
    has not ended `grace_s` later. PX4's tester waits on the autopilot's clock, which stops
    with the vehicle, so without this a diverged flight held the test for the whole timeout.
    A stopped test is stopped with its process group."""
    deadline = time.monotonic() + timeout_s
    gone_since = None
    while test.poll() is None:
        now = time.monotonic()
        if now >= deadline:
            _stop(test)
            return "timeout", ""
        if gone_since is None and sitl.poll() is not None:
            gone_since = now
        if gone_since is not None and now - gone_since >= grace_s:
            _stop(test)
            return "failed", f"sitl up exited (status {sitl.returncode}) before the test ended: {_why(sitl_log)}"
        time.sleep(0.2)
    return None, ""


def _why(sitl_log: Path) -> str:
    """The vehicle's own reason from its log: a diverged flight's line, else the last line."""
    lines = [line.strip() for line in sitl_log.read_text(errors="replace").splitlines() if line.strip()]
    diverged = [line for line in lines if "diverged" in line]
    return (diverged or lines or [""])[-1]


def table(rows: list[tuple[str, str, str]]) -> str:
    lines = ["| test case | result | first failure / reason |", "| --- | --- | --- |"]
    for test_id, result, reason in rows:
        reason = reason.replace("|", "\\|")
        if len(reason) > 220:
            reason = reason[:217] + "..."
        lines.append(f"| `{test_id}` | {result} | {reason} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="PX4's test/mavsdk_tests Python files (outside the project)")
    ap.add_argument("--python", default="/work/venv-px4/bin/python",
                    help="interpreter with mavsdk 4.x and pytest (default /work/venv-px4/bin/python)")
    ap.add_argument("-k", dest="keyword", default=None, help="pytest -k expression of the cases to run")
    ap.add_argument("--timeout", type=float, default=900.0, help="wall seconds per test case (default 900)")
    ap.add_argument("--boot-timeout", type=float, default=180.0,
                    help="wall seconds for `sitl up`'s first HEARTBEAT on the API link (default 180)")
    ap.add_argument("--speed", type=float, default=None, help="sitl up --speed N (default: 1x)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="sitl up --param NAME=VALUE for every vehicle (repeatable), e.g. QP_NAV_SRC=1")
    ap.add_argument("--all", action="store_true", help="run the excluded cases too")
    ap.add_argument("--logs", type=Path, default=Path("px4_mavsdk_logs"),
                    help="logs per case (default ./px4_mavsdk_logs)")
    ap.add_argument("--markdown", type=Path, default=None, help="also write the table to this file")
    args = ap.parse_args(argv)
    folder = args.folder.resolve()
    args.logs.mkdir(parents=True, exist_ok=True)
    ids, errors = collect(args.python, folder, args.keyword)
    print(f"{len(ids)} test cases in {folder}, {len(errors)} modules that do not import", flush=True)
    rows = [(module, "error", reason) for module, reason in sorted(errors.items())]
    for i, test_id in enumerate(ids, 1):
        reason = excluded_reason(test_id)
        if reason is not None and not args.all:
            rows.append((test_id, "excluded", reason))
            print(f"[{i}/{len(ids)}] {test_id}: excluded ({reason})", flush=True)
            continue
        result, first, wall_s = run_one(test_id, args, folder, args.logs.resolve())
        rows.append((test_id, result, first))
        print(f"[{i}/{len(ids)}] {test_id}: {result} in {wall_s:.0f} s {first}", flush=True)
        if args.markdown:
            args.markdown.write_text(table(rows) + "\n")
    counts = {r: sum(1 for row in rows if row[1] == r) for r in ("passed", "failed", "error", "timeout",
                                                               "skipped", "excluded")}
    print(table(rows))
    print(", ".join(f"{n} {r}" for r, n in counts.items() if n))
    if args.markdown:
        args.markdown.write_text(table(rows) + "\n")
    return 0 if counts["failed"] + counts["error"] + counts["timeout"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
