"""The cascade's delay margin (`autopilot.control.cascade.delay_margin`) for the shipped gains, checked
against flights with the command delayed in the one-process SITL, and an injected autopilot stall.

Figures (hover, both inner loops with the pre-filter), by tuning:

- TUNING_1 (QP_TUNING 1 on the measured angles, `gcs_tools.fault_delay.TUNING_1`:
  `autopilot.control.lmi_design.VEHICLE_SPEC`, `autopilot.control.ekf_lqr.VEHICLE_Q_D`, the paper's
  EKF-LQR surveillance gains): LMI 25 ms, EKF-LQR 25 ms. Halving k_p1 or k_p2
  changes those by at most 1 ms: the inner loops' fault estimates (H_f 3.8 for the paper's LMI
  design, the EKF's q_d 1e-4) set the margin, not the outer gains. The slower fault estimates
  cost fault rejection: the paper's full fault (-6 N, -10 N m pitch, -13 N m yaw) in hover
  without rotor limits peaks at 39 deg tilt / 1.5 m (LMI; paper's tuning 32 deg / 0.10 m) and
  90 deg / 1.6 m (EKF-LQR; 19 deg / 1.1 m), back within 0.1 m after 8.3 s and 9.0 s (0.4 s and
  8.3 s).
- TUNING_3 (QP_TUNING 3 with the delay in its model, on QP_ATT_SRC 1's filtered angles, MPC_Z_P
  5; `gcs_tools.fault_delay.TUNING_3`): LMI 32 ms, EKF-LQR 30 ms (flown: tests/gcs_tools/
  test_fault_tilt.py for the fault). Its LMI loop is the less robust to the rotors' gyroscopic
  coupling: the inner loop alone is unstable beyond |omega_d| 1279 rad/s, the cascade beyond about
  950 rad/s (QP_TUNING 1: 10559 / all of the rotors' 2000 rad/s reach; omega_d stays near 0 in
  hover, it reaches 2000 rad/s only with the yaw torque saturated).
- QP_TUNING 0 (the paper's, as the paper's scenarios fly): LMI 18 ms, EKF-LQR 12 ms.

Stalls: the estimators predict through missed samples with the held command and with the
torques the rotors realise (`autopilot.control.inner_loop.missed_steps`, `acting_torques`).
"""
import collections
import math

import numpy as np
import pytest
from mavlink_helpers import Driver, M

from autopilot.control.cascade import check_at_fault, check_cascade, delay_margin, linearization_at, omega_d_limit
from autopilot.parameters import ParameterRegistry
from autopilot.vehicle.controller_assembly import controller_key, default_inner_loop_factory
from gcs_tools.fault_delay import TUNING_1, TUNING_3
from quadwire.faults import ActuatorFault

TUNINGS = {"tuning1": dict(TUNING_1), "tuning3": dict(TUNING_3)}
MARGIN_S = {("tuning1", "lmi"): 0.025, ("tuning1", "ekf_lqr"): 0.025,
            ("tuning3", "lmi"): 0.032, ("tuning3", "ekf_lqr"): 0.030}
PAPER_MARGIN_S = {"lmi": 0.018, "ekf_lqr": 0.012}
CASES = [(t, k) for t in TUNINGS for k in ("lmi", "ekf_lqr")]


def _inner(kind, overrides):
    params = ParameterRegistry(overrides={**overrides, "QP_CTRL": 0 if kind == "lmi" else 1})
    kind, prefilter, gains, tuning = controller_key(params)
    return default_inner_loop_factory(kind, prefilter, tuning), gains


def _shipped(kind, overrides):
    inner, gains = _inner(kind, overrides)
    return inner.linearization(), inner.K, gains


@pytest.mark.parametrize("tuning, kind", CASES)
def test_delay_margin_of_the_shipped_gains(tuning, kind):
    lin, K, gains = _shipped(kind, TUNINGS[tuning])
    margin = delay_margin(lin, K, gains)
    print(f"{tuning} {kind}: delay margin {margin * 1e3:.0f} ms")
    assert margin == pytest.approx(MARGIN_S[tuning, kind], abs=1.5e-3)
    assert margin >= (0.030 if tuning == "tuning3" else 0.025)  # issue 22: 30 ms; issue 10: 20 with 5 to spare
    steps = int(round(margin / 1e-3))
    assert check_cascade(lin, K, gains, delay_steps=steps).spectral_radius < 1.0
    assert check_cascade(lin, K, gains, delay_steps=steps + 1).spectral_radius >= 1.0
    # Without delay the delay line changes nothing.
    assert check_cascade(lin, K, gains, delay_steps=0).spectral_radius == check_cascade(lin, K, gains).spectral_radius


@pytest.mark.parametrize("kind", ["lmi", "ekf_lqr"])
def test_the_papers_tuning_keeps_its_margin(kind):
    """QP_TUNING 0 is what the paper's scenarios fly: its margins are the old ones."""
    assert delay_margin(*_shipped(kind, {"QP_TUNING": 0})) == pytest.approx(PAPER_MARGIN_S[kind], abs=1.5e-3)


# tuning, kind: the inner loop's omega_d limit [rad/s] (+-1), the reach of omega_d over which the
# cascade is stable [rad/s] and its largest spectral radius there.
GYRO_ROBUSTNESS = {("tuning1", "lmi"): (10559.0, 2000.0, 0.9962), ("tuning1", "ekf_lqr"): (8534.0, 2000.0, 0.9962),
                   ("tuning3", "lmi"): (1279.0, 900.0, 0.9993), ("tuning3", "ekf_lqr"): (7750.0, 2000.0, 0.9975)}


@pytest.mark.parametrize("tuning, kind", CASES)
def test_the_vehicle_tunings_over_the_rotors_reach_and_at_the_papers_fault(tuning, kind):
    """The vehicle's inner loops against the gyroscopic coupling (eq. (4): at omega_max 1000
    rad/s the rotors reach |omega_d| <= 2000 rad/s), and the cascade at the paper's compensated
    additive fault (thrust cut 0.45, omega_d of the acting wrench). The paper's tunings: inner
    limits 7878 (LMI) and 17072 rad/s (EKF-LQR); its LMI cascade 1.0259 at 2000 rad/s.

    QP_TUNING 1 is stable over the whole reach; TUNING_3's LMI loop only to about 950 rad/s
    (the cascade 1.0007 at 1000 rad/s, the inner loop alone to 1279); its EKF-LQR (a delay-line
    filter, 66 states: the coupling acts on the filter's 9) over the whole reach."""
    inner, gains = _inner(kind, TUNINGS[tuning])
    limit_want, reach, radius_max = GYRO_ROBUSTNESS[tuning, kind]
    limit = omega_d_limit(inner)
    fault = ActuatorFault(t_on=0.0, d_thrust=-6.0, d_tau_phi=0.0, d_tau_theta=-10.0, d_tau_psi=-13.0)
    report = check_at_fault(inner, gains, fault, 1.0, "acting")
    print(f"{tuning} {kind}: omega_d limit {limit:.0f} rad/s; at the paper's fault {report.describe()}")
    assert limit == pytest.approx(limit_want, abs=1.0)
    assert report.stable and report.spectral_radius < 0.998
    radii = [check_cascade(linearization_at(inner, w), inner.K, gains, inner.model, omega_d=w).spectral_radius
             for w in np.linspace(-reach, reach, 41)]
    assert max(radii) < radius_max
    if reach < 2000.0:  # the reach is tight: 100 rad/s more and the cascade is unstable
        w = reach + 100.0
        assert check_cascade(linearization_at(inner, w), inner.K, gains, inner.model, omega_d=w).spectral_radius > 1.0


def _hover(ctrl: int, tuning: dict | None = None) -> Driver:
    # The loop's stall recovery on the exact state, not the EKF's noise.
    d = Driver({"QP_CTRL": ctrl, "QP_NAV_SRC": 0, **(tuning or {})}, speed=20.0)
    d.run(0.5)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 8.0)
    d.run_until(lambda: d.vehicle.landed_state == M.MAV_LANDED_STATE_IN_AIR, 20)
    d.run(1.0)
    return d


def _max_tilt(d: Driver, seconds: float) -> float:
    tilt = 0.0
    for _ in range(int(round(seconds / 0.01))):
        d.run(0.01)
        st = d.sim.plant.state
        tilt = max(tilt, math.acos(max(-1.0, min(1.0, math.cos(st[6]) * math.cos(st[7])))))
        if tilt > 1.5:
            break
    return math.degrees(tilt)


def _delayed(answer, steps):
    line = collections.deque()

    def answer_late(sample):
        line.append(answer(sample).copy())
        return line.popleft() if len(line) > steps else line[0]
    return answer_late


@pytest.mark.parametrize("tuning, kind", [pytest.param(t, k, marks=[pytest.mark.slow] if t == "tuning1" else [])
                                          for t, k in CASES])   # the default vehicle's (TUNING_3) in the default suite
def test_flights_at_the_reported_margin_hold_and_2_ms_past_it_do_not(tuning, kind):
    """A 10 m hold (rotor limits on) for 20 s with the command the reported margin late stays
    under 5 deg; 2 ms more, the linear instability grows: the margin is tight. QP_TUNING 1: LMI
    3.2 deg at 25 ms, 13 deg after 20 s at 27; EKF-LQR 1.1, flipped (92 deg). TUNING_3: LMI 3.2
    deg at 32 ms, flipped at 34 (94.4); EKF-LQR 2.0 at 30, flipped at 32 (92.3)."""
    from gcs_tools.fault_delay import hover_delay
    overrides = TUNINGS[tuning]
    lin, K, gains = _shipped(kind, overrides)
    steps = int(round(delay_margin(lin, K, gains) / 1e-3))
    ctrl = 0 if kind == "lmi" else 1
    tilt_at, tilt_past = hover_delay(ctrl, steps, overrides), hover_delay(ctrl, steps + 2, overrides)
    print(f"{tuning} {kind}: {steps} ms delay tilt {tilt_at:.1f} deg, {steps + 2} ms {tilt_past:.1f} deg")
    assert steps == int(round(MARGIN_S[tuning, kind] * 1e3))
    assert tilt_at < 5.0 and tilt_past > 10.0


def _stalled(answer, start_step, steps):
    """The autopilot answers nothing for `steps` steps (the plant keeps its last command)."""
    state = {"k": 0, "last": None}

    def answer_stalled(sample):
        state["k"] += 1
        if start_step <= state["k"] < start_step + steps and state["last"] is not None:
            return state["last"]
        state["last"] = answer(sample).copy()
        return state["last"]
    return answer_stalled


@pytest.mark.parametrize("ctrl", [0, 1])
def test_a_40_ms_stall_in_hover_is_survived(ctrl):
    d = _hover(ctrl)
    d.sim.runner.answer = _stalled(d.vehicle.step, 500, 40)
    tilt = _max_tilt(d, 8.0)
    print(f"QP_CTRL {ctrl}: 40 ms stall, max tilt {tilt:.1f} deg")
    assert tilt < 10.0 and not d.vehicle.commander.failure_detector.triggered


def _stall_peaks(tuning: dict, lengths) -> dict:
    """Stalls of `lengths` [steps] 0.5 s after `_hover` (LMI), each on its own vehicle: the peak
    tilt [deg] in the 8 s after the stall began and in the 2 s after those; the vehicle back at
    its 8 m hover, the failure detector silent."""
    tilts = {}
    for steps in lengths:
        d = _hover(0, tuning)
        d.sim.runner.answer = _stalled(d.vehicle.step, 500, steps)
        tilts[steps] = (_max_tilt(d, 8.0), _max_tilt(d, 2.0))
        assert not d.vehicle.commander.failure_detector.triggered, steps
        assert d.vehicle.in_air and math.dist(d.vehicle.position, (0.0, 0.0, 8.0)) < 0.05, steps
    return tilts


def _stall_detected(tuning: dict, steps: int, within_s: float) -> float:
    """A stall of `steps` 10 s after `_hover` (the take-off's overshoot settled), 0.5 s after the
    answer is wrapped: the failure detector sees it within `within_s` of the stall's start, the
    motors are cut (MAV_STATE_EMERGENCY) and the vehicle falls to the ground and disarms. Returns
    when it was detected [s after the stall began]."""
    d = _hover(0, tuning)
    d.run(10.0)
    d.sim.runner.answer = _stalled(d.vehicle.step, 500, steps)
    t0 = d.t + 0.5
    d.run_until(lambda: d.vehicle.commander.failure_detector.triggered, 0.5 + within_s)
    fd = d.vehicle.commander.failure_detector
    assert fd.triggered and d.vehicle.commander.terminated
    assert d.vehicle.commander.heartbeat().system_status == M.MAV_STATE_EMERGENCY
    d.run_until(lambda: not d.vehicle.armed, 20)
    assert d.vehicle.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    return fd.t_triggered - t0


def test_an_80_ms_stall_and_a_150_ms_one_are_recovered_and_a_400_ms_one_is_detected():
    """QP_TUNING 1 on the measured angles (`TUNING_1`, the default vehicle until issue 22).

    Before the estimators predicted through missed samples (and with the rotors' torque),
    the LMI loop's observer resumed stale, its fault estimate d^ kicked (0.7 N m at once, 4.6
    N m within 0.1 s, wound up on torques the rotors could not give): an 80 ms stall peaked at
    54 deg and left a +-30 deg oscillation at the tilt limit, 150 ms flipped it. Now 80 ms
    peaks at 3 deg, 150 ms at 11 deg, both back to hover; 400 ms in the settled hover still
    flips it: the failure detector sees it and cuts the motors.

    Since #26 the take-off is a cruise leg at MPC_TKO_SPEED (0.8 s sooner at 3 m, 5.6 s at 8 m),
    so `_hover` returns earlier in the take-off's overshoot (8.15 m, was 8.06 m) and the stalls
    start in another state: the peaks were 7 and 25 deg. Whether a 400 ms stall flips the
    vehicle depends on the state it starts in (measured, stall 0, 1, 2, 4, 6, 10 s after
    `_hover`: flips at 2 and 10 s, detected 1.1 s after the stall began; recovered with a 32-52
    deg peak at the others; before #26 the 0 s one flipped, the 10 s one recovered at 50 deg),
    so the 400 ms one starts 10 s later, in the settled hover, where it flips (session 19: 80 and
    150 ms peak 3.4 and 11.1 deg, back within 0.26 deg; 400 ms detected 0.58 s after it began)."""
    tilts = _stall_peaks(TUNING_1, (80, 150))
    print("LMI stalls: " + ", ".join(f"{k} ms peak {a:.1f} deg, then {b:.2f} deg" for k, (a, b) in tilts.items()))
    assert tilts[80][0] < 12.0 and tilts[150][0] < 35.0 and max(tilts[80][1], tilts[150][1]) < 1.0
    t = _stall_detected(TUNING_1, 400, 2.5)   # within 3 s of the wrap, as before
    print(f"LMI 400 ms stall detected {t:.2f} s after it began")


def test_tuning_3_recovers_from_a_400_ms_stall_and_a_3_s_one_is_detected():
    """Issue 22's vehicle (`gcs_tools.fault_delay.TUNING_3`: QP_TUNING 3 on the attitude filter):
    what flips today's default vehicle (400 ms, above) it flies through. The plant keeps the last
    command while the autopilot answers nothing, and on the filtered angles that command is
    quiet (docs/fault_tilt.md sec. 2: 0.12 N m of torque noise in hover against N m on the
    measured angles), so the held command tilts the vehicle slowly and the loop takes it back.
    Measured (LMI, exact state, seed 0): 80 / 150 / 400 ms peak 0.1 / 0.1 / 0.8 deg, back within
    0.02 deg. In the settled hover (10 s later, as the 400 ms one above), the peak true tilt in
    the 4 s from the stall's start: 400 ms 1.8 deg, 800 ms 13, 1.5 s 43, 2.0 s 44, 2.6 s 69 (3.7 m
    lower, 15 m aside), none detected (FD_FAIL_R / _P 60 deg for FD_FAIL_R_TTRI 0.3 s, PX4's
    rule: roll and pitch each), all still flying; 2.8 and 3.0 s flip it during the stall itself
    (roll -77 deg), detected 2.74 s after it began, motors cut, on the ground."""
    tilts = _stall_peaks(TUNING_3, (80, 400))
    print("TUNING_3 LMI stalls: "
          + ", ".join(f"{k} ms peak {a:.1f} deg, then {b:.2f} deg" for k, (a, b) in tilts.items()))
    assert tilts[80][0] < 1.0 and tilts[400][0] < 4.0 and max(tilts[80][1], tilts[400][1]) < 1.0
    t = _stall_detected(TUNING_3, 3000, 3.3)
    print(f"TUNING_3 LMI 3 s stall detected {t:.2f} s after it began")
    assert 2.5 < t < 3.0          # during the stall: the held command flipped it (2.74 s measured)


# slow: the first flight of test_tuning_3_recovers_from_a_400_ms_stall_... (TUNING_3 is the default vehicle)
@pytest.mark.slow
def test_the_lmi_loop_recovers_from_an_80_ms_stall():
    d = _hover(0)
    d.sim.runner.answer = _stalled(d.vehicle.step, 500, 80)
    _max_tilt(d, 8.0)
    tilt = _max_tilt(d, 2.0)
    assert tilt < 1.0


def test_the_ekf_lqr_lands_cleanly_after_a_300_ms_stall_in_land():
    """Before: the EKF resumed from a 0.3 s old prediction and flipped (151 deg), the failure
    detector cut the motors, and it crashed 6 m from the landing point. Now it stays within a
    few degrees and lands on the spot.

    Since #26 LAND descends as a cruise leg (1.0 m/s after 4 s, disarmed 9.0 s after the stall;
    was 18.7 s): the same stall at that speed peaks at 3.3 deg (was 0.9 deg at the slower
    descent; 1.3-6.2 deg for stalls 2-6 s into the descent), still on the spot (1 mm) and
    without the failure detector. The bound is 5 deg (was 3), far from the 151 deg flip."""
    d = _hover(1)
    d.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 488.0)
    d.run(4.0)
    assert d.vehicle.position[2] < 7.9  # descending
    d.sim.runner.answer = _stalled(d.vehicle.step, 1, 300)
    tilt, t0 = 0.0, d.t
    while d.vehicle.armed and d.t - t0 < 40.0:
        tilt = max(tilt, _max_tilt(d, 0.1))
    print(f"EKF-LQR: 300 ms stall in LAND, max tilt {tilt:.1f} deg, disarmed after {d.t - t0:.1f} s")
    assert not d.vehicle.armed and d.vehicle.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert not d.vehicle.commander.failure_detector.triggered
    assert tilt < 5.0 and math.hypot(*d.vehicle.position[:2]) < 0.05  # 3.3 deg since #26 (above)


def test_missed_steps_counts_the_samples_a_stall_skipped():
    from autopilot.control.inner_loop import MAX_CATCH_UP_STEPS, missed_steps
    Ts = 1e-3
    assert missed_steps(0.123, 0.122, Ts) == 0                    # the next step: lockstep
    assert missed_steps(0.123, 0.123, Ts) == 0                    # a repeat
    assert missed_steps(0.123, math.nan, Ts) == 0                 # after a reset
    assert missed_steps(15.281, 15.200, Ts) == 80                 # an 80 ms stall
    assert missed_steps(0.1, 0.2, Ts) == 0                        # time going back
    assert missed_steps(10.0, 10.0 - (MAX_CATCH_UP_STEPS + 2) * Ts, Ts) == 0


def test_the_observer_predicts_through_a_gap_with_the_torques_that_acted():
    """After a gap the LMI observer's state is what eq. (6) without measurements gives for the
    held command (realised by the saturated rotors), then the usual step."""
    import numpy as np

    from autopilot.control.inner_loop import acting_torques, new_inner_work, observer_predict
    from quadwire.airframe import TABLE2
    inner = default_inner_loop_factory("lmi", True, 1)
    inner.set_rotor_limits(TABLE2, 1000.0)
    sample, sp, u = np.zeros(10), np.array([0.3, -0.2, 0.0]), np.zeros(3)
    sample[1:4] = 0.01, -0.02, 0.0
    inner.step(sample, sp, 4.9, u)
    u_act = np.zeros(3)
    acting_torques(4.9, u, np.array([TABLE2.b, TABLE2.d, 1000.0]), u_act, np.zeros(8))
    assert np.all(np.abs(u_act[:2]) < np.abs(u[:2]))             # the rotors saturate (2.92 N m)
    z, obs, _law, _work = inner.kernel_arrays()
    expected, w = z.copy(), new_inner_work(1e-3)[0]
    for _ in range(49):
        observer_predict(expected, obs, u_act, w)
    twin = default_inner_loop_factory("lmi", True, 1)
    twin_z = twin.kernel_arrays()[0]
    twin_z[:] = expected
    twin.kernel_arrays()[3][:] = inner.kernel_arrays()[3]
    sample[0] = 0.05                                              # 49 samples missed
    twin.kernel_arrays()[3][0]["t_last"] = math.nan               # the twin counts no gap
    u1, u2 = np.zeros(3), np.zeros(3)
    inner.step(sample, sp, 4.9, u1)
    twin.set_rotor_limits(TABLE2, 1000.0)
    twin.step(sample, sp, 4.9, u2)
    assert np.array_equal(u1, u2) and np.array_equal(inner.estimate, twin.estimate)
