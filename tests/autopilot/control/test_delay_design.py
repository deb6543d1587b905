"""The delay certificate of the vehicle's inner loop (autopilot/control/delay_design.py, docs/delay_design.md).

The shipped file autopilot/control/designs/delay_vehicle.npz holds the gains and the Lyapunov-Krasovskii
matrices; the test rebuilds the loop from the gains and re-checks the conditions in numpy, then
checks the conclusion independently: the delay-line loop is stable at every constant delay
0..h and every vertex.
"""
from __future__ import annotations

import numpy as np
import pytest

from autopilot.control import delay_design as DD
from autopilot.control import lmi_design as L
from autopilot.control.attitude_model import AttitudeModel, rate_vertices
from autopilot.vehicle.controller_assembly import default_inner_loop_factory

MODEL = AttitudeModel.from_params()


@pytest.fixture(scope="module")
def design() -> DD.DelayDesign:
    assert DD.VEHICLE_DELAY_FILE.exists(), "the vehicle's delay design must be committed"
    return DD.vehicle_delay_design()


def test_the_shipped_certificate_holds_from_the_stored_matrices(design):
    rep = DD.verify_delay_certificate(design)
    print(rep)
    assert rep.ok, str(rep)
    assert design.h >= 18 and design.rate_bound >= 2 * np.pi - 1e-12
    assert design.vertices.shape == (8, 3)
    assert rep.lkf_margin > 0 and rep.max_spectral_radius < 1.0
    assert 0.99 < design.decay["rp"] < 1.0 and 0.99 < design.decay["yaw"] < 1.0
    for blk, n in (("rp", 10), ("yaw", 5)):
        mats = design.lkf[blk]
        assert set(mats) == {"P", "S", "R", "S12"} and mats["P"].shape == (n, n)
        assert np.linalg.eigvalsh(mats["P"])[0] == pytest.approx(1.0, rel=1e-9)


def test_the_flown_margin_is_certified_per_constant_delay(design):
    """The per-delay certificate (eq. (C1)) of QP_TUNING 1 up to its flown margin, 25 ms: over the
    2 pi rate box for constant delays 0..22 (the loop is unstable at the 2 pi vertex from 23 on,
    spectral radius 1.0007), over smaller boxes at 23 and 24, at hover only at 25, where the
    hover loop's spectral radius is 0.99986 (the first unstable constant delay is 26)."""
    rep = DD.verify_delay_certificate(design)
    c = rep.constant
    assert c is not None and not c.failed and c.range == (0, 22) and c.margin > 1e-7
    boxes = dict(c.reduced)
    assert sorted(boxes) == [23, 24, 25] and 2 * np.pi > boxes[23] > boxes[24] > boxes[25] == 0.0
    assert list(design.constant.delays) == list(range(DD.VEHICLE_CONSTANT_H + 1))
    K, H = design.gains()
    blocks = DD.line_blocks(K, H, 0, MODEL)
    assert np.abs(np.linalg.eigvals(blocks(23, 2 * np.pi)[0])).max() > 1.0
    assert np.abs(np.linalg.eigvals(blocks(26, 0.0)[0])).max() > 1.0 > design.constant.lam_rp[25]


def test_a_perturbed_certificate_is_refused(design):
    """The check can fail: the same matrices at a faster decay rate than certified, or with
    the fault gain doubled (the loop then loses stability within the delay range)."""
    faster = DD.DelayDesign(design.rp, design.yaw, design.h, design.rate_bound, design.Ts, design.lkf,
                            {k: v - 2e-3 for k, v in design.decay.items()}, design.vertices)
    assert not DD.verify_delay_certificate(faster).ok
    g = design.rp
    hot = DD.AxisGains(g.k_angle, g.k_rate, g.h_angle, g.h_rate, 4.0 * g.h_fault)
    bad = DD.DelayDesign(hot, design.yaw, design.h, design.rate_bound, design.Ts, design.lkf, design.decay,
                         design.vertices)
    rep = DD.verify_delay_certificate(bad)
    assert not rep.ok and rep.max_spectral_radius > 1.0


def test_the_vehicle_flies_the_certified_gains(design):
    """QP_TUNING 1's LMI loop (VEHICLE_SPEC's design) has exactly the certified gains."""
    K, H = design.gains()
    inner = default_inner_loop_factory("lmi", True, 1)
    assert np.array_equal(inner.K, K) and np.array_equal(inner.H_e, H)
    v = L.vehicle_design()
    assert np.array_equal(v.K, K) and np.array_equal(v.H_e, H)


def test_without_delay_the_delay_line_loop_is_the_papers_loop(design):
    """At delay 0 the loop w = [x; z^; line] has the eigenvalues of cal_A (method.md sec. 4: the
    same loop in the coordinates [x; e_x; e_d], d = 0) plus the line's zeros; with the delay tau the plant acts
    on the command held tau steps (closed form: the line is a shift)."""
    K, H = design.gains()
    v = (0.0, 0.0, 2 * np.pi)
    M = DD.delayed_loop_matrix(K, H, v, 0, 4, MODEL)
    ev = np.sort_complex(np.linalg.eigvals(M))
    ref = np.sort_complex(np.concatenate([np.linalg.eigvals(L.closed_loop_matrix(K, H, v)),
                                          np.zeros(12)]))
    assert np.allclose(ev, ref, atol=1e-6)
    A0, A1 = DD.delay_split(K, H, v, MODEL)
    assert np.allclose(DD.delayed_loop_matrix(K, H, v, 0, 0, MODEL), A0 + A1)
    # a unit command in the line reaches the plant's rates tau steps later
    tau = 3
    M = DD.delayed_loop_matrix(K, H, v, tau, 5, MODEL)
    w = np.zeros(M.shape[0])
    w[15 + 3 * (tau - 1) + 1] = 1.0                # u_{k-tau} of pitch
    assert (M @ w)[3] == pytest.approx(MODEL.B[3, 1])


def test_the_loop_splits_into_roll_pitch_and_yaw(design):
    K, H = design.gains()
    pairs, leak = DD.block_pairs(K, H, rate_vertices(design.rate_bound), MODEL)
    assert leak == 0.0 and len(pairs["rp"]) == 2 and len(pairs["yaw"]) == 1


@pytest.mark.parametrize("kind", ["rp", "yaw"])
def test_the_certified_range_is_inside_the_linear_margin(design, kind):
    """The functional is sufficient, not necessary: the first unstable constant delay (hover,
    one axis) lies beyond h."""
    g = design.rp if kind == "rp" else design.yaw
    from quadwire.airframe import TABLE2
    b = 1e-3 * TABLE2.l / (TABLE2.I_y if kind == "rp" else TABLE2.I_z)
    fig = DD.axis_figures(g.as_array(), b, -10.0)
    assert fig["margin_steps"] >= design.h


# --------------------------------------------------------------------------------------------
# item 4: a fault beyond the rotors is reported (autopilot/vehicle/authority_monitor.py)
# --------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_fault_beyond_the_rotors_is_reported_and_one_within_them_is_not():
    """Rotor limits on (the default vehicle): the paper's full fault asks more than three times
    the rotors' pitch torque; the vehicle says so (STATUSTEXT CRITICAL, SYS_STATUS motor
    outputs unhealthy) within QP_SAT_TTRI (50 ms), before the vehicle tumbles (51 deg after 70 ms)
    and the failure detector cuts the motors (0.4 s). A fault-free hold and a small fault say nothing."""
    from pymavlink.dialects.v20 import common as M

    from gcs_tools.fault_delay import PAPER_FULL_FAULT, hovering
    from quadwire.faults import ActuatorFault
    for fault, expect in ((None, False), (dict(d_thrust=-0.3, d_tau_phi=0.0, d_tau_theta=-0.1, d_tau_psi=0.0), False),
                          (PAPER_FULL_FAULT, True)):
        st, sim = hovering({"QP_CTRL": 0}, altitude=10.0)
        mon = sim.vehicle.commander.authority
        assert not mon.saturated and mon.events == 0
        if fault is not None:
            sim.plant.set_fault(ActuatorFault(t_on=sim.t, **fault))
        texts, health = [], []
        for _ in range(100):
            sim.run_steps(10)
            out = sim.poll(sim.t)
            texts += [m.text for _link, m in out if m.get_type() == "STATUSTEXT"]
            health.append(sim.vehicle.messages.sys_status().onboard_control_sensors_health)
            if mon.saturated:
                break
        reported = [t for t in texts if "rotor authority" in t]
        print(fault, reported)
        assert bool(reported) is expect and mon.saturated is expect
        if expect:
            assert reported[0].startswith("Fault beyond rotor authority: pitch short")
            assert not health[-1] & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        else:
            assert all(h & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS for h in health)
