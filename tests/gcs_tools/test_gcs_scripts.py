"""The ground-station scripts of issue 12: .plan missions, parameter files, offboard, watch.

Pure parts alone; the commands end to end against a real standalone SITL over UDP."""
import json
import math

import pytest
from sitl_process import M, standalone

from gcs_tools import cli
from gcs_tools.demo import demo_plan, demo_waypoints
from gcs_tools.link import (
    MavlinkLink,
    PlanItem,
    Trajectory,
    WatchView,
    format_param_file,
    format_plan,
    parse_param_file,
    parse_plan,
    read_mission,
)


def test_plan_round_trip_and_errors():
    items = [PlanItem(M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 47.397742, 8.545594, 10.0),
             PlanItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 47.39792308, 8.54585912, 12.5,
                      param1=2.0, param2=0.5),
             PlanItem(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_FRAME_MISSION, param4=0.0)]
    text = format_plan(items, home=(47.397742, 8.545594, 488.0))
    doc = json.loads(text)
    assert doc["fileType"] == "Plan" and doc["mission"]["firmwareType"] == M.MAV_AUTOPILOT_PX4
    assert doc["mission"]["items"][0]["params"][3] is None            # NaN yaw as null, as QGC writes it
    assert doc["mission"]["plannedHomePosition"] == [47.397742, 8.545594, 488.0]
    back, home = parse_plan(text)
    assert home == (47.397742, 8.545594, 488.0)
    assert len(back) == 3
    for a, b in zip(items, back):
        assert (a.command, a.frame, a.x, a.y, a.z, a.param1, a.param2) == (b.command, b.frame, b.x, b.y, b.z,
                                                                          b.param1, b.param2)
        assert a.param4 == b.param4 or (math.isnan(a.param4) and math.isnan(b.param4))
    doc["mission"]["items"].append({"type": "ComplexItem", "complexItemType": "survey"})
    with pytest.raises(ValueError, match="plan item 4: 'ComplexItem' \\(survey\\)"):
        parse_plan(json.dumps(doc))
    with pytest.raises(ValueError, match="not a QGC plan"):
        parse_plan("QGC WPL 110\n")


def test_param_files_and_trajectories():
    text = "# saved\nMPC_XY_CRUISE 3.5\nMAV_SYS_ID,1\n1\t1\tNAV_DLL_ACT\t2\t6\n"
    assert parse_param_file(text) == [("MPC_XY_CRUISE", 3.5), ("MAV_SYS_ID", 1.0), ("NAV_DLL_ACT", 2.0)]
    with pytest.raises(ValueError, match="line 2: 'x' is not a number"):
        parse_param_file("A 1\nB x\n")
    out = format_param_file({"B": 2.0, "A": 0.1}, integer=lambda n: n == "B")
    assert out.splitlines()[1:] == ["A                0.1", "B                2"]
    traj = Trajectory.from_csv("t,north,east,down\n10,0,0,-5\n12,2,0,-5\n14,2,4,-7\n")
    assert traj.duration == 4.0
    assert traj.at(1.0) == ((1.0, 0.0, -5.0), None) and traj.at(3.0) == ((2.0, 2.0, -6.0), None)
    assert traj.at(99.0)[0] == (2.0, 4.0, -7.0)
    tv = Trajectory.from_csv("0,0,0,-5,1,0,0\n1,1,0,-5,1,0,0\n")
    assert tv.at(0.5) == ((0.5, 0.0, -5.0), (1.0, 0.0, 0.0)) and tv.at(2.0)[1] == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="increasing times"):
        Trajectory.from_csv("0,0,0,0\n0,1,1,1\n")


def test_watch_view_renders_what_it_was_fed():
    v = WatchView()
    assert v.render() == ["waiting for the vehicle's HEARTBEAT ..."]
    v.add(M.MAVLink_heartbeat_message(2, 12, 129 | M.MAV_MODE_FLAG_SAFETY_ARMED, 4 << 16 | 4 << 24, 4, 3))
    v.add(M.MAVLink_local_position_ned_message(12_500, 3.0, 4.0, -10.0, 0.5, 0, 0))
    v.add(M.MAVLink_attitude_message(12_500, math.radians(5), 0, math.radians(90), 0, 0, 0))
    v.add(M.MAVLink_position_target_local_ned_message(12_500, 1, 0, 0.0, 0.0, -10.0, 0, 0, 0, 0, 0, 0, 0, 0))
    v.add(M.MAVLink_statustext_message(4, b"Failsafe: data link lost", 0, 0))
    lines = v.render()
    assert "AUTO.MISSION" in lines[0] and "ARMED" in lines[0] and "t    12.50 s" in lines[0]
    assert "N     3.00  E     4.00  D   -10.00 m" in lines[1]
    assert "roll    5.00" in lines[2] and "yaw   90.00" in lines[2]
    assert v.tracking_error == 5.0 and "tracking error   5.00 m" in lines[3]
    assert lines[-1].endswith("WARNING   Failsafe: data link lost")


def test_plan_params_offboard_watch_against_the_vehicle(tmp_path, capsys):
    with standalone(speed=5.0) as (_proc, gcs_port, api_port):
        url = f"--url=udpin:127.0.0.1:{gcs_port}"
        with MavlinkLink(f"udpin:127.0.0.1:{api_port}") as link:
            link.connect(timeout_s=120)
            home = link.local_origin()
            link.wait_prearm(20)
            # .plan upload with `gcs mission upload`, download as .plan: the same items.
            items = demo_plan(demo_waypoints(), home)
            plan = tmp_path / "square.plan"
            plan.write_text(format_plan(items, (home.lat_deg, home.lon_deg, home.alt_m)))
            assert cli.main(["mission", "upload", str(plan), url]) == 0
            got = link.download_mission()
            assert [(i.command, round(i.x, 7), round(i.y, 7), i.z) for i in got] == \
                [(i.command, round(i.x, 7), round(i.y, 7), i.z) for i in items]
            back = tmp_path / "back.plan"
            assert cli.main(["mission", "download", "--out", str(back), url]) == 0
            _, plan_home = parse_plan(back.read_text())
            assert [i.command for i in read_mission(back)] == [i.command for i in items]
            assert plan_home == pytest.approx((home.lat_deg, home.lon_deg, home.alt_m), abs=1e-6)

            # Parameters: list, save, change, load the saved file back.
            capsys.readouterr()
            assert cli.main(["param", "list", url]) == 0
            listed = dict(ln.split() for ln in capsys.readouterr().out.splitlines())
            assert float(listed["MPC_XY_CRUISE"]) == link.param_get("MPC_XY_CRUISE") and listed["MAV_SYS_ID"] == "1"
            saved = tmp_path / "vehicle.params"
            assert cli.main(["param", "save", str(saved), url]) == 0
            entries = dict(parse_param_file(saved.read_text()))
            assert len(entries) == len(listed) and entries["MPC_XY_CRUISE"] == float(listed["MPC_XY_CRUISE"])
            cruise = entries["MPC_XY_CRUISE"]
            link.param_set("MPC_XY_CRUISE", 2.5)
            assert cli.main(["param", "load", str(saved), url]) == 0
            assert "1 set" in capsys.readouterr().out
            assert link.param_get("MPC_XY_CRUISE") == cruise
            bad = tmp_path / "bad.params"
            bad.write_text("MPC_XY_CRUISE 99\nNO_SUCH_PARAM 1\n")
            assert cli.main(["param", "load", str(bad), url]) == 1
            err = capsys.readouterr().err
            assert "NO_SUCH_PARAM: no such parameter" in err and "refused" in err

            # Offboard: stream, switch, arm, climb to 5 m, then AUTO.LOITER.
            assert cli.main(["offboard", "position", "0", "0", "-5", "--seconds", "12", "--arm", url]) == 0
            out = capsys.readouterr().out
            assert "streaming position NED (0, 0, -5) m for 12 s at 20 Hz" in out and "mode AUTO.LOITER" in out
            link.wait_until(lambda: link.armed and link.mode == "AUTO.LOITER" and abs(link.position_ned[2] + 5) < 0.3,
                            10, "armed in AUTO.LOITER 5 m up")   # (its socket holds the messages of the flight)

            # Watch, one frame.
            assert cli.main(["watch", "--once", url]) == 0
            frame = capsys.readouterr().out.splitlines()
            assert "AUTO.LOITER" in frame[0] and "ARMED" in frame[0]
            d = float(frame[1].split(" D ")[1].split()[0])
            assert abs(d + 5) < 0.5
            assert "health        motors OK   pre-arm checks ok" in frame
