"""The split vehicle's warm-up: a twin vehicle flown for a moment before the real one says ready.

In real time the plant holds an autopilot's last command for 0.1 s of silence, then cuts the
thrust. What a vehicle does for the first time on its first arming and take-off happened
inside its first step boundaries: numba loading the compiled kernels of the authority
monitor, the flight recorder, the log rows, the log's truth rows (read-only as the wire decodes
them: numba compiles and caches another specialisation for them) and the trajectories from its
cache (15-60 ms each), the flight log's first header and block, the first trajectory plans. Together they
stalled the first boundaries 0.1-1.2 s, the plant cut the thrust, and the take-off ended in
"Failsafe: sensor data lost, landing".

:func:`warm_up_vehicle` does all of it once in this process before the handshake: a twin
(the same parameters, its own registry, logs in memory, no links) is armed, takes off, lands
and disarms through the very calls the shell makes (`VehicleShell._boundary` and its 1 kHz
path), on synthetic samples of a vehicle at rest. Nothing of it reaches the real vehicle, the
links or the disk.
"""
from __future__ import annotations

import collections
import io
import math
import os

import numpy as np

from autopilot import parameters as P
from autopilot.logs.logger import FlightLogger
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.parameters import ParameterRegistry
from autopilot.shells.imu_feed import ImuFeed
from quadwire import mac, wire

__all__ = ["warm_up_vehicle", "WARM_UP_STEPS"]

WARM_UP_STEPS = 600
"""Steps the twin flies (0.6 s of simulation time at 1 kHz): arming, take-off, a landing
command and a forced disarm fall at fixed steps of it."""
ROTOR_LIMIT = 1000.0
"""The twin plant's rotor speed limit [rad/s] (the real one comes with the handshake; the
compiled kernels do not depend on its value)."""
_POLL_STEPS = 10
_ARM_K, _TAKEOFF_K, _LAND_K, _DISARM_K = 20, 30, 400, 580


def _command(sysid: int, command: int, *params: float):
    p = list(params) + [0.0] * (7 - len(params))
    return M.MAVLink_command_long_message(sysid, M.MAV_COMP_ID_AUTOPILOT1, command, 0, *p)


def _twin_params(params: ParameterRegistry) -> ParameterRegistry:
    """A registry of its own with the values of `params` (the twin changes nothing of the vehicle's)."""
    twin = ParameterRegistry()
    for name in params.names:
        twin.set(name, params.get(name))
    return twin


def warm_up_vehicle(params: ParameterRegistry, Ts: float = 1e-3, n_steps: int = WARM_UP_STEPS) -> int:
    """Fly a throwaway twin of the vehicle of `params` for `n_steps` steps of `Ts` [s] with an
    in-memory flight log, so that every compiled kernel and first-use path of arming, take-off,
    logging and landing is loaded before the real flight. Returns the steps flown."""
    from autopilot.control.corners import corner_blend
    from autopilot.vehicle.vehicle import Vehicle

    corner_blend(0.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 1.0, 1.0)  # a mission's corners: scipy's BPoly
    twin = Vehicle(_twin_params(params))
    twin.attitude.expect_imu_before()  # as the shell's vehicle on a plant with sensors (QP_ATT_SRC 1)
    raw, twin_key = np.zeros(wire.N_RAW_SENSOR), mac.BusKey(os.urandom(mac.KEY_SIZE))
    feed = ImuFeed(lambda: None, collections.deque(), twin.attitude, twin_key.words)
    feed.routed = twin_key.sign(wire.encode_sensors(1, 0, raw))
    feed.offer(1, 1)  # its compiled check loaded, QP_ATT_SRC 0 too (a parameter may switch the filter on)
    twin.attitude.filter.step_after(np.zeros(wire.N_SENSOR), raw, True)
    twin.rotor_limit = ROTOR_LIMIT
    # the rotor-authority check's kernel: it runs only airborne, which the twin's samples never are
    twin.commander.authority._miss(np.zeros(4), ROTOR_LIMIT)
    # the EKF's tilt gap to the attitude filter (QP_ATT_SRC 1, `Navigation.tell_tilt`): its Euler
    # angles, taken only once the EKF is initialised, which the twin's samples never make it
    _roll_pitch_yaw = twin.navigation.ekf.euler_ned
    # and its tilt fusion while the gyro is judged noisy (`ekf.fuse_tilt`), on the twin's own arrays
    twin.navigation.ekf.fuse_tilt(0.0, 0.0)
    # SERVO_OUTPUT_RAW's motor outputs in the air (`mixing.rotor_speeds` into a plain array)
    st = twin.status
    st.armed, st.flying = True, True
    twin.messages._pwm()
    st.armed, st.flying = False, False
    twin.capabilities = frozenset({"additive", "motor_efficiency", "sensors"})
    logger = FlightLogger(lambda _t: (io.BytesIO(), io.BytesIO()), twin.params, boot_unix_us=0,
                          truth_in_rows=False)
    packer = M.MAVLink(None, twin.sysid, twin.compid)
    sample = np.zeros(wire.N_SENSOR)
    truth = np.zeros((_POLL_STEPS, wire.N_TRUTH))
    answer = np.zeros(wire.N_COMMAND)
    home_alt = twin.params[P.QP_HOME_ALT]
    # Forced (21196): the synthetic samples give the navigation EKF no GNSS fix, so its pre-arm
    # check (no position estimate) would refuse the twin, which is flown on them only for the loads.
    script = {_ARM_K: _command(twin.sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196),
              _TAKEOFF_K: _command(twin.sysid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                                   home_alt + 2.0),
              _LAND_K: _command(twin.sysid, M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan),
              _DISARM_K: _command(twin.sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)}
    rows, rows_key = None, None

    def send(pairs):
        for _link, msg in pairs:
            logger.tap(0, msg, msg.pack(packer), False)

    for k in range(n_steps):
        t = k * Ts
        if k % _POLL_STEPS == 0:  # the boundary, as `VehicleShell._boundary` makes it
            logger.t_s = t
            twin.status.sensors.take(k, raw)
            for when in range(k - _POLL_STEPS + 1, k + 1):
                msg = script.get(when)
                if msg is not None:
                    send((None, reply) for reply in twin.handle(msg, t, t))
            send(twin.poll(t, t))
            twin.take_fault_requests()
            logger.observe(t, twin)
            truth[:, wire.TRUTH_T] = t
            # as `VehicleShell._truth` has them: decoded from a TRUTH message, read-only (a type of
            # its own to numba: writable rows loaded the log's kernels of another signature)
            _run, _k0, rows_in = wire.decode_truth(wire.encode_truth(1, k, truth))
            for row in rows_in[-2:]:
                twin.ground_truth(float(row[wire.TRUTH_T]), row[wire.TRUTH_STATE:wire.TRUTH_WRENCH])
            logger.truth(rows_in)
            rec = logger.recorder
            key = None if rec is None else (rec, logger.setpoints)
            if key is None or rows_key is None or any(a is not b for a, b in zip(key, rows_key)):
                rows_key = key
                rows = None if rec is None else rec.measured_rows(sample, answer, logger.setpoints)
        sample[0] = t
        if twin.attitude.active and k > 0:  # the shell's `ImuFeed.offer`
            feed.routed = twin_key.sign(wire.encode_sensors(1, k - 1, raw))
            feed.offer(k, 1)
        answer[:] = twin.step(sample)
        if rows is not None and logger.recorder is not None and rows(t):
            logger.recorder.write_block()
    logger.close()
    return n_steps
