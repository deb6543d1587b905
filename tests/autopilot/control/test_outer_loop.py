"""Outer loops (10)-(12) against hand calculations, and the flight controller's timing."""
import math

import numpy as np
import pytest

from autopilot.control.flight_controller import FlightController
from autopilot.control.inner_loop import InnerLoop, LinearInnerLoop
from autopilot.control.outer_loop import PAPER_GAINS, OuterGains, PositionPI, setpoints_from_virtual, velocity_p
from quadwire import wire
from quadwire.airframe import TABLE2


def test_position_pi_trapezoid_accumulates():
    pi = PositionPI(k_p2=2.0, k_i2=3.0, T_o=0.01)
    # Constant error 1: I_0 = 0.005 (e_-1 = 0), then +0.01 per step.
    v = pi.update((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert v[0] == pytest.approx(2.0 + 3.0 * 0.005)
    for k in range(1, 100):
        v = pi.update((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert pi.integral[0] == pytest.approx(0.005 + 0.01 * 99)
    assert v[0] == pytest.approx(2.0 + 3.0 * (0.005 + 0.99))
    assert v[1] == 0.0 and v[2] == 0.0


def test_position_pi_integral_of_ramp_is_exact():
    # The trapezoid rule integrates a linear error exactly: e = t -> I = t^2 / 2.
    pi = PositionPI(k_p2=0.0, k_i2=1.0, T_o=0.01)
    for k in range(201):
        v = pi.update((0.01 * k, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert v[0] == pytest.approx(2.0 ** 2 / 2, rel=1e-12)


def test_velocity_p_and_setpoint_conversion():
    u = velocity_p(4.0, (1.0, -0.5, 0.25), (0.5, 0.0, 0.0))
    assert u == pytest.approx((2.0, -2.0, 1.0))
    thrust, phi_d, theta_d, psi_d = setpoints_from_virtual(*u, TABLE2.m, TABLE2.g)
    assert thrust == pytest.approx(TABLE2.m * (1.0 + TABLE2.g))
    # eq. (10): phi_d = -u2 / (u3 + g), theta_d = u1 / (u3 + g)
    assert phi_d == pytest.approx(2.0 / (1.0 + TABLE2.g))
    assert theta_d == pytest.approx(2.0 / (1.0 + TABLE2.g))
    assert psi_d == 0.0


def test_setpoint_conversion_guards_free_fall_command():
    thrust, phi_d, _, _ = setpoints_from_virtual(0.0, 1.0, -2 * TABLE2.g, TABLE2.m, TABLE2.g)
    assert thrust > 0 and math.isfinite(phi_d)


def test_gains_refuse_nan():
    with pytest.raises(ValueError):
        OuterGains(float("nan"), 1.0, 1.0)
    assert PAPER_GAINS["lmi_surveillance"].as_tuple() == (18.7167, 10.9001, 4.1586)


class _RecordingInner(InnerLoop):
    """Zero-torque inner loop that records what the cascade hands it."""

    def __init__(self):
        self.calls = []

    def reset(self):
        self.calls.clear()

    def step(self, sample, angle_sp, thrust, torque_out):
        self.calls.append((sample[0], tuple(angle_sp), thrust))
        torque_out[:] = 0.0

    def linearization(self):
        z = np.zeros((1, 1))
        return LinearInnerLoop(z, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((3, 1)), np.zeros((3, 3)),
                               np.zeros((3, 3)))

    @property
    def estimate(self):
        return np.zeros(9)

    @property
    def K(self):
        return np.zeros((3, 6))


def test_outer_loop_runs_every_tenth_step_and_holds():
    inner = _RecordingInner()
    fc = FlightController(inner, OuterGains(1.0, 1.0, 0.0))
    fc.hold((0.0, 1.0, 0.0))
    sample = np.zeros(10)
    thrusts = []
    for k in range(25):
        sample[0] = k * 1e-3
        sample[5] = 0.001 * k  # y moves: the outer output changes only at k = 0, 10, 20
        thrusts.append(fc.step(sample).copy())
        assert fc.command[1:4].tolist() == [0.0, 0.0, 0.0]
    phis = [c[1][0] for c in inner.calls]
    assert len(set(phis[0:10])) == 1 and len(set(phis[10:20])) == 1
    assert phis[0] != phis[10] != phis[20]
    # At k = 0: e_y = 1, v_d = 1, u2 = 1, phi_d = -1 / g.
    assert phis[0] == pytest.approx(-1.0 / TABLE2.g)
    assert fc.setpoints[4] == 1.0


def test_step_allocates_nothing_visible():
    inner = _RecordingInner()
    fc = FlightController(inner, OuterGains(1.0, 1.0, 0.0))
    sample = np.zeros(10)
    assert fc.step(sample) is fc.step(sample)


class _Line:
    """x = t on [0, 1] s (a stand-in planner with the `sample_grid` interface)."""

    t_end = 1.0

    def sample_grid(self, times):
        P = np.stack([np.clip(times, 0.0, 1.0), np.zeros_like(times), np.full_like(times, 2.0)], axis=1)
        return P, np.zeros_like(P), np.zeros_like(P)


def test_compiled_outer_step_is_the_equations_to_the_bit():
    # The flight controller's compiled outer step against (12), (11), (10) composed by hand
    # from the Python-callable functions, along a trajectory and past its end.
    gains = OuterGains(3.0, 2.0, 0.5)
    fc = FlightController(_RecordingInner(), gains, trajectory=_Line(), min_thrust=0.2)
    pi = PositionPI(gains.k_p2, gains.k_i2, 0.01)
    rng = np.random.default_rng(1)
    sample = np.zeros(10)
    for j in range(130):  # 1.3 s: the last 30 outer steps hold the end of the line
        sample[0] = 0.01 * j
        sample[4:10] = rng.normal(size=6)
        fc.step(sample)
        for _ in range(9):
            fc.step(sample)
        p_d = (min(0.01 * j, 1.0), 0.0, 2.0)
        v_d = pi.update(p_d, sample[4:7])
        u = velocity_p(gains.k_p1, v_d, sample[7:10])
        thrust, phi_d, theta_d, psi_d = setpoints_from_virtual(*u, TABLE2.m, TABLE2.g, 0.2 / TABLE2.m)
        assert fc.command[0] == thrust
        assert fc.setpoints.tolist() == [phi_d, theta_d, psi_d, *p_d, *v_d]
    fc.hold((1.0, -1.0, 3.0))
    fc.step(sample)
    assert fc.setpoints[3:6].tolist() == [1.0, -1.0, 3.0]


def test_bound_command_buffer_gets_the_same_commands():
    # The controller shell has the controller write into its outgoing message.
    a = FlightController(_RecordingInner(), OuterGains(3.0, 2.0, 0.5), trajectory=_Line())
    b = FlightController(_RecordingInner(), OuterGains(3.0, 2.0, 0.5), trajectory=_Line())
    message = bytearray(wire.COMMAND_SIZE)
    view = np.frombuffer(message, "<f8", 4, wire.OFF_PAYLOAD)
    b.bind_command(view)
    sample = np.zeros(10)
    for k in range(50):
        sample[0], sample[6] = k * 1e-3, -0.01 * k
        assert b.step(sample) is view
        assert a.step(sample).tobytes() == bytes(message[wire.OFF_PAYLOAD:])
    assert view[0] > 0
    with pytest.raises(ValueError):
        b.bind_command(np.zeros(3))


def test_ground_contact_levels_at_the_thrust_floor_and_holds_the_integral_at_zero():
    # PX4's mc_pos_control with ground contact while flying: no corrections (an emptied
    # set-point with a large downward acceleration, resetIntegral), so a few cm of estimate
    # error do not push the vehicle against the ground.
    inner = _RecordingInner()
    fc = FlightController(inner, OuterGains(1.0, 1.0, 0.5), min_thrust=0.2)
    fc.hold((0.3, -0.2, -0.05))   # 5 cm below the ground and off to the side: the estimate's error
    sample = np.zeros(10)
    for k in range(20):
        sample[0] = k * 1e-3
        fc.step(sample)
    assert abs(inner.calls[-1][1][0]) > 0.01 and fc.command[0] < TABLE2.m * TABLE2.g   # it corrects
    assert np.any(fc.cascade_arrays()[2][0]["pi"] != 0.0)                                # and integrates
    fc.ground_contact = True
    for k in range(20, 30):
        sample[0] = k * 1e-3
        fc.step(sample)
    phi_d, theta_d, _ = inner.calls[-1][1]
    assert (phi_d, theta_d, fc.command[0]) == (0.0, 0.0, 0.2)      # level, at the floor
    assert fc.cascade_arrays()[2][0]["pi"].tolist() == [0.0] * 6        # the PI integral held at 0
    fc.ground_contact = False
    for k in range(30, 40):
        sample[0] = k * 1e-3
        fc.step(sample)
    assert abs(inner.calls[-1][1][0]) > 0.01                            # corrections again
    fc.ground_contact = True
    fc.reset()
    assert not fc.ground_contact                                         # a new flight starts in the air
