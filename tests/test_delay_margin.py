"""The cascade's delay margin (`autopilot.cascade.delay_margin`) for the shipped gains, checked
against flights with the command delayed in the one-process SITL, and an injected autopilot stall.

Figures (hover, default parameters, both inner loops with the pre-filter and the paper's
surveillance outer gains): LMI 18 ms, EKF-LQR 12 ms. Halving k_p1 or k_p2 changes them by at
most 1 ms: the inner loops' fault estimates (H_f 0.94 a step for the LMI design, the EKF's q_d)
set the margin, not the outer gains; the EKF-LQR reaches 20 ms with q_d / 100 and 27 ms with
q_d / 1000. The issue's 20 ms is therefore not met by the shipped inner loops (xfail below).
"""
import collections
import math

import pytest
from mavlink_helpers import Driver, M

from autopilot.cascade import check_cascade, delay_margin
from autopilot.controller_assembly import controller_key, default_inner_loop_factory
from autopilot.parameters import ParameterRegistry

MARGIN_S = {"lmi": 0.018, "ekf_lqr": 0.012}


def _shipped(kind):
    params = ParameterRegistry(overrides={"QP_CTRL": 0 if kind == "lmi" else 1})
    kind, prefilter, gains = controller_key(params)
    inner = default_inner_loop_factory(kind, prefilter)
    return inner.linearization(), inner.K, gains


@pytest.mark.parametrize("kind", ["lmi", "ekf_lqr"])
def test_delay_margin_of_the_shipped_gains(kind):
    lin, K, gains = _shipped(kind)
    margin = delay_margin(lin, K, gains)
    print(f"{kind}: delay margin {margin * 1e3:.0f} ms")
    assert margin == pytest.approx(MARGIN_S[kind], abs=1.5e-3)
    steps = int(round(margin / 1e-3))
    assert check_cascade(lin, K, gains, delay_steps=steps).spectral_radius < 1.0
    assert check_cascade(lin, K, gains, delay_steps=steps + 1).spectral_radius >= 1.0
    # Without delay the delay line changes nothing.
    assert check_cascade(lin, K, gains, delay_steps=0).spectral_radius == check_cascade(lin, K, gains).spectral_radius


@pytest.mark.xfail(strict=True, reason="the shipped inner loops' fault estimates allow 18 ms (LMI) and 12 ms "
                                       "(EKF-LQR) of command delay, not the 20 ms issue 10 asks for")
@pytest.mark.parametrize("kind", ["lmi", "ekf_lqr"])
def test_shipped_gains_tolerate_20_ms(kind):
    assert delay_margin(*_shipped(kind)) >= 0.020


def _hover(ctrl: int) -> Driver:
    d = Driver({"QP_CTRL": ctrl}, speed=20.0)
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


@pytest.mark.parametrize("kind, ctrl", [("lmi", 0), ("ekf_lqr", 1)])
def test_flights_with_a_command_delay_agree_with_the_margin(kind, ctrl):
    """Inside the margin (3 ms short of it) the hover holds; 4 ms past it the linear instability
    grows until the tilt limit (MPC_TILTMAX_AIR) holds it in a large oscillation or it flips."""
    margin_ms = int(round(MARGIN_S[kind] * 1e3))
    inside, outside = _hover(ctrl), _hover(ctrl)
    inside.sim.runner.answer = _delayed(inside.vehicle.step, margin_ms - 3)
    outside.sim.runner.answer = _delayed(outside.vehicle.step, margin_ms + 4)
    tilt_in, tilt_out = _max_tilt(inside, 20.0), _max_tilt(outside, 20.0)
    print(f"{kind}: {margin_ms - 3} ms delay tilt {tilt_in:.1f} deg, {margin_ms + 4} ms {tilt_out:.1f} deg")
    assert tilt_in < 5.0 and tilt_out > 30.0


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


def test_an_80_ms_stall_is_held_by_the_limits_and_a_150_ms_one_is_detected():
    """The LMI loop's observer resumes stale and its fault estimate (H_f 0.94 a step) kicks.
    Without the limits 60 ms flipped it (the issue: 80 ms); with the tilt limit (MPC_TILTMAX_AIR
    30 deg) and the set-point rate limit an 80 ms stall peaks at 54 deg and no longer flips it:
    the vehicle stays in place (100 ms: 87 deg, the same), but in a sustained +-30 deg attitude
    oscillation (`test_the_lmi_loop_recovers_from_an_80_ms_stall`, xfail). EKF-LQR: 1 deg and
    2 deg. A 150 ms stall still flips it: the failure detector sees it and cuts the motors."""
    d = _hover(0)
    d.sim.runner.answer = _stalled(d.vehicle.step, 500, 80)
    tilt = _max_tilt(d, 8.0)
    st = d.sim.plant.state
    print(f"LMI: 80 ms stall, max tilt {tilt:.1f} deg")
    assert tilt < 60.0 and not d.vehicle.commander.failure_detector.triggered
    assert d.vehicle.in_air and math.dist(d.vehicle.position, (0.0, 0.0, 8.0)) < 0.5
    del st
    d = _hover(0)
    d.sim.runner.answer = _stalled(d.vehicle.step, 500, 150)
    d.run_until(lambda: d.vehicle.commander.failure_detector.triggered, 3.0)
    assert d.vehicle.commander.failure_detector.triggered and d.vehicle.commander.terminated
    assert d.vehicle.commander.heartbeat().system_status == M.MAV_STATE_EMERGENCY
    d.run_until(lambda: not d.vehicle.armed, 20)
    assert d.vehicle.landed_state == M.MAV_LANDED_STATE_ON_GROUND


@pytest.mark.xfail(strict=True, reason="after an 80 ms stall the LMI loop stays in a +-30 deg attitude limit cycle "
                                       "at the tilt limit (position held): the inner loop's large-signal behaviour")
def test_the_lmi_loop_recovers_from_an_80_ms_stall():
    d = _hover(0)
    d.sim.runner.answer = _stalled(d.vehicle.step, 500, 80)
    _max_tilt(d, 8.0)
    tilt = _max_tilt(d, 2.0)
    assert tilt < 5.0
