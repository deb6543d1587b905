"""QP_ATT_SRC (autopilot/vehicle/attitude.py): the angles the inner loop flies on. 0 (default)
leaves the samples as measured and the fused loop runs; 1 writes the complementary filter's
angles into every sample (one-process hosts, where the plant's gyro of each step is attached),
measured in a 10 m hold (seed 0): filtered minus true 0.008-0.015 deg std against the plant's
0.34 deg of white noise, and a static offset of the gyro's bias times QP_ATT_TAU (-0.058 and
+0.062 deg in roll and pitch: seed 0's turn-on bias of the simulated gyro); a vehicle without a
1 kHz IMU (the split shells) refuses to arm with QP_ATT_SRC 1."""
from __future__ import annotations

import math

import numpy as np

from autopilot import parameters as P
from autopilot.parameters import ParameterRegistry
from autopilot.vehicle.vehicle import Vehicle
from gcs_tools.fault_delay import hovering


def angle_errors_deg(sim, st, seconds=3.0):
    err = []
    for _ in range(int(seconds / 0.01)):
        st.run(0.01)
        err.append(sim.sample[1:4] - sim.plant.state[6:9])     # the last sample, as the cascade saw it
    return np.degrees(np.array(err))


def test_the_filter_flies_on_a_tenth_of_the_noise_and_steps_one_step_at_a_time():
    st, sim = hovering({P.QP_ATT_SRC: 1})
    assert sim.vehicle.attitude.active
    err = angle_errors_deg(sim, st)
    print("filtered - true [deg]: mean", err.mean(0), "std", err.std(0))
    assert np.all(err.std(0) < 0.02)
    bias = np.degrees(sim.sensors.gyro_bias[:2]) * (0.5 - 1e-3)     # roll, pitch: body x, y near hover
    assert np.allclose(err.mean(0)[:2], bias, rtol=0.1, atol=0.005)
    assert sim.fallback == "the attitude filter is on (QP_ATT_SRC 1)"


def test_by_default_the_measured_angles_are_flown_in_the_fused_loop():
    st, sim = hovering()
    assert not sim.vehicle.attitude.active
    err = angle_errors_deg(sim, st, 1.0)
    assert 0.25 < err.std() < 0.45                               # the paper's 0.34 deg
    assert sim.fallback == ""


def test_without_a_1khz_imu_the_vehicle_refuses_to_arm_on_the_filter():
    vehicle = Vehicle(ParameterRegistry(overrides={P.QP_ATT_SRC: 1}))
    assert vehicle.attitude.imu is None and not vehicle.attitude.active
    assert "QP_ATT_SRC 1: no 1 kHz gyro" in vehicle.commander.prearm_failures(0.0)
    vehicle.params.set(P.QP_ATT_SRC, 0)
    assert "QP_ATT_SRC 1: no 1 kHz gyro" not in vehicle.commander.prearm_failures(0.0)


def test_a_new_time_constant_acts_at_once():
    vehicle = Vehicle(ParameterRegistry())
    assert vehicle.attitude.filter.memory[7] == 1e-3 / 0.5
    vehicle.params.set(P.QP_ATT_TAU, 0.25)
    assert math.isclose(vehicle.attitude.filter.memory[7], 1e-3 / 0.25, rel_tol=1e-6)
