"""What PX4's MAVSDK integration tests need of the wire (issue 20), with unmodified MAVSDK over
real UDP: an unknown parameter is answered (PARAM_ERROR), not left to time out; ground truth
(HIL_STATE_QUATERNION) streams when asked; failure injection follows SYS_FAILURE_EN (PX4's
default 0). MAVSDK 3.x (the gRPC binding pinned here) in this interpreter; MAVSDK 4.x (the
native binding, also imported as ``mavsdk``) in its own interpreter when one is installed
(``QP_MAVSDK4_PYTHON``, default /work/venv-px4/bin/python), else that test is skipped."""
import asyncio
import math
import os
import socket
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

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
MAVSDK4_PYTHON = os.environ.get("QP_MAVSDK4_PYTHON", "/work/venv-px4/bin/python")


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
    # 3. SYS_FAILURE_EN 0 (default): MAVSDK reports DISABLED (its Failure plugin reads the
    # parameter once, when it starts; the vehicle answers DENIED, as PX4). Set to 1 here, the
    # command is accepted (sent below on the GCS link).
    with pytest.raises(FailureError) as err:
        await drone.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
    out["disabled"] = err.value._result.result.name
    await drone.param.set_param_int("SYS_FAILURE_EN", 1)
    return out


def test_mavsdk3_unknown_parameter_ground_truth_and_failure_gate():
    with standalone(speed=2.0) as (_proc, gcs_port, api_port):
        gcs = GroundStation(gcs_port)
        try:
            gcs.connect(30)
            denied = gcs.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF, 1)
            out = asyncio.run(_px4_wire(api_port))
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


MAVSDK4_SCRIPT = textwrap.dedent("""
    import math, sys, time
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sdk.add_any_connection(sys.argv[1])
    system = sdk.first_autopilot(timeout_s=30.0)
    assert system is not None, "no autopilot"
    param, telemetry = Param(system), Telemetry(system)
    t0 = time.monotonic()
    try:
        param.get_param_float("COM_OBL_RC_ACT")
        raise SystemExit("unknown parameter read succeeded")
    except Exception as e:
        print("unknown", round(time.monotonic() - t0, 3), type(e).__name__, flush=True)
    telemetry.set_rate_ground_truth(15.0)
    deadline = time.monotonic() + 10
    while not math.isfinite(telemetry.ground_truth().latitude_deg) and time.monotonic() < deadline:
        time.sleep(0.05)
    gt = telemetry.ground_truth()
    print("truth", gt.latitude_deg, gt.longitude_deg, gt.absolute_altitude_m, flush=True)
    sdk.destroy()
""")


def test_mavsdk4_unknown_parameter_and_ground_truth():
    if not Path(MAVSDK4_PYTHON).exists():
        pytest.skip(f"no MAVSDK 4.x interpreter at {MAVSDK4_PYTHON} (QP_MAVSDK4_PYTHON)")
    with standalone(speed=2.0) as (_proc, _gcs, api_port):
        r = subprocess.run([MAVSDK4_PYTHON, "-c", MAVSDK4_SCRIPT, f"udpin://0.0.0.0:{api_port}"],
                           capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": ""})
    print(r.stdout, r.stderr[-2000:] if r.returncode else "", file=sys.stderr)
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    lines = dict(line.split(" ", 1) for line in r.stdout.splitlines() if " " in line)
    seconds, _kind = lines["unknown"].split()[:2]
    assert float(seconds) < 1.0
    lat, lon, alt = (float(v) for v in lines["truth"].split())
    assert (lat, lon) == (pytest.approx(HOME[0], abs=1e-6), pytest.approx(HOME[1], abs=1e-6))
    assert alt == pytest.approx(HOME[2], abs=0.2)
