"""The plant against closed forms: eqs. (1)-(4), Euler steps, faults and noise."""
import math

import numpy as np
import pytest

from quadwire.airframe import TABLE2
from quadwire.faults import ActuatorFault
from quadwire.mixing import mix, wrench_from_rotor_speeds
from quadwire.signals import X_PHI_DOT, X_PSI_DOT, X_THETA_DOT, X_VZ, X_Z
from sitl.plant import DEFAULT_ANGLE_NOISE_VAR, Plant, PlantConfig

HOVER = np.array([TABLE2.hover_thrust, 0.0, 0.0, 0.0])
QUIET = PlantConfig(angle_noise_var=0.0)


def fly(plant, command, n):
    sample = plant.new_sample()
    for _ in range(n):
        plant.measure(sample)
        plant.step(command)
    return sample


def test_hover_rotor_speed_is_table2_value():
    assert TABLE2.hover_rotor_speed == pytest.approx(math.sqrt(0.5 * 9.81 / (4 * 2.92e-6)))
    assert TABLE2.hover_rotor_speed == pytest.approx(648.0, abs=0.5)


def test_hover_rotor_speeds_hold_altitude():
    # Through the saturating rotors: the hover command realises m g exactly.
    plant = Plant(config=PlantConfig(angle_noise_var=0.0, rotor_limits=True, omega_max=1000.0))
    fly(plant, HOVER, 5000)
    np.testing.assert_allclose(plant.omega, TABLE2.hover_rotor_speed, rtol=1e-12)
    assert plant.wrench[0] == pytest.approx(TABLE2.hover_thrust, rel=1e-12)
    assert abs(plant.state[X_Z]) < 1e-9
    assert abs(plant.state[X_VZ]) < 1e-9


def test_free_fall_accelerates_at_g():
    plant = Plant(config=QUIET)
    n = 1000
    fly(plant, np.zeros(4), n)
    t = n * 1e-3
    assert plant.state[X_VZ] == pytest.approx(-TABLE2.g * t, rel=1e-12)
    # Forward Euler: z_n = -g Ts^2 n (n - 1) / 2.
    assert plant.state[X_Z] == pytest.approx(-TABLE2.g * 1e-6 * n * (n - 1) / 2, rel=1e-12)


def test_rates_stay_constant_without_torque():
    # With I_x = I_y and I3 = 0, a pure roll rate and a pure yaw rate do not couple;
    # omega_d is zero at hover, so no gyroscopic torque either.
    x0 = np.zeros(12)
    x0[X_PHI_DOT] = 0.7
    plant = Plant(config=QUIET, initial_state=x0)
    fly(plant, HOVER, 1000)
    assert plant.state[X_PHI_DOT] == 0.7
    assert plant.state[6] == pytest.approx(0.7 * 1.0, rel=1e-12)
    x0 = np.zeros(12)
    x0[X_PSI_DOT] = -2.0
    plant = Plant(config=QUIET, initial_state=x0)
    fly(plant, HOVER, 1000)
    assert plant.state[X_PSI_DOT] == -2.0
    assert plant.state[X_THETA_DOT] == 0.0


def test_torque_gives_angular_acceleration_l_over_I():
    plant = Plant(config=QUIET)
    fly(plant, np.array([TABLE2.hover_thrust, 0.01, 0.0, 0.0]), 1)
    assert plant.state[X_PHI_DOT] == pytest.approx(1e-3 * TABLE2.l / TABLE2.I_x * 0.01, rel=1e-12)


def test_gyroscopic_term_couples_pitch_rate_into_roll():
    # eq. (1): phi_dd = -(J_R/I_x) theta_dot omega_d with omega_d from an unbalanced yaw torque.
    x0 = np.zeros(12)
    x0[X_THETA_DOT] = 1.0
    plant = Plant(config=QUIET, initial_state=x0)
    command = np.array([TABLE2.hover_thrust, 0.0, 0.0, 0.002])
    fly(plant, command, 1)
    _, omega_d = mix(command, TABLE2.b, TABLE2.d)
    assert omega_d > 0
    assert plant.omega_d == pytest.approx(omega_d, rel=1e-12)
    assert plant.state[X_PHI_DOT] == pytest.approx(-1e-3 * TABLE2.J_R / TABLE2.I_x * omega_d, rel=1e-12)


@pytest.mark.parametrize("wrench", [[4.905, 0.0, 0.0, 0.0], [5.5, 0.1, -0.2, 0.003], [3.0, -0.3, 0.25, -0.004]])
def test_mixing_inverts_eq3_inside_limits(wrench):
    omega, _ = mix(np.array(wrench), TABLE2.b, TABLE2.d)
    assert np.all(omega > 0)
    back = np.zeros(4)
    wrench_from_rotor_speeds(omega, TABLE2.b, TABLE2.d, back)
    np.testing.assert_allclose(back, wrench, rtol=1e-12, atol=1e-15)


def test_mixing_saturates():
    omega, _ = mix(np.array([50.0, 0.0, 0.0, 0.0]), TABLE2.b, TABLE2.d, omega_max=1000.0)
    np.testing.assert_array_equal(omega, 1000.0)
    omega, omega_d = mix(np.array([1.0, 0.0, 0.0, -0.05]), TABLE2.b, TABLE2.d)
    assert omega[0] == 0.0 and omega[2] == 0.0 and omega[1] > 0
    assert omega_d == pytest.approx(-2 * omega[1])


def test_fault_switches_on_at_its_time():
    fault = ActuatorFault(t_on=0.5, d_thrust=-1.0)
    plant = Plant(config=QUIET, fault=fault)
    fly(plant, HOVER, 500)
    assert plant.state[X_VZ] == 0.0
    fly(plant, HOVER, 1)
    assert plant.wrench[0] == pytest.approx(TABLE2.hover_thrust - 1.0)
    assert plant.state[X_VZ] == pytest.approx(-1e-3 * 1.0 / TABLE2.m, rel=1e-12)


def test_omega_d_source_command_ignores_fault():
    fault = ActuatorFault(t_on=0.0, d_tau_psi=-0.002)
    acting = Plant(config=QUIET, fault=fault)
    command = Plant(config=PlantConfig(angle_noise_var=0.0, omega_d_source="command"), fault=fault)
    fly(acting, HOVER, 1)
    fly(command, HOVER, 1)
    assert command.omega_d == 0.0
    assert acting.omega_d < -10.0


def test_noise_variance_and_reproducibility():
    a, b = Plant(seed=7), Plant(seed=7)
    n = 20000
    sa, sb = a.new_sample(), b.new_sample()
    angles = np.empty((n, 3))
    for k in range(n):
        a.measure(sa)
        b.measure(sb)
        assert np.array_equal(sa, sb)
        angles[k] = sa[1:4]
    var = angles.var(axis=0)
    # Sample variance of 20,000 draws: relative standard error sqrt(2/n) = 1 %.
    np.testing.assert_allclose(var, DEFAULT_ANGLE_NOISE_VAR, rtol=0.05)
    c = Plant(seed=8)
    sc = c.new_sample()
    c.measure(sc)
    assert not np.array_equal(sc[1:4], angles[0])


def test_noise_stream_does_not_depend_on_block_size():
    a, b = Plant(seed=3), Plant(seed=3)
    b.NOISE_BLOCK = 7
    sa, sb = a.new_sample(), b.new_sample()
    for _ in range(100):
        a.measure(sa)
        b.measure(sb)
        assert np.array_equal(sa, sb)


def test_bad_config_is_refused():
    with pytest.raises(ValueError):
        PlantConfig(omega_d_source="rotors")
    with pytest.raises(ValueError):
        PlantConfig(Ts=0.0)


def test_noise_rows_taken_a_block_at_a_time_are_the_same_stream():
    # The lockstep shell takes the rest of a noise block at once and gives back what it did
    # not use: the measurements see the rows `measure` would have drawn, in order.
    a, b = Plant(seed=11), Plant(seed=11)
    s = np.zeros(10)
    drawn = []
    for _ in range(Plant.NOISE_BLOCK + 5):
        noise, row = a.take_noise()
        drawn.append(noise[row].copy())
    got = []
    noise, row, left = b.take_noise_rows()
    assert (row, left) == (0, Plant.NOISE_BLOCK)
    for _ in range(Plant.NOISE_BLOCK + 3):
        if not left:
            noise, row, left = b.take_noise_rows()
        got.append(noise[row].copy())
        row, left = row + 1, left - 1
    b.give_back_noise(left)
    for _ in range(2):
        noise, row = b.take_noise()
        got.append(noise[row].copy())
    assert np.array_equal(np.array(drawn), np.array(got))
    with pytest.raises(ValueError):
        b.give_back_noise(10_000)
    b.measure(s)  # and measure carries on after it


@pytest.mark.parametrize("ground", [False, True])
def test_the_plant_cycle_is_measure_step_ground_in_that_order(ground):
    # sitl.cycle.plant_cycle (both plant shells) against Plant.measure / step / ground_contact
    # (the in-process runners): the same bits, step after step, noise and a fault included.
    from quadwire.log_row import ROW_COMMAND, ROW_SAMPLE, ROW_STATE, ROW_WRENCH
    from sitl.cycle import FlightRecorder, plant_cycle
    from sitl.ground import ground_contact

    fault = ActuatorFault(0.005, -2.0, 0.01, 0.0, 0.0)
    config = PlantConfig(rotor_limits=True, omega_max=1000.0, position_noise_var=1e-4)
    a = Plant(config=config, fault=fault, seed=3)
    b = Plant(config=config, fault=fault, seed=3)
    rec = FlightRecorder(50, False, b.state)
    sample_a, sample_b = a.new_sample(), b.new_sample()
    b.measure(sample_b)
    noise, row, left = b.take_noise_rows()
    for k in range(40):
        command = np.array([TABLE2.hover_thrust * (0.5 + 0.05 * k), 0.01, -0.02, 0.0])
        a.measure(sample_a)
        assert sample_a.tobytes() == sample_b.tobytes(), k
        a.step(command)
        if ground:
            ground_contact(a.state)
        recorded = sample_b.copy()
        status = plant_cycle(b.memory, ground, rec.rows, sample_b, command, k, k, noise, row + k)
        assert status == 0
        assert a.state.tobytes() == b.state.tobytes(), k
        assert rec.rows[k + 1, ROW_STATE:ROW_STATE + 12].tobytes() == a.state.tobytes()
        assert rec.rows[k, ROW_WRENCH:ROW_WRENCH + 4].tobytes() == a.wrench.tobytes()
        assert rec.rows[k, ROW_SAMPLE:ROW_COMMAND].tobytes() == recorded.tobytes()
    assert left > 40


def test_the_fault_schedule_sets_efficiencies_when_due_and_reports():
    from quadwire.wire import FaultCommand
    from sitl.cycle import FaultSchedule

    plant = Plant(config=PlantConfig(rotor_limits=True, omega_max=1000.0))
    faults = FaultSchedule(plant)
    plant.k = 100
    line = faults.apply(FaultCommand(t_on=0.2, efficiency=(0.5, 1.0, 1.0, 1.0), additive=False))
    assert "efficiency" in line and "t = 0.200 s" in line and plant.fault.t_on == math.inf
    assert faults.pending and plant.efficiency.tolist() == [1.0] * 4
    plant.k = 199
    faults.due()
    assert plant.efficiency.tolist() == [1.0] * 4
    plant.k = 200
    faults.due()
    assert plant.efficiency.tolist() == [0.5, 1.0, 1.0, 1.0] and not faults.pending
    line = faults.apply(FaultCommand(t_on=0.1, d_thrust=-1.0, efficiency=(0.9, 0.9, 0.9, 0.9)))
    assert "arrived late" in line and plant.fault.t_on == 0.1 and plant.efficiency.tolist() == [0.9] * 4
    faults.apply(FaultCommand(d_thrust=-3.0, immediate=True))
    assert plant.fault.t_on == pytest.approx(0.2) and plant.fault.d_thrust == -3.0
