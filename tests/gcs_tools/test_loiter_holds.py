"""The shipped takeoff_hover_land holds its altitude during the loiter (issue 20).

Its NAV_LOITER_TIME item is "here" (latitude and longitude 0); the scenario engine once sent
altitude 0 with it, and the vehicle flew to the ground and sat there armed and IN_AIR (on the
ground from 19.5 s). Asserted on the flight's own .tlog: from the loiter's MISSION_ITEM_REACHED
on, 5 s at 5 m, IN_AIR, before the landing item starts.
"""
from pymavlink import mavutil

from gcs_tools.scenario_tests.embedded import EmbeddedBackend
from gcs_tools.scenario_tests.engine import mission_items, run_scenario
from gcs_tools.scenario_tests.runner import shipped_files
from gcs_tools.scenario_tests.schema import load_file


def test_takeoff_hover_land_holds_5_m_for_its_5_s_loiter(tmp_path):
    (path,) = [f for f in shipped_files() if f.stem == "takeoff_hover_land"]
    sc = load_file(path)
    loiter = mission_items(sc)[1]
    assert loiter.command == 19 and loiter.z == 5.0          # the take-off's altitude, not 0
    r = run_scenario(sc, EmbeddedBackend, log_path=tmp_path / "thl.tlog")
    assert r.passed, r.failures()
    log = mavutil.mavlink_connection(str(tmp_path / "thl.tlog"))
    t_loiter, t_now, landed_state = None, 0.0, None
    during = []
    while (m := log.recv_match(type=["LOCAL_POSITION_NED", "MISSION_ITEM_REACHED", "EXTENDED_SYS_STATE",
                                     "MISSION_CURRENT"])) is not None:
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            t_now = m.time_boot_ms * 1e-3
            if t_loiter is not None and t_now <= t_loiter + 5.0:
                during.append((t_now, -m.z, landed_state))
        elif kind == "EXTENDED_SYS_STATE":
            landed_state = m.landed_state
        elif kind == "MISSION_ITEM_REACHED" and m.seq == 1:
            t_loiter = t_now
    assert t_loiter is not None and during[-1][0] >= t_loiter + 4.9
    alts = [z for _t, z, _s in during]
    assert min(alts) > 4.7 and max(alts) < 5.3, (min(alts), max(alts))
    assert {s for _t, _z, s in during} == {mavutil.mavlink.MAV_LANDED_STATE_IN_AIR}
