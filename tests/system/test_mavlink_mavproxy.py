"""MAVProxy, run headless, loads a QGC WPL 110 mission file, arms and flies it; the outcome is
read from the vehicle's telemetry on its other link (over real UDP)."""
import math
import shutil
import subprocess
import time

import pytest
from sitl_process import GroundStation, M, standalone, stop

MAVPROXY = shutil.which("mavproxy.py")
HOME = (47.397742, 8.545594)


def _latlon(e_m, n_m):
    return (HOME[0] + n_m / 111_200.0, HOME[1] + e_m / (111_200.0 * math.cos(math.radians(HOME[0]))))


def _wpl(items):
    lines = ["QGC WPL 110"]
    for seq, (command, e, n, alt, p1) in enumerate(items):
        lat, lon = _latlon(e, n)
        lines.append("\t".join(str(v) for v in (seq, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, command, p1, 0, 0, 0,
                                                f"{lat:.8f}", f"{lon:.8f}", alt, 1)))
    return "\n".join(lines) + "\n"


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy not installed (pip install '.[test]')")
def test_mavproxy_headless_loads_wpl_arms_and_flies(tmp_path):
    items = [(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 3.0, 0), (M.MAV_CMD_NAV_WAYPOINT, 5, 0, 3.0, 0),
             (M.MAV_CMD_NAV_WAYPOINT, 5, 5, 4.0, 0), (M.MAV_CMD_NAV_LAND, 5, 5, 0.0, 0)]
    mission = tmp_path / "mission.txt"
    mission.write_text(_wpl(items))
    # --cmd runs before the link is up, so the steps are delayed with MAVProxy's own `repeat`
    # (each script switches its repeat off first): upload at 3 s, then mode and arm at 7 s.
    (tmp_path / "upload.scr").write_text(f"repeat toggle 0\nwp load {mission}\n")
    # (`mode MISSION` cannot work here: pymavlink's set_mode_px4 passes px4_map's tuple as a
    # float for PX4 vehicles, so the mode goes as a plain DO_SET_MODE: custom, AUTO, MISSION.)
    (tmp_path / "fly.scr").write_text("repeat toggle 1\nlong DO_SET_MODE 1 4 4\narm throttle\n")
    cmd = f"repeat add 3 script {tmp_path / 'upload.scr'}; repeat add 7 script {tmp_path / 'fly.scr'}"
    with standalone(speed=5.0) as (_proc, gcs_port, api_port):
        observer = GroundStation(api_port)  # listens on the API link; MAVProxy is the GCS
        observer.heartbeat = False
        # The vehicle beats before MAVProxy starts: its `wp load` at 3 s must find the vehicle
        # detected (on a loaded host the vehicle's start-up took longer than that, the upload
        # went out before the link was up and the mission was never on the vehicle).
        observer.connect()
        mp = subprocess.Popen([MAVPROXY, f"--master=udpin:127.0.0.1:{gcs_port}", "--non-interactive",
                               "--no-state", "--mav20", f"--state-basedir={tmp_path}", "--cmd", cmd],
                              cwd=tmp_path, stdin=subprocess.DEVNULL, stdout=open(tmp_path / "mavproxy.log", "w"),
                              stderr=subprocess.STDOUT)
        try:
            observer.recv("HEARTBEAT", lambda m: observer.armed(m) and m.custom_mode == (4 << 16 | 4 << 24),
                               timeout=120)   # MAVProxy starts and runs its scripts first
            reached = []
            while len(reached) < len(items):
                reached.append(observer.recv("MISSION_ITEM_REACHED", timeout=40).seq)
            assert reached == [0, 1, 2, 3]
            observer.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not observer.armed(m), timeout=30)
            pos = observer.recv("GLOBAL_POSITION_INT")
            lat, lon = _latlon(5, 5)
            assert pos.lat * 1e-7 == pytest.approx(lat, abs=1e-5) and pos.lon * 1e-7 == pytest.approx(lon, abs=1e-5)
            assert abs(pos.relative_alt) < 100  # mm: on the ground
            # The mission MAVProxy uploaded is the file's.
            observer.mav.mission_request_list_send(1, 1, 0)
            assert observer.recv("MISSION_COUNT").count == len(items)
        finally:
            stop(mp)
            observer.close()
    log = (tmp_path / "mavproxy.log").read_text()
    assert "Loaded 4 waypoints" in log, log[-2000:]


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy not installed (pip install '.[test]')")
@pytest.mark.slow
def test_mavproxy_downloads_parameters_over_ftp(tmp_path):
    """MAVProxy's param module tries FTP first (@PARAM/param.pck?withdefaults=1): the download
    completes over MAVLink FTP, with no "FTP: request timed out" and no fallback."""
    from autopilot.parameters import ParameterRegistry

    n = len(ParameterRegistry())
    with standalone(speed=2.0) as (_proc, gcs_port, _api):
        log_path = tmp_path / "mavproxy.log"
        mp = subprocess.Popen([MAVPROXY, f"--master=udpin:127.0.0.1:{gcs_port}", "--non-interactive",
                               "--no-state", "--mav20", f"--state-basedir={tmp_path}"],
                              cwd=tmp_path, stdin=subprocess.DEVNULL, stdout=open(log_path, "w"),
                              stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 40
            while time.monotonic() < deadline and f"Received {n} parameters (ftp)" not in log_path.read_text():
                time.sleep(0.5)
        finally:
            stop(mp)
    log = log_path.read_text()
    assert f"Received {n} parameters (ftp)" in log, log[-2000:]
    assert "FTP: request timed out" not in log and "ftp open failed" not in log, log[-2000:]
