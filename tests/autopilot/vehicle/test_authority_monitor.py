"""The rotor authority monitor (autopilot/vehicle/authority_monitor.py, issue 22 item 4).

A fault the rotors cannot reject is reported (STATUSTEXT CRITICAL, SYS_STATUS motor outputs);
a manoeuvre the rotors saturate in is not a fault (docs/fault_tilt.md sec. 6): QP_TUNING 3
flying back at the tilt limit in 10 m/s of wind asks the rotors for up to 23 N m more than they
have for up to 0.28 s while its fault estimate stays within 0.64 N m (a quarter of the pitch
reserve). The monitor reports a fault beyond rotor authority only when the command has been
unrealisable for QP_SAT_TTRI and the fault part of it, -d^, takes more than half the reserve.

Table 2's rotors at omega_max = 1000 rad/s and the hover thrust m g realise a pitch torque up to
2.45 N m at full thrust (2.5 N m: 0.024 short; 3.0: 0.274 short; 5.0: 2.08 short, the
mixing giving up thrust for 2.92) and a yaw torque up to ~0.2 N m.
"""
from __future__ import annotations

import numpy as np
import pytest

from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.parameters import ParameterRegistry
from autopilot.vehicle.authority_monitor import AuthorityMonitor, unrealised_wrench
from quadwire.airframe import TABLE2

F_HOVER = TABLE2.m * TABLE2.g


def _fly(fault_estimate, torque=(0.0, 5.0, 0.0), seconds=0.1):
    """The monitor at 10 ms boundaries on one command (F_HOVER, torque) with the fault
    estimate d^ [N m]; (monitor, texts [(t, severity, text)])."""
    mon = AuthorityMonitor(ParameterRegistry(), TABLE2)
    texts = []
    cmd = np.array([F_HOVER, *torque])
    d_hat = np.asarray(fault_estimate, float)
    for k in range(int(round(seconds / 0.01)) + 1):
        t = 10.0 + 0.01 * k
        mon.update(t, cmd, 1000.0, True, lambda s, x, t=t: texts.append((round(t, 3), s, x)), lambda: d_hat)
    return mon, texts


def test_the_reserve_figures():
    assert unrealised_wrench(np.array([F_HOVER, 0, 2.4, 0]), TABLE2, 1000.0)[2] == 0.0
    assert unrealised_wrench(np.array([F_HOVER, 0, 2.5, 0]), TABLE2, 1000.0)[2] == pytest.approx(0.024, abs=1e-3)
    assert unrealised_wrench(np.array([F_HOVER, 0, 3.0, 0]), TABLE2, 1000.0)[2] == pytest.approx(0.274, abs=1e-3)
    assert unrealised_wrench(np.array([F_HOVER, 0, 5.0, 0]), TABLE2, 1000.0)[2] == pytest.approx(2.08, abs=0.01)


def test_a_saturating_command_without_a_fault_is_no_fault_beyond_authority():
    """5 N m of pitch asked for 0.1 s (2.08 N m short: the
    mixing gives up thrust for it, 2.92 N m realised) with no fault estimated: plain
    saturation, counted, no STATUSTEXT, the motor outputs stay healthy."""
    mon, texts = _fly((0.0, 0.0, 0.0))
    assert texts == [] and not mon.saturated and mon.events == 0
    assert mon.saturation_events == 1


@pytest.mark.parametrize("d_theta, reported", [(-1.2, False), (1.2, False), (-1.5, True), (1.5, True)])
def test_a_fault_estimate_taking_more_than_half_the_reserve_is_reported(d_theta, reported):
    """Fault part 2 x 1.2 = 2.4 N m of pitch is within the 2.45 N m reserve; 2 x 1.5 = 3.0 is
    0.27 short: CRITICAL at QP_SAT_TTRI (50 ms) after the first short boundary, once."""
    mon, texts = _fly((0.0, d_theta, 0.0))
    if reported:
        assert texts == [(10.05, M.MAV_SEVERITY_CRITICAL, "Fault beyond rotor authority: pitch short 2.1 Nm")]
        assert mon.saturated and mon.events == 1
    else:
        assert texts == [] and not mon.saturated and mon.saturation_events == 1


def test_a_fault_estimated_late_in_a_saturation_is_reported_when_it_is_estimated():
    """The fault estimate grows while the command is short (the estimators lag a fault): the
    report comes at the first boundary its fault part is beyond, the episode's worst in it."""
    mon = AuthorityMonitor(ParameterRegistry(), TABLE2)
    texts = []
    cmd = np.array([F_HOVER, 0.0, 5.0, 0.0])
    for k in range(20):
        t = 1.0 + 0.01 * k
        d = np.array([0.0, -0.1 * k, 0.0])               # beyond from k = 14 (2 x 1.4 = 2.8 N m asked, 0.17 short)
        cmd[2] = 3.0 + 0.5 * k
        mon.update(t, cmd, 1000.0, True, lambda s, x, t=t: texts.append((round(t, 2), s, x)), lambda d=d: d)
    assert texts == [(1.14, M.MAV_SEVERITY_CRITICAL, "Fault beyond rotor authority: pitch short 7.1 Nm")]   # 10 - 2.92
    # and it ends: the command realisable again
    mon.update(1.2, np.array([F_HOVER, 0.0, 0.5, 0.0]), 1000.0, True, lambda s, x: texts.append((1.2, s, x)),
               lambda: np.zeros(3))
    assert texts[-1] == (1.2, M.MAV_SEVERITY_NOTICE, "Rotor authority regained") and not mon.saturated


def test_a_yaw_fault_beyond_the_small_yaw_reserve_is_reported():
    """The yaw reserve at hover is ~0.2 N m: a 0.3 N m yaw fault estimate (0.6 asked) is beyond."""
    mon, texts = _fly((0.0, 0.0, 0.3), torque=(0.0, 0.0, 1.0))
    assert texts == [(10.05, M.MAV_SEVERITY_CRITICAL, "Fault beyond rotor authority: yaw short 0.8 Nm")]


# --------------------------------------------------------------------------------------------
# flown: the paper's full fault and a pure pitch fault beyond the rotors are reported; QP_TUNING
# 3's wind hover at the tilt limit is not (docs/fault_tilt.md sec. 6)
# --------------------------------------------------------------------------------------------
def _report_time(params, fault, seconds=0.4):
    """(time after the fault's onset of the first 'Fault beyond rotor authority' [s], its
    text, the tilt then [deg]) of a 10 m hold with rotor limits, or (None, None, None)."""
    from gcs_tools.fault_delay import hovering, tilt_deg
    from quadwire.faults import ActuatorFault
    _st, sim = hovering(params, altitude=10.0)
    t0 = sim.t
    sim.plant.set_fault(ActuatorFault(t_on=t0, **fault))
    for _ in range(int(round(seconds / 0.01))):
        sim.run_steps(10)
        for _link, m in sim.poll(sim.t):
            if m.get_type() == "STATUSTEXT" and "rotor authority" in m.text:
                return round(sim.t - t0, 3), m.text, tilt_deg(sim.plant.state)
    return None, None, None


PITCH_4 = dict(d_thrust=0.0, d_tau_phi=0.0, d_tau_theta=-4.0, d_tau_psi=0.0)
"""A pure pitch fault 1.6 times the 2.45 N m pitch reserve at hover."""


@pytest.mark.slow
@pytest.mark.parametrize("tuning, ctrl, fault, by_s", [
    (1, 0, "full", 0.05), (1, 1, "full", 0.07), (3, 0, "full", 0.06), (3, 1, "full", 0.06),
    (1, 0, "pitch4", 0.16), (1, 1, "pitch4", 0.13), (3, 0, "pitch4", 0.08), (3, 1, "pitch4", 0.07)])
def test_a_fault_beyond_the_rotors_is_reported_before_the_roll_over(tuning, ctrl, fault, by_s):
    """Measured (the STATUSTEXT's time after the onset; the tilt then): the paper's full fault at
    0.05-0.07 s (28-52 deg), the same boundary as the command-only monitor; the pure -4 N m pitch
    fault at 0.07-0.08 s on QP_TUNING 3 (10-15 deg, as before) and 0.13 s on QP_TUNING 1's EKF-LQR
    (57 deg, as before), 0.16 s on its LMI loop (51 deg; the command alone said so at 0.08 s:
    its fault estimate lags the fault)."""
    from gcs_tools.fault_delay import PAPER_FULL_FAULT, TUNING_1, TUNING_3
    params = {"QP_CTRL": ctrl, **(dict(TUNING_3) if tuning == 3 else dict(TUNING_1))}
    t, text, tilt = _report_time(params, PAPER_FULL_FAULT if fault == "full" else PITCH_4)
    print(tuning, ctrl, fault, t, text, tilt)
    assert t is not None and t <= by_s + 1e-9, (t, text)
    assert text.startswith("Fault beyond rotor authority: ")
    assert tilt < 60.0


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["lmi", "ekf_lqr"])
def test_tuning_3_in_10_ms_wind_is_no_fault_beyond_rotor_authority(controller):
    """hover_wind_10 (seed 0) with TUNING_3: the rotors saturate flying back at the tilt limit
    (t = 9.7-10 s; before: 'Fault beyond rotor authority: pitch short 1.9 / 0.8 Nm' at 9.75 /
    9.82 s, a STATUSTEXT check failed) with the fault estimate within 0.35 N m: no report, the
    position held within 0.33 m."""
    from pathlib import Path

    from gcs_tools.scenario_tests.runner import RunSpec, run_one, shipped_files
    point = {"controller": controller, "params.QP_TUNING": 3, "params.QP_ATT_SRC": 1, "params.MPC_Z_P": 5}
    r = run_one(RunSpec(str(Path(shipped_files()[0]).parent / "wind" / "hover_wind_10.yaml"),
                        tuple(sorted(point.items()))))
    c = {x["name"]: x for x in r["checks"]}
    assert c["statustext"]["passed"], c["statustext"]["detail"]
    assert c["position_hold"]["value"] < 0.4          # 0.330 / 0.331 m measured
    assert r["passed"], [x["detail"] for x in r["checks"] if not x["passed"]]
