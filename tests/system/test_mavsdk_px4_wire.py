"""What PX4's MAVSDK integration tests need of the wire (issue 20), with unmodified MAVSDK over
real UDP: an unknown parameter is answered (PARAM_ERROR), not left to time out; ground truth
(HIL_STATE_QUATERNION) streams when asked; failure injection follows SYS_FAILURE_EN (PX4's
default 0). MAVSDK 3.x (the gRPC binding pinned here) in this interpreter; the same with MAVSDK
4.x (the native binding, also imported as ``mavsdk``): test_mavsdk4.py, through the suite's own
4.x install (tests/helpers/mavsdk4.py)."""
import asyncio
import math
import socket
import time
import warnings

import pytest
from mavsdk_helpers import first
from sitl_process import GroundStation, M, free_port, standalone

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk import System
    from mavsdk.failure import FailureError, FailureType, FailureUnit
    from mavsdk.param import ParamError

HOME = (47.397742, 8.545594, 488.0)


async def _px4_wire(api_port):
    drone = System(port=free_port(kind=socket.SOCK_STREAM))
    await drone.connect(system_address=f"udpin://127.0.0.1:{api_port}")
    await first(drone.core.connection_state(), lambda s: s.is_connected, 30)
    await first(drone.telemetry.health(), lambda h: h.is_armable, 30)
    out = {}
    # 1. Unknown names: PARAM_ERROR ends MAVSDK's request at once (it retried until its timeout).
    for name, call in (("get", lambda: drone.param.get_param_float("COM_OBL_RC_ACT")),
                       ("set", lambda: drone.param.set_param_int("NO_SUCH_PX4_P", 1))):
        t0 = time.monotonic()
        with pytest.raises(ParamError) as err:
            await call()
        out[name] = (time.monotonic() - t0, err.value._result.result.name)
    # PX4 parameters PX4's tests set: they read back (EKF2_HGT_REF: the EKF's height reference, PX4's default 0).
    assert await drone.param.get_param_int("COM_RCL_EXCEPT") == 0
    await drone.param.set_param_int("COM_RCL_EXCEPT", 4)
    assert await drone.param.get_param_int("COM_RCL_EXCEPT") == 4
    assert await drone.param.get_param_int("EKF2_HGT_REF") == 0
    # 2. Ground truth at rest on the ground: home.
    await drone.telemetry.set_rate_ground_truth(15.0)
    gt = await first(drone.telemetry.ground_truth(), lambda g: math.isfinite(g.latitude_deg), 10)
    out["truth"] = (gt.latitude_deg, gt.longitude_deg, gt.absolute_altitude_m)
    n, t0 = 0, time.monotonic()
    async for _g in drone.telemetry.ground_truth():
        n += 1
        if n == 20:
            break
    out["truth_wall_s"] = time.monotonic() - t0
    await drone.telemetry.set_rate_actuator_output_status(20.0)
    aos = await first(drone.telemetry.actuator_output_status(), lambda a: len(a.actuator) >= 4, 10)
    out["outputs"] = (aos.active, list(aos.actuator[:4]))
    # 3. SYS_FAILURE_EN 0 (PX4 firmware's default; this vehicle starts with it): MAVSDK reports
    # DISABLED (its Failure plugin reads the
    # parameter once, when it starts; the vehicle answers DENIED, as PX4). Set to 1 here, the
    # command is accepted (sent below on the GCS link).
    with pytest.raises(FailureError) as err:
        await drone.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
    out["disabled"] = err.value._result.result.name
    await drone.param.set_param_int("SYS_FAILURE_EN", 1)
    return out


def test_mavsdk3_unknown_parameter_ground_truth_and_failure_gate():
    with standalone("--param", "SYS_FAILURE_EN=0", speed=2.0) as (_proc, gcs_port, api_port):
        gcs = GroundStation(gcs_port)
        try:
            gcs.connect()
            denied = gcs.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF, 1)
            out = asyncio.run(_px4_wire(api_port))
            gcs.drain()   # CI: the ack waited behind the MAVSDK session's telemetry (5 s timeout)
            accepted = gcs.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OK, 0)
        finally:
            gcs.close()
    assert denied.result == M.MAV_RESULT_DENIED and accepted.result == M.MAV_RESULT_ACCEPTED
    print(f"MAVSDK 3.x: unknown get answered in {out['get'][0]:.3f} s ({out['get'][1]}), "
          f"set in {out['set'][0]:.3f} s ({out['set'][1]}); 20 ground-truth samples in "
          f"{out['truth_wall_s']:.2f} s wall at 2x; injection with SYS_FAILURE_EN 0: {out['disabled']}")
    assert out["get"][0] < 1.0 and out["set"][0] < 1.0
    lat, lon, alt = out["truth"]
    assert (lat, lon) == (pytest.approx(HOME[0], abs=1e-6), pytest.approx(HOME[1], abs=1e-6))
    assert alt == pytest.approx(HOME[2], abs=0.2)
    # 15 Hz of simulation time at 2x: 30 a wall second, 20 in about 0.67 s (a loaded host: slower).
    assert out["truth_wall_s"] < 5.0
    assert out["outputs"] == (4, [900.0] * 4)
    assert out["disabled"] in ("DISABLED", "DENIED")


def _yaw_deg(q) -> float:
    """Yaw [deg] of a quaternion (w, x, y, z): ZYX Euler, clockwise from North in NED."""
    w, x, y, z = q
    return math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


async def _home_without_fix(api_port):
    """PX4's test_home_yaw_captured_when_local_position_invalid in our words, MAVSDK 3.x: the
    heading on the ground with no fix, then a fix the EKF does not fuse (EKF2_SENS_EN bit 0
    off) and home appearing; (yaw on the ground [deg], home seen before the fix, home, position ok)."""
    drone = System(port=free_port(kind=socket.SOCK_STREAM))
    await drone.connect(system_address=f"udpin://127.0.0.1:{api_port}")
    await first(drone.core.connection_state(), lambda s: s.is_connected, 30)
    gps = await first(drone.telemetry.gps_info(), lambda g: True, 10)
    health = await first(drone.telemetry.health(), lambda h: True, 10)
    await asyncio.sleep(5.0)   # 10 s of the vehicle's time at 2x
    yaw = (await first(drone.telemetry.attitude_euler(), lambda a: True, 10)).yaw_deg
    sens_en = await drone.param.get_param_int("EKF2_SENS_EN")
    await drone.param.set_param_int("EKF2_SENS_EN", sens_en & ~1)
    await drone.param.set_param_int("SIM_GPS_USED", 10)
    home = await first(drone.telemetry.home(), lambda p: math.isfinite(p.latitude_deg), 20)
    position_ok = (await first(drone.telemetry.health(), lambda h: True, 10)).is_local_position_ok
    return dict(yaw=yaw, fix=gps.fix_type.name, sats=gps.num_satellites, home_ok=health.is_home_position_ok,
                home=(home.latitude_deg, home.longitude_deg), position_ok=position_ok)


def test_mavsdk3_home_is_set_with_the_heading_once_a_fix_comes_though_unfused():
    """Started as PX4's CI starts its home-yaw test (heading 135 deg, SIM_GPS_USED 0 at boot):
    no fix and no home at first; the fix arrives while the EKF does not fuse it, and home is set
    from the receiver with the vehicle's heading (HOME_POSITION's quaternion on the GCS link)."""
    with standalone("--heading-deg", "135", "--param", "SIM_GPS_USED=0", speed=2.0) as (_proc, gcs_port, api_port):
        gcs = GroundStation(gcs_port)
        try:
            gcs.connect()
            r = asyncio.run(_home_without_fix(api_port))
            hp = gcs.recv("HOME_POSITION", timeout=10)
        finally:
            gcs.close()
    assert r["fix"] == "NO_GPS" and r["sats"] == 0 and not r["home_ok"], r
    assert abs(r["yaw"] - 135.0) < 2.0, r
    assert abs(_yaw_deg(hp.q) - r["yaw"]) < 2.0, (list(hp.q), r)          # PX4's test allows 20 deg
    assert abs(r["home"][0] - HOME[0]) < 1e-5 and abs(r["home"][1] - HOME[1]) < 1e-5, r
    assert not r["position_ok"], r                                           # unfused: local position invalid
