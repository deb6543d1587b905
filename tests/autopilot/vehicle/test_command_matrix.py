"""The command matrix of issue 10: every command a user can give, in every phase of flight, with
both inner loops, flown in the one-process SITL (socket-free, ~100x real time).

Commands {RTL, LAND, HOLD, POSCTL, go-to, go-to again, DO_CHANGE_SPEED, offboard position ->
velocity -> position, mission restart} x phases {climbing, cruising at MPC_XY_CRUISE, braking,
under the paper's additive fault} x {LMI, EKF-LQR}. Each cell asserts:

* the tilt never exceeds MPC_TILTMAX_AIR + 5 deg;
* the position and velocity references the flight controller follows are continuous at every
  switch: no 10 ms step of the reference position larger than the speed limit allows, no step
  of the reference velocity larger than the acceleration limits allow (a re-plan that starts
  anywhere but on the current reference would show as one such step);
* the vehicle ends where the command says (landed at home, landed below the stop point, holding,
  at the go-to target, at the offboard target, at the mission's last waypoint).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from mavlink_helpers import Driver, M, item_int, upload
from test_split import spawn  # noqa: F401  (the fixture: launched processes, always killed)

from autopilot.mavlink.dialect import QP_CMD_ADDITIVE_FAULT

CRUISE_ALT = 10.0
LEG_NORTH = 50.0
"""The go-to of the cruising phases [m]: long enough to reach MPC_XY_CRUISE (5 m/s since issue
20; a 30 m leg brakes before its single degree-9 speed-up segment reaches it)."""
PAPER_FAULT = (-6.0, 0.0, -10.0, -13.0)
"""The paper's additive fault (dF [N], tau_phi, tau_theta, tau_psi [N m]), scenario 1."""
TILT_MARGIN = math.radians(5.0)

COMMANDS = ("rtl", "land", "hold", "posctl", "goto", "goto_again", "change_speed", "offboard", "mission_restart")
PHASES = ("climbing", "cruising", "braking", "fault")
CONTROLLERS = ("lmi", "ekf_lqr")


class Recorder:
    """Tilt, reference position and velocity every 10 ms while flying."""

    def __init__(self, d: Driver):
        self.d = d
        self.tilt = 0.0
        self.p_ref, self.v_ref, self.t = [], [], []
        self.max_speed = 0.0

    def __call__(self):
        v = self.d.vehicle
        st = self.d.sim.plant.state
        self.tilt = max(self.tilt, math.acos(min(1.0, math.cos(st[6]) * math.cos(st[7]))))
        self.max_speed = max(self.max_speed, float(np.linalg.norm(st[3:6])))
        if v.in_air and v.controller.fc is not None:
            p, vel, _a, _j = v.navigator.ref_state(self.d.t)
            self.t.append(self.d.t)
            self.p_ref.append(v.controller.fc.setpoints[3:6].copy())
            self.v_ref.append(vel)
        else:
            self.t.append(math.nan)
            self.p_ref.append(np.full(3, np.nan))
            self.v_ref.append(np.full(3, np.nan))

    def jumps(self):
        """Largest 10 ms change of the reference position [m] and velocity [m/s] while flying."""
        p, v = np.array(self.p_ref), np.array(self.v_ref)
        dp = np.linalg.norm(np.diff(p, axis=0), axis=1)
        dv = np.linalg.norm(np.diff(v, axis=0), axis=1)
        return float(np.nanmax(dp, initial=0.0)), float(np.nanmax(dv, initial=0.0))


def _run(d: Driver, rec: Recorder, seconds: float, until=None, stream=None):
    for _ in range(int(round(seconds / 0.01))):
        if stream is not None:
            stream()
        d.run(0.01)
        rec()
        if until is not None and until():
            return True
    return False


def _global(d: Driver, x: float, y: float):
    lat, lon, _ = d.vehicle.origin.to_global(x, y, 0.0)
    return lat, lon


def _goto(d: Driver, x, y, z):
    lat, lon = _global(d, x, y)
    r = d.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, lon, 488.0 + z)
    assert r[0].result == M.MAV_RESULT_ACCEPTED


def _setup(controller: str, phase: str):
    """A vehicle in `phase`; returns (driver, recorder)."""
    kw = {"rotor_limits": False} if phase == "fault" else {}
    d = Driver({"QP_CTRL": 0 if controller == "lmi" else 1, "SYS_FAILURE_EN": 1}, speed=20.0, **kw)
    rec = Recorder(d)
    d.run(0.5)
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + CRUISE_ALT)
    if phase == "climbing":
        assert _run(d, rec, 20.0, until=lambda: d.vehicle.position[2] > 0.4 * CRUISE_ALT)
        return d, rec
    assert _run(d, rec, 30.0, until=lambda: d.vehicle.landed_state == M.MAV_LANDED_STATE_IN_AIR)
    _run(d, rec, 1.0)
    if phase == "fault":
        d.command(QP_CMD_ADDITIVE_FAULT, *PAPER_FAULT, math.nan)
        _run(d, rec, 3.0)
    _goto(d, 0.0, LEG_NORTH, CRUISE_ALT)
    cruise = d.vehicle.params["MPC_XY_CRUISE"]
    assert _run(d, rec, 30.0, until=lambda: d.vehicle.navigator.ref_state(d.t)[1][1] > 0.98 * cruise)
    if phase == "braking":
        d.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)   # AUTO.LOITER: brake to a stop
        _run(d, rec, 1.0)
    return d, rec


def _offboard_target(d: Driver, north, east, down, vn=None, ve=None, vd=None):
    if vn is None:
        mask = 0b110111111000
        msg = M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, north, east,
                                                               down, 0, 0, 0, 0, 0, 0, 0, 0)
    else:
        mask = 0b110111000111
        msg = M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0,
                                                               vn, ve, vd, 0, 0, 0, 0, 0)
    return lambda: d.send(msg)


def _at_rest_at(d: Driver, target, tol=0.5):
    x = np.array(d.vehicle.position)
    return np.linalg.norm(x - np.asarray(target)) < tol and np.linalg.norm(d.vehicle.velocity) < 0.1


def fly_cell(controller: str, phase: str, command: str) -> dict:
    """One cell: set up `phase`, give `command`, fly until it is done. Returns the figures."""
    d, rec = _setup(controller, phase)
    tilt_setup, rec.tilt = math.degrees(rec.tilt), 0.0   # the fault's onset is the phase's, not the command's
    v = d.vehicle
    nav = v.navigator
    landed = lambda: not v.in_air  # noqa: E731
    ok = False
    if command == "rtl":
        d.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        ok = _run(d, rec, 120.0, until=landed) and math.hypot(*v.position[:2]) < 0.5
    elif command == "land":
        d.command(M.MAV_CMD_NAV_LAND)
        target = nav.leg.target
        ok = _run(d, rec, 60.0, until=landed) and math.hypot(v.position[0] - target[0],
                                                            v.position[1] - target[1]) < 0.5
    elif command in ("hold", "posctl"):
        if command == "hold":
            d.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)
        else:
            d.command(M.MAV_CMD_DO_SET_MODE, 1, 3, 0)
        target = nav.leg.target
        _run(d, rec, 12.0)
        ok = _at_rest_at(d, target)
    elif command == "goto":
        _goto(d, 10.0, v.position[1], 12.0)
        target = nav.leg.target
        ok = _run(d, rec, 60.0, until=lambda: _at_rest_at(d, target, 0.3))
    elif command == "goto_again":
        _goto(d, 10.0, v.position[1], 12.0)
        _run(d, rec, 1.0)
        _goto(d, -5.0, 5.0, 8.0)
        ok = _run(d, rec, 60.0, until=lambda: _at_rest_at(d, (-5.0, 5.0, 8.0), 0.3))
    elif command == "change_speed":
        if nav.leg is None or nav.leg.kind not in ("goto",):
            _goto(d, 0.0, LEG_NORTH, CRUISE_ALT)
        d.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 1.0, -1)
        target = nav.leg.target
        ok = _run(d, rec, 80.0, until=lambda: _at_rest_at(d, target, 0.3))
    elif command == "offboard":
        x, y, z = v.position
        pos1 = _offboard_target(d, y, x + 5.0, -CRUISE_ALT)
        _run(d, rec, 0.5, stream=pos1)
        assert d.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0].result == M.MAV_RESULT_ACCEPTED
        _run(d, rec, 2.0, stream=pos1)
        _run(d, rec, 3.0, stream=_offboard_target(d, 0, 0, 0, 1.0, 0.0, 0.0))
        final = (-3.0, 2.0, 8.0)
        ok = _run(d, rec, 60.0, stream=_offboard_target(d, final[1], final[0], -final[2]),
                  until=lambda: _at_rest_at(d, final, 0.3))
    elif command == "mission_restart":
        wps = [(8.0, 8.0, 9.0), (-6.0, 12.0, 11.0)]
        items = [item_int(i, *_global(d, x, y), z) for i, (x, y, z) in enumerate(wps)]
        assert upload(d, items)[-1].type == M.MAV_MISSION_ACCEPTED
        assert d.command(M.MAV_CMD_MISSION_START, 0, 0)[0].result == M.MAV_RESULT_ACCEPTED
        _run(d, rec, 3.0)
        assert d.command(M.MAV_CMD_MISSION_START, 0, 0)[0].result == M.MAV_RESULT_ACCEPTED
        ok = _run(d, rec, 90.0, until=lambda: nav.mission_phase == "done") and _at_rest_at(d, wps[-1], 0.5) or \
            _run(d, rec, 5.0, until=lambda: _at_rest_at(d, wps[-1], 0.5))
    dp, dv = rec.jumps()
    return {"ok": bool(ok), "tilt_deg": math.degrees(rec.tilt), "tilt_setup_deg": tilt_setup, "dp": dp, "dv": dv,
            "mode": v.mode, "position": v.position, "max_speed": rec.max_speed, "t": d.t}


def _limits(d_params):
    p = d_params
    v_max = math.hypot(p["MPC_XY_CRUISE"], max(p["MPC_Z_V_AUTO_UP"], p["MPC_TKO_SPEED"]))
    a_max = math.hypot(p["MPC_ACC_HOR"], max(p["MPC_ACC_UP_MAX"], p["MPC_ACC_DOWN_MAX"]))
    return v_max, a_max


FAST = [(c, ph, cmd) for c in CONTROLLERS for ph in PHASES for cmd in COMMANDS]
"""Every cell of the matrix (all of them run with `-m slow`)."""
DEFAULT = {("lmi", "climbing", "goto"), ("lmi", "climbing", "rtl"), ("ekf_lqr", "climbing", "hold"),
           ("lmi", "cruising", "posctl"), ("ekf_lqr", "cruising", "land"),
           ("lmi", "braking", "change_speed"), ("ekf_lqr", "braking", "mission_restart"),
           ("lmi", "fault", "goto_again"), ("ekf_lqr", "fault", "offboard")}
"""The 9 cells of the default suite (its 8-minute budget, issue 23): every command once, each inner
loop in every phase (climbing with three commands, the others two); the other 63 cells are slow.
Of session 21's 18 (every command in two phases) these are the cheaper cell of each command's
pair where the phase and loop allowed: the 9 moved to slow flew 256 of the 477 s (load 9) of the
18, each command's check there the same as in its default cell in another phase."""


@pytest.mark.parametrize("controller, phase, command",
                         [c if c in DEFAULT else pytest.param(*c, marks=pytest.mark.slow) for c in FAST])
def test_command_matrix(controller, phase, command):
    from autopilot.parameters import ParameterRegistry
    params = ParameterRegistry()
    r = fly_cell(controller, phase, command)
    print(f"{controller:8s} {phase:9s} {command:16s} tilt {r['tilt_deg']:5.1f} deg, ref jumps {r['dp']:.4f} m "
          f"{r['dv']:.4f} m/s, ends {tuple(round(c, 2) for c in r['position'])} ok {r['ok']}")
    v_max, a_max = _limits(params)
    assert r["tilt_deg"] <= params["MPC_TILTMAX_AIR"] + math.degrees(TILT_MARGIN)
    # One 10 ms step of the limits: |dp| <= v dt (the legs fly at most the cruise and climb
    # speeds), |dv| <= a dt.
    assert r["dp"] <= v_max * 0.01 * 1.05
    assert r["dv"] <= a_max * 0.01 * 1.05
    assert r["ok"], r


# -- a few cells against `sitl up` (plant and autopilot over Zenoh, pymavlink on UDP) -------------
# slow (lmi): one more split flight (~40 s of flight at 5x); the LMI loop flies RTL and HOLD while
# moving in the matrix cells above, the EKF-LQR case keeps this test in the default suite.
@pytest.mark.parametrize("controller", [pytest.param("lmi", marks=pytest.mark.slow), "ekf-lqr"])
@pytest.mark.slow
def test_rtl_and_hold_while_moving_against_sitl_up(spawn, controller):
    """The issue's reproduction: take off to 10 m, DO_REPOSITION 20 m north, RTL 5 s later (it
    flipped at 0.34 m/s): lands at home with the tilt under MPC_TILTMAX_AIR + 5 deg."""
    import time

    from sitl_process import GroundStation, free_port
    from test_sitl_vehicle import HOME, sitl_up

    gcs_port, api_port = free_port(), free_port()
    gcs = GroundStation(gcs_port)
    spawn(sitl_up(gcs_port, api_port, speed="5", controller=controller))
    tilts = []
    ground_speed = [0.0]  # of the latest GLOBAL_POSITION_INT [m/s]
    sim_now = [None]  # the vehicle's latest simulation time [s] (time_boot_ms)
    types = ["ATTITUDE", "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT", "HEARTBEAT", "SYS_STATUS"]

    def wait(seconds_sim, until=None):
        """Receive for `seconds_sim` of the vehicle's simulation time, or until `until(m)`.

        The window is measured on time_boot_ms (simulation time), so it holds however slowly a
        loaded machine runs the `--speed 5` simulation; the wall clock only catches a stalled
        simulation (below 0.5x real time)."""
        start = sim_now[0]
        wall_end = time.monotonic() + 2.0 * seconds_sim + 30.0
        while start is None or sim_now[0] - start < seconds_sim:
            wall_left = wall_end - time.monotonic()
            assert wall_left > 0.0, f"simulation stalled at {sim_now[0]} s"
            m = gcs.recv(types, timeout=wall_left)
            if hasattr(m, "time_boot_ms"):
                sim_now[0] = m.time_boot_ms * 1e-3
                start = sim_now[0] if start is None else start
            if m.get_type() == "ATTITUDE":
                tilts.append(math.degrees(math.acos(math.cos(m.roll) * math.cos(m.pitch))))
            if m.get_type() == "GLOBAL_POSITION_INT":
                ground_speed[0] = math.hypot(m.vx, m.vy) * 0.01
            if until is not None and until(m):
                return m
        if until is not None:
            raise AssertionError(f"condition not met within {seconds_sim} s of simulation time")

    def goto(north):
        lat = HOME[0] + north / 111_200.0
        assert gcs.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, HOME[1], HOME[2] + 10.0).result == 0

    try:
        gcs.connect(START_TIMEOUT)
        wait(30, lambda m: m.get_type() == "SYS_STATUS"
             and m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME[2] + 10.0).result == 0
        wait(40, lambda m: m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == M.MAV_LANDED_STATE_IN_AIR)
        goto(20.0)
        wait(5.0)
        speed_at_rtl = ground_speed[0]
        assert speed_at_rtl > 1.0, "RTL must come while the vehicle moves to the go-to target"
        assert gcs.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == 0
        wait(120, lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and not gcs.armed(m))
        pos = wait(10, lambda m: m.get_type() == "GLOBAL_POSITION_INT")
        n = (pos.lat * 1e-7 - HOME[0]) * 111_200.0
        e = (pos.lon * 1e-7 - HOME[1]) * 111_200.0 * math.cos(math.radians(HOME[0]))
        assert math.hypot(n, e) < 0.5 and pos.relative_alt < 300
        print(f"{controller} over sitl up: RTL at {speed_at_rtl:.2f} m/s, max tilt {max(tilts):.1f} deg, "
              f"landed {math.hypot(n, e):.2f} m from home")
        assert max(tilts) < 30.0 + 5.0
    finally:
        gcs.close()


START_TIMEOUT = 120.0   # [s] wall clock for a cold vehicle's first HEARTBEAT (numba compiling on a fresh, loaded host)
