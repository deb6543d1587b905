"""The ground-station link and scripts against a real standalone SITL over real UDP (no mocks).

Every test starts its own server on free ports (tests/helpers/sitl_process.py) and always stops it.
"""
import math
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from sitl_process import REPO, M, free_port, standalone

from autopilot import frames
from autopilot.mavlink.dialect import Mode
from autopilot.mavlink.mission import item_from_message
from gcs_tools import cli
from gcs_tools.demo import closest_approach, demo_plan, demo_waypoints, peak_tilt
from gcs_tools.link import (
    LinkError,
    LinkTimeout,
    MavlinkLink,
    MissionError,
    ParamError,
    PlanItem,
    format_wpl,
    mode_name,
    parse_mode,
    parse_wpl,
)

HOME = frames.GeodeticOrigin(47.397742, 8.545594, 488.0)
SQUARE_NED = [(0.0, 0.0), (20.0, 0.0), (20.0, 20.0), (0.0, 20.0), (0.0, 0.0)]
"""Where the demo's five items are, top view (north, east) [m]; RTL ends at home."""


# -- pure helpers ------------------------------------------------------------------------------
def test_wpl_round_trip_and_errors():
    items = [PlanItem(M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 47.3977420, 8.5455940, 10.0),
             PlanItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 47.39792308, 8.54585912, 12.5,
                      param1=2.0, param2=0.5),
             PlanItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_LOCAL_NED, 3.25, -4.5, -6.0),
             PlanItem(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_FRAME_MISSION, param4=0.0)]
    text = format_wpl(items)
    assert text.startswith("QGC WPL 110\n")
    back = parse_wpl(text)
    assert len(back) == len(items)
    for a, b in zip(items, back):
        assert (a.command, a.frame, a.autocontinue) == (b.command, b.frame, b.autocontinue)
        np.testing.assert_allclose([a.x, a.y, a.z, a.param1, a.param2], [b.x, b.y, b.z, b.param1, b.param2],
                                   atol=1e-8)
        assert a.param4 == b.param4 or (math.isnan(a.param4) and math.isnan(b.param4))
    # MISSION_ITEM_INT scaling: 1e7 in global frames, 1e4 in local ones (what the vehicle reads).
    assert items[1].int_xy() == (473979231, 85458591)
    assert items[2].int_xy() == (32500, -45000)
    with pytest.raises(ValueError, match="cannot be sent"):
        PlanItem(M.MAV_CMD_NAV_WAYPOINT, x=math.nan).int_xy()
    with pytest.raises(ValueError, match="QGC WPL 110"):
        parse_wpl("hello\n")
    with pytest.raises(ValueError, match="line 2: expected 12 fields"):
        parse_wpl("QGC WPL 110\n0\t1\t3\t16\n")
    with pytest.raises(ValueError, match="sequence number 5"):
        parse_wpl("QGC WPL 110\n5\t0\t3\t16\t0\t0\t0\t0\t47\t8\t10\t1\n")


def test_mode_names_follow_the_dialect_numbering():
    for mode in Mode:
        assert parse_mode(mode_name(mode.custom_mode)) is mode
    assert mode_name(Mode.MISSION.custom_mode) == "AUTO.MISSION"
    assert mode_name((4 << 16) | (4 << 24)) == "AUTO.MISSION"       # PX4: main 4 (AUTO), sub 4 (MISSION)
    assert parse_mode("mission") is Mode.MISSION and parse_mode("hold") is Mode.LOITER
    assert parse_mode("auto.rtl") is Mode.RTL and parse_mode("OFFBOARD") is Mode.OFFBOARD
    with pytest.raises(ValueError, match="known: MANUAL"):
        parse_mode("ACRO")


def test_demo_plan_lands_where_the_vehicle_reads_it():
    """The geodetic items of the demo, read back as the vehicle reads them, are the NED square."""
    wps = demo_waypoints()
    for seq, (wp, item) in enumerate(zip(wps, demo_plan(wps, HOME))):
        mi = item_from_message(item.to_message(seq, 1, 1))
        if wp.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            assert mi.frame == M.MAV_FRAME_MISSION
            continue
        e, n, u = mi.position(HOME, HOME.alt_m)
        # Earth curvature: 3e-5 m at 20 m.
        assert abs(n - wp.north_m) < 0.01 and abs(e - wp.east_m) < 0.01 and abs(u + wp.down_m) < 1e-3
    path = np.array([[0, 0, -10], [10, 0, -10], [20, 0.5, -10], [20, 20, -10], [1, 20, -10]], float)
    np.testing.assert_allclose(closest_approach(path, wps), [0, 0.5, 0, 1, 0], atol=1e-9)
    assert peak_tilt(np.array([[0, 0.0, 0.0], [1, math.radians(30), 0.0], [2, 0.1, 0.1]]))[1] == 1


# -- the link against nothing ------------------------------------------------------------------
def test_connect_raises_within_its_timeout_when_nothing_listens():
    with MavlinkLink(f"udpin:127.0.0.1:{free_port()}") as link:
        t0 = time.monotonic()
        with pytest.raises(LinkTimeout, match="no vehicle HEARTBEAT .* within 0.5 s"):
            link.connect(timeout_s=0.5)
        elapsed = time.monotonic() - t0
    assert 0.5 <= elapsed < 0.9, elapsed
    with pytest.raises(LinkError, match="cannot open"):
        MavlinkLink("udpin:127.0.0.1:notaport")
    with MavlinkLink(f"udpin:127.0.0.1:{free_port()}") as link:
        with pytest.raises(LinkError, match="not connected"):
            link.arm()


# -- the link and the scripts against a vehicle ------------------------------------------------
@pytest.mark.slow
def test_mission_params_modes_over_udp(tmp_path, capsys):
    """Uploads (link and `gcs mission`), a NaN altitude refused with the vehicle's result,
    parameters, modes, `gcs telemetry`."""
    with standalone(speed=5.0) as (_proc, gcs_port, api_port):
        gcs_url = f"--url=udpin:127.0.0.1:{gcs_port}"
        # Our link on the API link; the `gcs` commands on the GCS link (one socket per port).
        with MavlinkLink(f"udpin:127.0.0.1:{api_port}") as link:
            hb = link.connect(timeout_s=120)
            assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and link.mode == "AUTO.LOITER"
            wps = demo_waypoints()
            plan = demo_plan(wps, link.local_origin())
            link.upload_mission(plan)

            bad = [plan[0], PlanItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                     plan[1].x, plan[1].y, math.nan)]
            with pytest.raises(MissionError) as err:
                link.upload_mission(bad)
            assert err.value.result == M.MAV_MISSION_INVALID_PARAM7
            assert "MAV_MISSION_INVALID_PARAM7" in str(err.value) and "altitude not finite" in str(err.value)
            with pytest.raises(ValueError, match="cannot be sent"):   # NaN latitude: caught before sending
                link.upload_mission([PlanItem(M.MAV_CMD_NAV_WAYPOINT, x=math.nan, y=8.5, z=5.0)])
            got = link.download_mission()                              # refusals are atomic
            assert [(i.command, round(i.x, 7), round(i.y, 7), i.z) for i in got] == \
                [(i.command, round(i.x, 7), round(i.y, 7), i.z) for i in plan]

            # `gcs mission download` / `upload` round trip through a WPL file.
            wpl = tmp_path / "m.waypoints"
            assert cli.main(["mission", "download", "--out", str(wpl), gcs_url]) == 0
            assert parse_wpl(wpl.read_text())[1].z == 10.0
            assert cli.main(["mission", "upload", str(wpl), gcs_url]) == 0
            assert "5 items uploaded" in capsys.readouterr().out
            bad_file = tmp_path / "bad.waypoints"
            bad_file.write_text(format_wpl(bad))
            assert cli.main(["mission", "upload", str(bad_file), gcs_url]) == 1
            assert "MAV_MISSION_INVALID_PARAM7" in capsys.readouterr().err

            # Parameters: INT32 bytewise, REAL32, a refused value.
            assert link.param_get("MAV_SYS_ID") == 1
            assert link.param_set("MPC_XY_CRUISE", 3.5) == 3.5
            with pytest.raises(ParamError, match=r"refused, still 3.5 .*99 outside \[0.2, 10\]"):
                link.param_set("MPC_XY_CRUISE", 99.0)
            with pytest.raises(ParamError, match="unknown parameter"):
                link.param_get("NO_SUCH_PARAM", timeout_s=0.2, retries=0)
            assert cli.main(["param", "MPC_XY_CRUISE", gcs_url]) == 0
            assert "MPC_XY_CRUISE = 3.5" in capsys.readouterr().out

            # Modes by name; a refused one names the vehicle's reason.
            assert cli.main(["mode", "AUTO.MISSION", gcs_url]) == 0
            link.wait_until(lambda: link.mode == "AUTO.MISSION", 5, "AUTO.MISSION in HEARTBEAT")
            with pytest.raises(LinkError, match="MAV_RESULT_DENIED .*no setpoint stream"):
                link.set_mode("OFFBOARD")
            assert cli.main(["mode", "NOSUCH", gcs_url]) == 2   # usage error, before connecting
            assert cli.main(["goto", "1", "2", "-3", gcs_url]) == 1
            assert "not flying" in capsys.readouterr().err

        png, npz = tmp_path / "tel.png", tmp_path / "tel.npz"
        assert cli.main(["telemetry", "--seconds", "1", "--every", "2", "--plot", str(png), "--npz", str(npz),
                         gcs_url]) == 0
        out = capsys.readouterr().out
        assert "AUTO.MISSION" in out and png.stat().st_size > 10_000
        rec = np.load(npz)
        assert len(rec["position"]) >= 20 and rec["position"].shape[1] == 7   # 10 Hz sim x 5 x 1 s
    assert cli.main(["arm", "--timeout", "0.3", gcs_url]) == 1                 # server gone: clear error
    assert "no vehicle HEARTBEAT" in capsys.readouterr().err


@pytest.mark.slow
def test_fault_additive_drops_the_vehicle_then_it_recovers():
    """`gcs fault additive -3 0 0 0 --at T` (its own process, on the GCS link) in hover at 5 m:
    the thrust loss drops the vehicle (EKF-LQR: about 0.5 m), then the position loop's integrator
    brings it back. Our link records on the API link throughout."""
    altitude, d_thrust = 5.0, -3.0
    with standalone(speed=10.0) as (_proc, gcs_port, api_port):
        with MavlinkLink(f"udpin:127.0.0.1:{api_port}") as link, link.recording() as tel:
            link.connect(timeout_s=120)
            link.param_set("SYS_FAILURE_EN", 1)   # PX4's default 0: injection denied
            link.wait_prearm()
            link.takeoff(altitude)          # disarmed: AUTO.TAKEOFF, flown at arming
            link.arm()
            link.wait_until(lambda: link.t_s > 15.0, 20, "15 s of simulation")
            assert abs(link.position_ned[2] + altitude) < 0.05
            # Far enough ahead that the command (a fresh process: ~1 s wall; 5 s and more on a
            # loaded machine, 12 s was seen) arrives before it: 80 s of simulation, 8 s wall.
            t_on = round(link.t_s + 80.0, 3)
            cli_proc = subprocess.Popen(
                [sys.executable, "-m", "gcs_tools.cli", "fault", "additive", str(d_thrust), "0", "0", "0",
                 "--at", f"{t_on:.3f}", f"--url=udpin:127.0.0.1:{gcs_port}"],
                cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            try:
                link.wait_until(lambda: cli_proc.poll() is not None, 30, "gcs fault additive to exit")
            finally:
                if cli_proc.poll() is None:
                    cli_proc.kill()
            out, err = cli_proc.communicate()
            assert cli_proc.returncode == 0, err
            assert f"vehicle: Fault at t={t_on:.3f} s: dF=-3 N" in out, out
            assert link.t_s < t_on, "the fault command arrived after its switch-on time"
            link.wait_until(lambda: link.t_s > t_on + 10.0, 30, "10 s after the fault")
    pos = tel.arrays()["position"]
    t, alt = pos[:, 0], -pos[:, 3]
    before, after = alt[(t > t_on - 5.0) & (t < t_on)], alt[t >= t_on + 0.05]
    drop = altitude - after.min()
    t_min = t[t >= t_on + 0.05][after.argmin()] - t_on
    late = alt[t > t_on + 8.0]
    print(f"additive fault {d_thrust} N: drop {drop:.3f} m at +{t_min:.2f} s; "
          f"from +8 s {late.min():.3f}..{late.max():.3f} m")
    assert np.abs(before - altitude).max() < 0.05
    assert 0.3 < drop < 1.5                     # it drops, and does not crash
    assert t_min < 3.0
    assert np.abs(late - altitude).max() < 0.06  # and recovers


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """One `gcs demo` as a user runs it (a child process of its own, the default controller, the
    LMI design), at 25x real time, for the two tests below: (returncode, stdout, stderr, out
    folder, wall s). One flight instead of two of the same command (~70-90 s each under load)."""
    demo_out = tmp_path_factory.mktemp("demo") / "demo"
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "gcs_tools.cli", "demo", "--speed", "25", "--out", str(demo_out)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=300)   # [s] wall: at load 9 the demo took past 90 s
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out, err, demo_out, time.monotonic() - t0


def test_gcs_demo_end_to_end(demo_run):
    """`gcs demo` as a user runs it (a child process of its own), at 25x real time."""
    returncode, out, err, demo_out, wall = demo_run
    print(out[-1500:], err[-1500:], f"gcs demo: {wall:.1f} s wall", sep="\n")
    assert returncode == 0, err
    reached = [int(s) for s in re.findall(r"MISSION_ITEM_REACHED (\d+)", out)]
    assert reached == [0, 1, 2, 3, 4]
    assert "landed and disarmed" in out and "Disarmed" in out
    # The SITL child is gone (stopped and reaped, not orphaned).
    pid = int(re.search(r"\(pid (\d+)\)", out).group(1))
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    for name in ("path_top.png", "altitude.png"):
        data = (demo_out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert (demo_out / "mission.waypoints").read_text().startswith("QGC WPL 110")
    rec = np.load(demo_out / "telemetry.npz")
    pos = rec["position"]
    assert [int(s) for s in rec["reached"][:, 1]] == [0, 1, 2, 3, 4]
    # Top view: the path passes within a few metres of every waypoint (in fact centimetres).
    for n, e in SQUARE_NED:
        assert np.hypot(pos[:, 1] - n, pos[:, 2] - e).min() < 2.0, (n, e)
    assert (-pos[:, 3]).max() > 9.5                             # it flew at 10 m
    # On the ground at home. LOCAL_POSITION_NED is the estimate, fused from a 3 Pa (0.25 m)
    # barometer: on the ground it wanders by a few centimetres (runs: -0.048..+0.031 m over the
    # last 3 s; one CI run ended at -0.052 m), so the last 2 s are averaged and allowed 0.1 m.
    last = pos[pos[:, 0] > pos[-1, 0] - 2.0]
    assert abs(last[:, 3].mean()) < 0.1 and np.abs(last[:, 3]).max() < 0.15
    assert math.hypot(pos[-1, 1], pos[-1, 2]) < 1.0
    hb = rec["heartbeat"]
    assert hb[-1, 2] == 0                                       # last HEARTBEAT: disarmed
    assert "Landing detected" in list(rec["statustext"])


def test_gcs_demo_with_the_lmi_design_flies_the_square(demo_run):
    """The demo's default, the LMI design: the square to centimetres and a level landing (before
    the vehicle's thrust floor and landed integrator reset, 11 of 16 touchdowns tumbled)."""
    from gcs_tools.demo_args import DEFAULT_CONTROLLER
    assert DEFAULT_CONTROLLER == "lmi"     # the shared run (no --controller) is the LMI design's
    returncode, out, err, out_dir, _wall = demo_run
    print(out[-1500:], err, sep="\n")
    assert [int(s) for s in re.findall(r"MISSION_ITEM_REACHED (\d+)", out)] == [0, 1, 2, 3, 4]
    pos = np.load(out_dir / "telemetry.npz")["position"]
    for n, e in SQUARE_NED[:4]:
        assert np.hypot(pos[:, 1] - n, pos[:, 2] - e).min() < 0.5
    assert returncode == 0, err
    assert (out_dir / "path_top.png").exists()      # written also when the flight failed
