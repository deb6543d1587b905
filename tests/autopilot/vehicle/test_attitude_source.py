"""QP_ATT_SRC (autopilot/vehicle/attitude.py): the angles the inner loop flies on. 0 (default)
leaves the samples as measured; 1 writes the complementary filter's angles into every sample
(one-process hosts, where the plant's gyro of each step is attached); both in the fused loop,
measured in a 10 m hold (seed 0): filtered minus true 0.008-0.015 deg std against the plant's
0.34 deg of white noise, and a static offset of the gyro's bias times QP_ATT_TAU (-0.058 and
+0.062 deg in roll and pitch: seed 0's turn-on bias of the simulated gyro); a vehicle given the
raw sensors of the step before each sample (the split shells' order) flies the one-process
trajectory to the bit, holds a gyro that did not come (counted, said once) and restarts after
HOLD_STEPS, and its EKF-LQR switches gains at a failed gyro at the same step; a vehicle
without a 1 kHz IMU arms on QP_ATT_SRC 1, flies the measured angles and says so when it arms
(as QP_NAV_SRC 1 flies the exact state there; it refused to arm before)."""
from __future__ import annotations

import math

import numpy as np

from autopilot import parameters as P
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.parameters import ParameterRegistry
from autopilot.vehicle.attitude import NO_GYRO
from autopilot.vehicle.controller_assembly import LMI_MEASURED_GAINS
from autopilot.vehicle.vehicle import Vehicle
from gcs_tools.fault_delay import TUNING_3, hovering
from gcs_tools.standalone import make_simulation


def angle_errors_deg(sim, st, seconds=3.0):
    err = []
    for _ in range(int(seconds / 0.01)):
        st.run(0.01)
        err.append(sim.sample[1:4] - sim.plant.state[6:9])     # the last sample, as the cascade saw it
    return np.degrees(np.array(err))


def test_the_filter_flies_on_a_tenth_of_the_noise_in_the_fused_loop():
    st, sim = hovering({P.QP_ATT_SRC: 1})
    assert sim.vehicle.attitude.active
    err = angle_errors_deg(sim, st)
    print("filtered - true [deg]: mean", err.mean(0), "std", err.std(0))
    assert np.all(err.std(0) < 0.02)
    bias = np.degrees(sim.sensors.gyro_bias[:2]) * (0.5 - 1e-3)     # roll, pitch: body x, y near hover
    assert np.allclose(err.mean(0)[:2], bias, rtol=0.1, atol=0.005)
    assert sim.fallback == ""                                   # the filter steps in `gcs_tools.vehicle_loop`


def test_qp_att_src_0_flies_the_measured_angles_in_the_fused_loop():
    st, sim = hovering({P.QP_ATT_SRC: 0})
    assert not sim.vehicle.attitude.active
    err = angle_errors_deg(sim, st, 1.0)
    assert 0.25 < err.std() < 0.45                               # the paper's 0.34 deg
    assert sim.fallback == ""


def test_without_a_1khz_imu_the_vehicle_flies_the_measured_angles_and_says_so():
    """QP_ATT_SRC 1 on a plant without sensors arms on the measured angles (as QP_NAV_SRC 1
    flies the exact position there) and says so once armed."""
    vehicle = Vehicle(ParameterRegistry(overrides=TUNING_3))
    assert vehicle.attitude.imu is None and not vehicle.attitude.active
    assert not any("QP_ATT_SRC" in r for r in vehicle.commander.prearm_failures(0.0))
    assert vehicle.commander.arm(0.0, True)[0] == M.MAV_RESULT_ACCEPTED
    texts = [m.text for _link, m in vehicle.status.outbox if m.get_type() == "STATUSTEXT"]
    assert texts[-3:] == ["Armed", NO_GYRO, LMI_MEASURED_GAINS]   # QP_TUNING 1's LMI on the measured angles
    said = []
    vehicle.attitude.tell = said.append
    vehicle.params.set(P.QP_ATT_SRC, 0)
    vehicle.attitude.on_arm()
    assert said == []                                          # QP_ATT_SRC 0 asks for no filter


def test_without_a_1khz_imu_the_ekf_lqr_flies_the_measured_angles_gains_from_arming():
    """TUNING_3's EKF-LQR on a plant without sensors: QP_ATT_SRC 1 flies the measured angles from
    arming, so the EKF-LQR flies QP_TUNING 1's gains from there (`Vehicle._on_armed`,
    MEASURED_GAINS after NO_GYRO) and holds the 10 m hover (seed 0: within 0.01 m, 0.22 deg of
    tilt over 10 s); on QP_TUNING 3's own gains it climbed away from the take-off (180 m when
    `hovering` gave up, 403 m 10 s later). The LMI loop flies QP_TUNING 1's LMI there as well."""
    from autopilot.control.ekf_lqr import EkfLqr
    from autopilot.control.inner_loop import ObserverStateFeedback
    from autopilot.vehicle.controller_assembly import MEASURED_GAINS
    st, sim = hovering({**TUNING_3, P.QP_CTRL: 1}, plant={"sensors": False})
    assert sim.sensors is None and not sim.vehicle.attitude.active
    ca = sim.vehicle.controller
    assert ca.measured_angles and type(ca.fc.inner) is EkfLqr        # QP_TUNING 1's, no delay line
    peak = 0.0
    for _ in range(1000):
        st.run(0.01)
        peak = max(peak, math.degrees(math.acos(math.cos(sim.plant.state[6]) * math.cos(sim.plant.state[7]))))
    assert abs(sim.plant.state[2] - 10.0) < 0.1 and peak < 1.0, (sim.plant.state[2], peak)
    vehicle = Vehicle(ParameterRegistry(overrides={**TUNING_3, P.QP_CTRL: 1}))
    assert vehicle.commander.arm(0.0, True)[0] == M.MAV_RESULT_ACCEPTED
    texts = [m.text for _link, m in vehicle.status.outbox if m.get_type() == "STATUSTEXT"]
    assert texts[-3:] == ["Armed", NO_GYRO, MEASURED_GAINS]
    lmi = Vehicle(ParameterRegistry(overrides=TUNING_3))       # the LMI loop: QP_TUNING 1's too (issue 22)
    assert lmi.commander.arm(0.0, True)[0] == M.MAV_RESULT_ACCEPTED and lmi.controller.measured_angles
    assert type(lmi.controller.fc.inner) is ObserverStateFeedback


def test_offered_the_gyro_of_the_step_before_the_vehicle_arms_on_the_filter():
    """The split shell on a plant with sensors (`VehicleShell._plant_offer`: expect_imu_before)
    flies QP_ATT_SRC 1 on the filter and says nothing; on a plant without them (``sitl up
    --no-sensors``) it flies the measured angles and says so."""
    vehicle = Vehicle(ParameterRegistry(overrides={P.QP_ATT_SRC: 1}))
    said = []
    vehicle.attitude.tell = said.append
    vehicle.attitude.expect_imu_before(True)
    assert vehicle.attitude.active and vehicle.attitude.imu is None
    vehicle.attitude.on_arm()
    assert said == []
    vehicle.attitude.expect_imu_before(False)
    assert not vehicle.attitude.active
    assert not any("QP_ATT_SRC" in r for r in vehicle.commander.prearm_failures(0.0))
    vehicle.attitude.on_arm()
    assert said == [NO_GYRO]


def test_a_new_time_constant_acts_at_once():
    vehicle = Vehicle(ParameterRegistry())
    assert vehicle.attitude.filter.memory[0]["gain"] == 1e-3 / 0.5
    vehicle.params.set(P.QP_ATT_TAU, 0.25)
    assert math.isclose(vehicle.attitude.filter.memory[0]["gain"], 1e-3 / 0.25, rel_tol=1e-6)


# --- the split shells' order: the raw sensors of step k - 1 offered before step k is answered ---------

def _cmd(c, *p):
    return M.MAVLink_command_long_message(1, 1, c, 0, *(list(p) + [0.0] * (7 - len(p))))


SCRIPT = {100: lambda v: v.handle(_cmd(M.MAV_CMD_DO_SET_MODE, 1, 4, 2), 0.1, 0.0)[0].result,  # AUTO.TAKEOFF
          300: lambda v: v.handle(_cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.3, 0.0)[0].result,
          900: lambda v: v.params.set(P.QP_ATT_TAU, 0.3) and 0,
          1400: lambda v: v.params.set(P.QP_ATT_SRC, 0) and 0,
          1500: lambda v: v.params.set(P.QP_ATT_SRC, 1) and 0}
"""Boundary step -> what happens there: take-off, a new time constant, the filter off and on."""


def fly_tuning3(split: bool, n_steps: int = 2500, missing=(), params=None, script=None):
    """QP_TUNING 3 on the filter (`TUNING_3`, seed 0) taking off at step 300 in one process; with
    `split`, the vehicle is given the raw sensors as the split shell gives them (`offer` of
    step k - 1's before step k; none at the steps of `missing`). The states of every step, the
    vehicle and the STATUSTEXTs it sent. `params`: further parameter values; `script`: the
    boundaries' actions (default SCRIPT)."""
    sim = make_simulation(ParameterRegistry(overrides={**TUNING_3, **(params or {})}), seed=0)
    script = SCRIPT if script is None else script
    vehicle, attitude = sim.vehicle, sim.vehicle.attitude
    if split:
        attitude.imu = None
        attitude.expect_imu_before()
        before = np.zeros(len(sim.sensors.raw))
        answer = sim.answer

        def offered(sample):
            if sim.plant.k not in missing:
                attitude.before[:] = before
            attitude.offer(sim.plant.k not in missing)
            command = answer(sample)
            before[:] = sim.sensors.raw   # step k's raw sensors: published after SAMPLE(k)
            return command
        sim.runner.answer = offered
    assert attitude.active and not attitude.prearm_failures()
    states, texts = np.empty((n_steps, 12)), []

    def record(k, _command):
        states[sim.plant.k] = sim.plant.state
        return 0
    while sim.plant.k < n_steps:
        sim.runner.run_steps(10, record)
        what = script.get(sim.plant.k)
        if what is not None:
            assert what(vehicle if what is not _inject_gyro else sim) in (None, 0)
        texts += [m.text for _link, m in sim.poll(0.0) if m.get_type() == "STATUSTEXT"]
    return states, vehicle, texts


def test_the_split_order_flies_the_one_process_trajectory_to_the_bit():
    one, _, _ = fly_tuning3(False)
    split, vehicle, texts = fly_tuning3(True)
    assert one[-1, 2] > 0.5                                      # in the air, on the filter again
    assert one.tobytes() == split.tobytes()
    assert vehicle.attitude.gyro_held == 0 and vehicle.attitude.gyro_restarts == 0
    assert "Armed" in texts and not any("gyro" in t for t in texts)


def test_a_missing_gyro_is_held_counted_said_once_and_restarts_after_ten_steps():
    one, _, _ = fly_tuning3(False, 1800)
    states, vehicle, texts = fly_tuning3(True, 1800, missing={1000, 1001, 1002} | set(range(1600, 1615)))
    first = int(np.flatnonzero(np.any(one != states, axis=1))[0])
    # Step 1000 filtered on the gyro of 998 (its angles differ by 6.5e-5 rad); the inner loop's
    # command answers a sample from the next step on (its observer predicts from y_{k-1}), so
    # the command of 1001 differs and the states from 1002.
    assert first == 1002
    att = vehicle.attitude
    assert att.gyro_held == 3 + 15 and att.gyro_restarts == 1    # the 11th step in a row restarts
    assert [t for t in texts if "gyro" in t] == ["Attitude filter: gyro late at t=1.000 s, held"]
    assert np.degrees(np.abs(states[-1, 6:8] - one[-1, 6:8])).max() < 1.0   # still flying the same hover


def _inject_gyro(sim):
    """At a boundary: the gyro STUCK (then OK, the second time), as MAV_CMD_INJECT_FAILURE."""
    ftype = M.FAILURE_TYPE_OK if sim.applied_faults else M.FAILURE_TYPE_STUCK
    replies = sim.handle(_cmd(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GYRO, ftype, 0), 0.0)
    return next(m for m in replies if m.get_type() == "COMMAND_ACK").result


def test_the_ekf_lqr_switches_its_gains_at_the_same_step_in_both_orders():
    """TUNING_3's EKF-LQR taking off, its gyro STUCK at step 3000 and OK again at 4000: declared
    failed at a boundary (`gyro_health`), it flies QP_TUNING 1's gains from there and QP_TUNING
    3's again GYRO_PROBATION_S after the gyro is healthy (`ControllerAssembly.fly_measured_angles`,
    from `Vehicle.poll`); the one-process order and the split shells' fly it to the bit."""
    from autopilot.vehicle.attitude import GYRO_NOISY
    from autopilot.vehicle.controller_assembly import FILTERED_GAINS, MEASURED_GAINS
    script = {100: SCRIPT[100], 300: SCRIPT[300], 3000: _inject_gyro, 4000: _inject_gyro}
    params = {P.QP_CTRL: 1, P.SYS_FAILURE_EN: 1}
    one, _, texts_one = fly_tuning3(False, 6000, params=params, script=script)
    split, vehicle, texts = fly_tuning3(True, 6000, params=params, script=script)
    said = [t for t in texts if t in (MEASURED_GAINS, FILTERED_GAINS, GYRO_NOISY)]
    # (Until the navigation output spread a GNSS fix's correction, session 19, the vehicle back on
    # QP_TUNING 3's gains still shook from the stuck gyro and the EKF judged its gyro noisy: the
    # measured angles and QP_TUNING 1's gains once more. Now it stays on QP_TUNING 3's.)
    assert said == [MEASURED_GAINS, FILTERED_GAINS] and texts == texts_one, texts
    assert one.tobytes() == split.tobytes()
    print(f"z at the end {one[-1, 2]:.3f} m")
    assert abs(one[-1, 2] - 2.5) < 0.1 and not vehicle.controller.measured_angles and vehicle.armed
