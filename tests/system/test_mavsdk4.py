"""MAVSDK 4.x, the native binding ``pip install mavsdk`` gives today, against our vehicle (issue 20).

The test extra's MAVSDK is 3.x (the gRPC asyncio API, also imported as ``mavsdk``; its tests
are test_mavlink_mavsdk.py, test_mavsdk_*.py, test_offboard_acceleration.py). Our 4.x client
scripts (tests/system/mavsdk4_clients) fly the same behaviours with the 4.x API and report
what they measured; the ``mavsdk4`` fixture installs 4.x once into the pytest cache and runs
them as subprocesses (tests/helpers/mavsdk4.py). One one-process SITL for the module (the
vehicle of `sitl up` without Zenoh, as the 3.x tests fly; paced to 10x; measured over this
module, about a quarter of `sitl up`'s CPU time per simulated second: 0.09 against 0.38 s): the
first test reads the vehicle as booted, each flight starts on the ground disarmed where the one
before ended.
"""
import math
import os
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

HOME = (47.397742, 8.545594, 488.0)
START_TIMEOUT = 180.0   # [s] of wall clock for the SITL to come up (numba's first compile on a loaded host)


@pytest.fixture(scope="module")
def vehicle():
    from sitl_process import GroundStation, standalone

    with standalone(speed=10.0) as (proc, gcs_port, api_port):
        gcs = GroundStation(gcs_port)
        try:
            gcs.connect(START_TIMEOUT)   # up: a fresh clone compiles its numba steps first
        finally:
            gcs.close()
        yield {"gcs_port": gcs_port, "api_port": api_port}
        print(f"one-process SITL: {_cpu_seconds(proc.pid):.1f} CPU seconds for the module")


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] process `pid` used so far (Linux /proc; nan elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _url(vehicle) -> str:
    return f"udpin://127.0.0.1:{vehicle['api_port']}"


def test_mavsdk4_health_stream_rates_telemetry_and_parameters(vehicle, mavsdk4):
    r = mavsdk4.run("telemetry_params", _url(vehicle))
    print(f"MAVSDK {mavsdk4.version}: ATTITUDE_QUATERNION {r['attitude_hz']:.1f} Hz, position "
          f"{r['position_hz']:.1f} Hz of simulation time; refused {r['refused']}")
    assert r["health"] == {"armable": True, "local": True, "gyro": True}
    assert r["version"] == [0, 1, 0]
    # PX4's onboard profile on the API link (MAVLINK.md): ATTITUDE_QUATERNION 50 Hz,
    # GLOBAL_POSITION_INT 30 Hz, in simulation time.
    assert r["attitude_hz"] == pytest.approx(50.0, rel=0.05)
    assert r["position_hz"] == pytest.approx(30.0, rel=0.1)
    lat, lon, alt = r["truth"]
    assert (lat, lon) == (pytest.approx(HOME[0], abs=1e-6), pytest.approx(HOME[1], abs=1e-6))
    assert alt == pytest.approx(HOME[2], abs=0.2)
    assert r["home"][:2] == [pytest.approx(HOME[0], abs=1e-6), pytest.approx(HOME[1], abs=1e-6)]
    assert abs(r["down_m"]) < 0.5                                # on the ground
    assert r["heading_deg"] == pytest.approx(90.0, abs=5.0)      # the nose points East (psi = 0)
    assert r["imu_down"] < -5.0                                  # at rest: -g along body down
    assert 800 < r["pressure_hpa"] < 1013.25                     # 488 m above sea level
    assert abs(r["epoch_s"] - r["wall_s"]) < 3600                # a real unix time
    assert r["hardware_uid"].strip("0") != ""
    assert r["cruise"] == pytest.approx(5.0) and r["rcl"] == [0, 4, 0]
    # Refused, answered at once (not after MAVSDK's retries and timeouts), and not applied.
    assert r["refused"]["unknown"][0] == "DOES_NOT_EXIST"
    assert r["refused"]["wrong_type"][0] in ("WRONG_TYPE", "TYPE_MISMATCH")
    assert r["refused"]["out_of_range"][0] != "ACCEPTED"
    assert all(seconds < 2.0 for _name, seconds in r["refused"].values())
    assert r["cruise_after"] == pytest.approx(5.0) and r["ctrl_after"] == 1


def test_mavsdk4_action_takeoff_hold_and_land(vehicle, mavsdk4):
    r = mavsdk4.run("action_flight", _url(vehicle))
    assert r["takeoff_alt"] == pytest.approx(3.5)
    low, high = r["held"]
    assert 3.3 < low and high < 3.8                   # held at the take-off altitude
    assert abs(r["landed_alt"]) < 0.3
    # PX4's land detector states, as MAVSDK reports them (EXTENDED_SYS_STATE)
    assert r["states"] == ["ON_GROUND", "TAKING_OFF", "IN_AIR", "LANDING", "ON_GROUND"]
    # the vehicle disarmed itself after the touchdown (COM_DISARM_LAND): the client waited for it


def _north_east(lat, lon, origin):
    return ((lat - origin[0]) * 111_200.0, (lon - origin[1]) * 111_200.0 * math.cos(math.radians(origin[0])))


def test_mavsdk4_mission_plan_uploads_downloads_and_flies_to_its_end(vehicle, mavsdk4):
    r = mavsdk4.run("mission_flight", _url(vehicle))
    for up, down in zip(r["uploaded"], r["downloaded"], strict=True):
        assert down == [pytest.approx(up[0], abs=1e-7), pytest.approx(up[1], abs=1e-7), pytest.approx(up[2])]
    assert r["progress"] == [4, 4] and r["finished"]
    north, east = _north_east(r["end"][0], r["end"][1], r["uploaded"][0])
    assert math.hypot(north - 4.0, east) < 0.6                  # at the last item (its acceptance radius)
    assert r["end"][2] == pytest.approx(3.0, abs=0.5)


def test_mavsdk4_mission_raw_do_jump_delay_and_arm_item_fly_to_the_landing(vehicle, mavsdk4):
    r = mavsdk4.run("mission_raw_jump", _url(vehicle))
    assert r["refused"] != "ACCEPTED"                           # the take-off with param2 5 (INVALID_PARAM2)
    assert r["downloaded"] == r["commands"]
    assert r["arm_item"] == [1.0, 2**31 - 1, 2**31 - 1] and r["jump"] == [2.0, 1.0]
    # 2-3 flown twice (the jump at 4 back to 2 once, then on), the delay, the landing, done (7)
    assert [c for c in r["currents"] if c >= 2] == [2, 3, 4, 2, 3, 4, 5, 6, 7], r["currents"]
    north, east = _north_east(r["end"][0], r["end"][1], r["origin"])
    assert math.hypot(north, east) < 0.5 and abs(r["end"][2]) < 0.3   # the LAND item, at the origin


def test_mavsdk4_offboard_velocity_and_acceleration_then_descent_to_touchdown_and_disarm(vehicle, mavsdk4):
    r = mavsdk4.run("offboard_flight", _url(vehicle))
    print(f"MAVSDK 4.x offboard 1 m/s east: peak {r['peak_east']:.2f} m/s; descent 0.7 m/s: "
          f"fastest {r['max_down']:.2f} m/s")
    assert r["active"] and r["mode"] == "OFFBOARD"
    for north, east, down in r["steady"]:
        assert abs(east - 1.0) < 0.15 and abs(north) < 0.15 and abs(down) < 0.15
    # The step response overshoots (measured 0.35-0.4 m/s on 1 m/s); bounded, then settled.
    assert r["peak_east"] < 1.5
    # An acceleration set-point (PX4's offboard acceleration) turns it round, still in OFFBOARD.
    assert r["west"][1] < -0.5 and abs(r["west"][2]) < 0.2 and r["accel_mode"] == "OFFBOARD"
    assert 0.6 < r["max_down"] < 1.0
    # Touchdown detected in OFFBOARD (no land leg), then the auto-disarm (COM_DISARM_LAND).
    assert r["states"][-1] == "ON_GROUND" and r["mode_at_touchdown"] == "OFFBOARD"
    assert abs(r["alt"]) < 0.3


def test_mavsdk4_manual_take_off_in_position_control_lands_and_disarms(vehicle, mavsdk4):
    r = mavsdk4.run("manual_flight", _url(vehicle))
    assert r["mode"] == "POSCTL" and abs(r["before"]) < 0.3
    assert r["climbed"] and r["top"] > 5.0                      # full throttle lifts it off the ground
    assert r["down"] and r["disarmed"] and abs(r["alt"]) < 0.3
    # PX4 reports TAKING_OFF only for auto take-offs
    assert r["states"] == ["ON_GROUND", "IN_AIR", "ON_GROUND"]


def test_mavsdk4_geofence_refuses_a_goto_into_it_and_rtl_lands_at_home(vehicle, mavsdk4):
    r = mavsdk4.run("rtl_geofence", _url(vehicle))
    commands = [c for c, _p1, _type in r["fence"]]
    assert commands.count(M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION) == 4
    assert commands.count(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION) == 1
    assert all(t == M.MAV_MISSION_TYPE_FENCE for _c, _p1, t in r["fence"])
    assert [p1 for c, p1, _t in r["fence"] if c == M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION] == [4.0] * 4
    assert [p1 for c, p1, _t in r["fence"] if c == M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION] == [80.0]
    # the go-to into the exclusion is acknowledged (PX4's commander) and not flown (its navigator)
    assert r["into_exclusion"] == "ACCEPTED" and math.hypot(*r["stayed"]) < 1.5
    # (north, east) from where the vehicle stood: home is where it armed (PX4's), 15 m away
    assert math.dist(r["reached"], (15.0, 0.0)) < 1.0 and r["rtl"] == "RETURN_TO_LAUNCH"
    assert math.hypot(*r["home"]) < 0.5
    # landed on home
    north, east, alt = r["end"]
    assert math.hypot(north, east) < 1.0, r["end"]
    assert abs(alt) < 0.3 and r["after_clear"] == 0


def test_mavsdk4_sim_gps_used_and_ekf2_sens_en(vehicle, mavsdk4):
    """SIM_GPS_USED in flight (PX4 SIH's): 0 satellites no fix, 10 a 3D fix again; EKF2_SENS_EN's
    bit 0 cleared and set back through the Param plugin, another bit refused."""
    r = mavsdk4.run("gnss_satellites", _url(vehicle))
    assert r["used"] == 10 and r["before"] == ["FIX_3D", 10]
    assert r["lost"] == ["NO_GPS", 0] and r["unhealthy"] and r["back"] == ["FIX_3D", 10]
    assert (r["sens_en"], r["cleared"], r["after"]) == (8191, 8190, 8191)
    assert r["other_bit"] != "SUCCESS"


def test_mavsdk4_gps_failure_injected_and_cleared(vehicle, mavsdk4):
    """Last on the module's vehicle: it leaves it on the ground with its GPS back."""
    r = mavsdk4.run("failure_sensor", _url(vehicle))
    assert r["before"] == ["FIX_3D", 10] and r["lost"] == ["NO_GPS", 0] and r["unhealthy"]
    assert r["back"] == ["FIX_3D", 10]
    assert r["unmodelled"] == "UNSUPPORTED"


# -- the harness itself ---------------------------------------------------------------------------
def test_mavsdk4_events_plugin_decodes_an_arming_denial(vehicle, mavsdk4):
    """The events protocol (issue 20): the denial's EVENT, decoded by MAVSDK 4.x from the
    vehicle's metadata, reads as the STATUSTEXT's reason says it, in PX4's namespace."""
    r = mavsdk4.run("events_denial", _url(vehicle))
    assert r["refused"] == "COMMAND_DENIED" and r["denied"]
    assert r["events"] == [["Arming denied: AUTO.FOLLOW_TARGET does not arm: take off first", "px4",
                            "commander_arm_denied_reason", "CRITICAL"]]


def test_mavsdk4_events_health_and_arming_checks_report(vehicle, mavsdk4):
    """PX4's health and arming check report (issue 20) as MAVSDK 4.x decodes it: Hold can arm,
    Follow Me cannot, with its problem; every mode's problems in all_problems."""
    r = mavsdk4.run("health_report", _url(vehicle))
    assert r["hold"]["can_arm"] and r["hold"]["problems"] == []
    assert "no offboard setpoints" in r["hold"]["all"]
    assert r["follow"]["mode"] == "Follow Me" and not r["follow"]["can_arm"]
    assert r["follow"]["problems"] == ["AUTO.FOLLOW_TARGET does not arm: take off first"]


def test_mavsdk4_install_without_the_registry_fails_with_pip_s_words(tmp_path, monkeypatch):
    """An unreachable registry (a closed loopback port) is an error with pip's reason, not a pass
    or a skip; only pip told to be offline (PIP_NO_INDEX) marks it as offline (the fixture skips)."""
    import mavsdk4

    monkeypatch.delenv("QP_MAVSDK4_PATH", raising=False)
    monkeypatch.delenv("PIP_NO_INDEX", raising=False)
    monkeypatch.setenv("PIP_CONFIG_FILE", os.devnull)                  # no configured indexes or links
    monkeypatch.setenv("PIP_INDEX_URL", "http://127.0.0.1:9/simple")   # the discard port: nothing there
    with pytest.raises(mavsdk4.Mavsdk4Unavailable) as err:
        mavsdk4.install(tmp_path)
    assert not err.value.offline
    message = str(err.value)
    assert "pip install" in message and "mavsdk>=4.1,<5" in message and "No matching distribution" in message
    assert not list(tmp_path.glob("cp*/mavsdk"))                       # nothing half-installed kept
    for value, offline in (("1", True), ("true", True), ("0", False), ("", False)):
        monkeypatch.setenv("PIP_NO_INDEX", value)
        assert mavsdk4._offline() is offline
