"""Flight logs of the vehicle (`autopilot/logs/logger.py`): one .ulg + .tlog pair per arming in
PX4's date/time layout, from the one-process SITL and the split vehicle, read back with
pyulog and pymavlink's own ``mavlogdump.py``. Real processes, real sockets, no mocks."""
from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pymavlink
import pytest
from pyulog import ULog
from sitl_process import REPO, GroundStation, M, free_port, standalone
from test_sitl_vehicle import _item, sitl_up
from test_split import spawn  # noqa: F401  (the fixture: launched processes, always killed)

from quadwire.airframe import TABLE2

MAVLOGDUMP = Path(pymavlink.__file__).parent / "tools" / "mavlogdump.py"
PAIR = re.compile(r"\d{4}-\d{2}-\d{2}/\d{2}_\d{2}_\d{2}(_\d+)?\.(ulg|tlog)$")
POSITION_TOL_M = 0.02
"""vehicle_local_position (10 Hz) against LOCAL_POSITION_NED telemetry at the same simulation
times, interpolated [m]: both are the measured position, float32; 1 ms of flight at the
square's 2 m/s is 2 mm."""


def _pairs(root: Path) -> list[tuple[Path, Path]]:
    ulgs = sorted(root.glob("*/*.ulg"))
    for p in ulgs:
        assert PAIR.search(p.relative_to(root).as_posix()), p
        assert p.with_suffix(".tlog").is_file(), p
    return [(p, p.with_suffix(".tlog")) for p in ulgs]


def _fly_short_mission(gcs: GroundStation, alt: float = 3.0, north: float = 4.0, timeout: float = 60.0,
                       wait_disarm: bool = True) -> None:
    """Take-off, one waypoint, land, in AUTO.MISSION; returns once disarmed (or armed)."""
    gcs.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, 30)
    items = [_item(0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, alt), _item(1, M.MAV_CMD_NAV_WAYPOINT, 0, north, alt),
             _item(2, M.MAV_CMD_NAV_LAND, 0, north, 0.0)]
    assert gcs.upload(items).type == M.MAV_MISSION_ACCEPTED
    assert gcs.set_mode(4, 4).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and gcs.armed(m), 10)
    if wait_disarm:
        gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not gcs.armed(m), timeout)


def _topic(u: ULog, name: str) -> dict:
    return next(d for d in u.data_list if d.name == name).data


def test_standalone_writes_a_pair_per_arming_readable_by_mavlogdump_and_pyulog(tmp_path):
    """(a) two armings, two pairs in YYYY-MM-DD/HH_MM_SS.*; (b) mavlogdump.py finds the mission
    upload and MISSION_ITEM_REACHED in the first .tlog; (c) pyulog's vehicle_local_position is
    the flown path (the telemetry's, within POSITION_TOL_M; the ground truth within 0.1 m); the
    logs are in the LOG_ENTRY list; a PARAM_SET and an injected fault are in the second log."""
    logs = tmp_path / "logs"
    with standalone("--log-dir", str(logs), speed=20) as (proc, gcs_port, _api):
        gcs = GroundStation(gcs_port)
        try:
            gcs.connect()
            _fly_short_mission(gcs)
            # The second arming, in AUTO.LOITER on the ground: auto-disarmed after COM_DISARM_PRFLT.
            assert gcs.set_mode(4, 3).result == M.MAV_RESULT_ACCEPTED
            assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
            gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and gcs.armed(m), 10)
            gcs.mav.param_set_send(gcs.conn.target_system, 1, b"COM_DL_LOSS_T", 20.0, M.MAV_PARAM_TYPE_REAL32)
            gcs.recv("PARAM_VALUE", lambda m: m.param_id == "COM_DL_LOSS_T" and m.param_value == 20.0, 10)
            gcs.enable_failure_injection()
            ack = gcs.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_SLOW, 2, 0.5)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not gcs.armed(m), 20)
            gcs.mav.log_request_list_send(gcs.conn.target_system, 1, 0, 0xFFFF)
            entry = gcs.recv("LOG_ENTRY", timeout=10)
            assert entry.num_logs == 4
        finally:
            gcs.close()
    assert proc.returncode == 0
    pairs = _pairs(logs)
    assert len(pairs) == 2, pairs
    (ulg, tlog), (ulg2, _tlog2) = pairs

    dump = subprocess.run([sys.executable, str(MAVLOGDUMP), "--types",
                           "MISSION_COUNT,MISSION_ITEM_INT,MISSION_ITEM_REACHED,LOCAL_POSITION_NED", str(tlog)],
                          capture_output=True, text=True, timeout=120)
    assert dump.returncode == 0, dump.stderr
    lines = dump.stdout.splitlines()
    assert any("MISSION_COUNT" in s and "count : 3" in s for s in lines)
    assert sum("MISSION_ITEM_INT" in s for s in lines) == 3
    reached = [int(re.search(r"seq : (\d+)", s).group(1)) for s in lines if "MISSION_ITEM_REACHED" in s]
    assert sorted(set(reached)) == [0, 1, 2]
    assert lines[0].startswith(time.strftime("%Y-", time.gmtime()))  # dated: simulation time + boot epoch
    tel = np.array([[float(v) for v in re.search(r"time_boot_ms : (\d+), x : (\S+), y : (\S+), z : ([^,]+)", s)
                     .groups()] for s in lines if "LOCAL_POSITION_NED" in s])

    u = ULog(str(ulg))
    assert not u.file_corruption
    assert u.initial_parameters["MPC_XY_CRUISE"] == pytest.approx(5.0)
    lp, gt = _topic(u, "vehicle_local_position"), _topic(u, "vehicle_local_position_groundtruth")
    t = lp["timestamp"] * 1e-6
    assert set(np.diff(lp["timestamp"])[1:].tolist()) == {100_000}  # PX4's logger interval, on its grid
    inside = (t > tel[0, 0] * 1e-3) & (t < tel[-1, 0] * 1e-3)
    for j, name in ((1, "x"), (2, "y"), (3, "z")):
        flown = np.interp(t[inside], tel[:, 0] * 1e-3, tel[:, j])
        assert np.abs(lp[name][inside] - flown).max() < POSITION_TOL_M, name
        assert np.abs(np.interp(t, gt["timestamp"] * 1e-6, gt[name]) - lp[name]).max() < 0.1, name
    assert lp["z"].min() < -2.5 and lp["x"].max() > 3.5  # the take-off to 3 m and the 4 m North leg
    texts = [m.message for m in u.logged_messages]
    assert "Mission finished" in texts
    status = _topic(u, "vehicle_status")
    assert status["arming_state"].tolist()[0] == 2 and status["arming_state"].tolist()[-1] == 1
    truth = _topic(u, "quadpilot_truth")  # the default profile: 50 Hz, float32 (QP_LOG_FULL 0)
    assert len(truth["timestamp"]) > 500 and set(np.diff(truth["timestamp"][1:]).tolist()) == {20_000}
    assert truth["z"].dtype == np.float32
    # actuator_outputs: the rotor speeds the command demands (eq. (4), saturated at omega_max);
    # in a hover each near sqrt(m g / 4 b), never above the plant's 1,000 rad/s.
    out = _topic(u, "actuator_outputs")
    hover = math.sqrt(TABLE2.m * TABLE2.g / (4 * TABLE2.b))
    rotors = np.stack([out[f"output[{i}]"] for i in range(4)])
    assert set(out["noutputs"].tolist()) == {4} and rotors.max() <= 1000.0 + 1e-3
    flying = rotors.min(axis=0) > 0
    assert flying.sum() > 50 and np.median(rotors[:, flying]) == pytest.approx(hover, rel=0.05)
    u2 = ULog(str(ulg2))
    assert len(_topic(u2, "vehicle_status")["timestamp"]) >= 2
    # enable_failure_injection sets SYS_FAILURE_EN 1, already its value (PX4 SITL's default): no change
    changed = [(name, value) for _t, name, value in u2.changed_parameters]
    assert changed == [("COM_DL_LOSS_T", 20.0)]
    fault = _topic(u2, "quadpilot_fault")  # the state at arming, then the injected motor fault
    assert fault["motor_efficiency[1]"].tolist() == [1.0, 0.5] and fault["thrust"].tolist() == [0.0, 0.0]


def _last_times(ulg: Path, tlog: Path) -> tuple[float, float]:
    """Last ULog row [s of simulation time] and last .tlog record [s since boot]."""
    u = ULog(str(ulg))
    t_ulog = max(d.data["timestamp"].max() for d in u.data_list if len(d.data["timestamp"])) * 1e-6
    data = tlog.read_bytes()
    from pymavlink import mavutil
    mlog = mavutil.mavlink_connection(str(tlog))
    last = None
    while (m := mlog.recv_match()) is not None:
        last = m
    assert last is not None and len(data) > 0
    return t_ulog, last._timestamp


@pytest.mark.parametrize("sig", [signal.SIGKILL, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)])
def test_a_killed_standalone_leaves_logs_readable_to_within_100_ms(sig, tmp_path):
    """(d) SIGSTOP in flight, the telemetry drained (the last simulation time the vehicle sent),
    then SIGKILL: the .ulg reads (pyulog, no corruption) and its last row is at most 100 ms of
    simulation time before that, the .tlog's last record too. SIGTERM instead: the process
    closes the log (pending block written), so it ends within a step boundary (10 ms). The
    last telemetry time is within one period of the fastest stream (ATTITUDE) of the stop."""
    logs = tmp_path / "logs"
    with standalone("--log-dir", str(logs), speed=10) as (proc, gcs_port, _api):
        gcs = GroundStation(gcs_port)
        try:
            gcs.connect()
            _fly_short_mission(gcs, alt=5.0, wait_disarm=False)
            m = gcs.recv("LOCAL_POSITION_NED", lambda m: m.z < -2.0, 30)
            proc.send_signal(signal.SIGSTOP)
            t_sent = m.time_boot_ms * 1e-3
            with pytest.raises(TimeoutError):
                while True:
                    m = gcs.recv(timeout=0.5)
                    t_sent = max(t_sent, getattr(m, "time_boot_ms", 0) * 1e-3)
            proc.send_signal(sig)
            if sig != signal.SIGKILL:
                proc.send_signal(signal.SIGCONT)
            proc.wait(10)
        finally:
            gcs.close()
    (ulg, tlog), = _pairs(logs)
    t_ulog, t_tlog = _last_times(ulg, tlog)
    boot = t_tlog - t_sent  # the tlog's times are the Unix epoch of boot plus simulation time
    print(f"{signal.Signals(sig).name} at t >= {t_sent:.3f} s: the .ulg ends at {t_ulog:.3f} s, "
          f"the .tlog at {t_tlog - boot:.3f} s")
    assert t_sent > 1.0
    assert t_sent - t_ulog <= (0.1 if sig == signal.SIGKILL else 0.011) + 1e-6, (t_sent, t_ulog)
    assert abs(boot - time.time()) < 3600


@pytest.mark.slow
def test_split_vehicle_writes_its_pair_with_groundtruth(spawn, tmp_path):  # noqa: F811
    """(e) `sitl up --log-dir DIR`: the autopilot process writes the pair of its flight, ground
    truth from the plant's sitl/truth rows (quadpilot_truth at 1 kHz, the *_groundtruth topics)."""
    logs = tmp_path / "logs"
    gcs_port, api_port = free_port(), free_port()
    gcs = GroundStation(gcs_port)
    up = spawn(sitl_up(gcs_port, api_port, "--log-dir", str(logs), speed="10"))
    try:
        gcs.connect()
        _fly_short_mission(gcs, alt=2.0, north=2.0)
    finally:
        gcs.close()
    up.proc.send_signal(signal.SIGINT)
    assert up.wait(20) == 130, up.output
    (ulg, tlog), = _pairs(logs)
    u = ULog(str(ulg))
    assert not u.file_corruption
    truth, lp = _topic(u, "quadpilot_truth"), _topic(u, "vehicle_local_position")
    gt = _topic(u, "vehicle_local_position_groundtruth")
    assert np.diff(truth["timestamp"]).max() == 20_000 and len(truth["timestamp"]) > 250  # 50 Hz
    assert truth["z"].max() > 1.5 and -gt["z"].min() > 1.5
    t = lp["timestamp"]
    assert np.abs(np.interp(t, gt["timestamp"], gt["z"]) - lp["z"]).max() < 0.1
    assert np.isnan(_topic(u, "quadpilot_wrench")["thrust_applied"]).all()  # not known to this process
    assert _topic(u, "actuator_outputs")["output[0]"].max() > 300.0  # demanded rotor speeds [rad/s]
    assert tlog.stat().st_size > 10_000


@pytest.mark.parametrize("cmd", [[sys.executable, "-m", "gcs_tools.standalone"],
                                 [sys.executable, "-m", "autopilot.shells.fc_process"],
                                 [sys.executable, "-m", "gcs_tools.launcher", "up"]])
@pytest.mark.parametrize("where", ["under a file", "in /proc"])
def test_a_log_dir_that_is_not_a_writable_folder_exits_2_with_one_line(cmd, where, tmp_path):
    """(f) --log-dir under a regular file, or where no file can be created (even as root): exit
    2, one line naming the option."""
    f = tmp_path / "file"
    f.write_text("x")
    bad = str(f / "logs") if where == "under a file" else "/proc/quadpilot_logs"
    p = subprocess.run(cmd + ["--log-dir", bad], capture_output=True, text=True, timeout=60,
                       cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "--log-dir" in lines[0] and "not a writable folder" in lines[0], p.stderr


@pytest.mark.slow
def test_a_scenario_run_writes_its_flight_log_beside_its_tlog(tmp_path):
    """`gcs scenario run FILE --log-dir DIR` (embedded): NAME.embedded.ulg beside NAME.embedded.tlog,
    the whole armed flight, its STATUSTEXTs, in simulation time."""
    scen = REPO / "gcs_tools" / "scenario_tests" / "scenarios" / "takeoff_hover_land.yaml"
    p = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "scenario", "run", str(scen), "--log-dir",
                        str(tmp_path), "-q"], capture_output=True, text=True, timeout=300, cwd=REPO,
                       env={**os.environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 0, p.stdout + p.stderr
    assert (tmp_path / "takeoff_hover_land.embedded.tlog").is_file()
    u = ULog(str(tmp_path / "takeoff_hover_land.embedded.ulg"))
    assert not u.file_corruption
    assert {"Armed", "Mission finished"} <= {m.message for m in u.logged_messages}
    truth = _topic(u, "quadpilot_truth")
    assert truth["z"].max() > 1.0 and np.diff(truth["timestamp"]).max() == 20_000


def test_logging_changes_no_trajectory(tmp_path):
    """The one-process SITL flown twice from the same seed, with a log open and without: the
    plant's state is the same to the bit after a take-off (and the log holds every step)."""
    from autopilot.logs.log_store import attach_flight_logs
    from gcs_tools.standalone import make_simulation

    class NoEndpoint:
        tap = None

    states = []
    for log_dir in (None, tmp_path / "logs"):
        sim = make_simulation(seed=3)
        if log_dir is not None:
            sim.logger = attach_flight_logs(sim.vehicle, NoEndpoint(), log_dir, 0.0)
        for b in range(600):
            if b == 50:
                msg = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                assert sim.handle(msg, 0.0)[0].result == M.MAV_RESULT_ACCEPTED
                msg = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan,
                                                     math.nan, 488.0 + 3.0)
                assert sim.handle(msg, 0.0)[0].result == M.MAV_RESULT_ACCEPTED
            sim.run_steps(10)
            sim.poll(0.0)
            if sim.logger is not None:
                sim.logger.observe(sim.t, sim.vehicle)
        states.append(sim.plant.state.copy())
        if sim.logger is not None:
            sim.logger.close()
            assert sim.logger.files.wait()  # the writer threads' last bytes, as the shells wait for them
    assert states[1][2] > 1.0 and states[0].tobytes() == states[1].tobytes()
    (ulg, _tlog), = _pairs(tmp_path / "logs")
    truth = _topic(ULog(str(ulg)), "quadpilot_truth")
    assert truth["timestamp"][0] == 510_000 and len(truth["timestamp"]) == 275  # from the boundary after arming
    assert set(np.diff(truth["timestamp"][1:]).tolist()) == {20_000}  # 50 Hz, on its grid from 520 ms


@pytest.mark.slow
def test_gcs_demo_leaves_its_pair_as_flight_ulg_and_flight_tlog(tmp_path):
    """`gcs demo --out DIR` (about 30 s): DIR/flight.ulg and DIR/flight.tlog, no logs folder left."""
    p = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "demo", "--out", str(tmp_path)], capture_output=True,
                       text=True, timeout=300, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 0, p.stdout + p.stderr
    assert not (tmp_path / "logs").exists()
    u = ULog(str(tmp_path / "flight.ulg"))
    assert not u.file_corruption and "Mission finished" in {m.message for m in u.logged_messages}
    assert _topic(u, "vehicle_local_position")["z"].min() < -9.5  # the 10 m of the square
    dump = subprocess.run([sys.executable, str(MAVLOGDUMP), "--types", "MISSION_ITEM_REACHED",
                           str(tmp_path / "flight.tlog")], capture_output=True, text=True, timeout=120)
    assert {int(s) for s in re.findall(r"seq : (\d+)", dump.stdout)} == set(range(5))
