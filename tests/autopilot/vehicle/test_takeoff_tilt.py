"""The default vehicle's take-off keeps to PX4's takeoff_checks (issue 23; PX4's MAVSDK test
test_multicopter_basics.py::test_takeoff_and_hold_position): tilt <= 3 deg below 0.1 m, <= 5 deg
below 0.5 m, horizontal acceleration <= 1 m/s^2 below 0.5 m.

Seed 0, one process (`make_simulation` with the plant's sensors, lockstep), armed and sent a
10 m take-off at the earliest the vehicle allows and 2 s and 4 s after the plant starts (the
MAVSDK case arms about 2 s after it). Measured before the fix (true tilt / horizontal
acceleration below 0.5 m): 16.5 deg / 2.98 m/s^2 armed at 2 s, 6.8 deg / 1.21 armed at 4 s,
1.3 deg / 0.25 armed at 0.5 s. The cause: on the ground between spool-up and lift-off the inner
loop's estimator (QP_TUNING 3's fast fault estimates) integrates the ground's reaction to the
torques it commands (the set-points' small tilt from the outer loops) as a fault, its rate and
fault estimates running away (1.4 rad/s, 2.2 N m in 0.4 s armed at 2 s); the vehicle lifts off
tilting, touches back, and the ground levels it in a step its gyro never sees, so the attitude
filter keeps 8-10 deg of tilt it does not have.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.parameters import ParameterRegistry
from gcs_tools.fault_delay import _Station, tilt_deg
from gcs_tools.standalone import make_simulation

LOW_M, GROUND_M = 0.5, 0.1
"""takeoff_checks' heights [m]: "below 0.5 m" and "on the ground (below 0.1 m)"."""
TILT_GROUND_DEG, TILT_LOW_DEG, ACCEL_LOW = 3.0, 5.0, 1.0
"""Its limits: tilt on the ground, tilt below LOW_M [deg], horizontal acceleration below LOW_M [m/s^2]."""
SAMPLE_S = 0.02
"""takeoff_checks' recording rate (50 Hz): the acceleration is the velocity's change over it, of
the velocity the vehicle reports (its estimate, as MAVSDK's telemetry gives it to PX4's test: the
true velocity stops in one step where the plant's ground catches a skimming vehicle)."""


def take_off(t_arm: float | None, seed: int = 0) -> dict:
    """Peak tilt below 0.1 m and 0.5 m [deg] (true: "ground", "low"; the angles the vehicle flies
    on: "ground_est", "low_est"), peak horizontal acceleration below 0.5 m [m/s^2] ("accel") of
    a 10 m take-off armed at `t_arm` [s] (None: at the first boundary it allows); heights true."""
    sim = make_simulation(ParameterRegistry(), seed=seed)
    st = _Station(sim)
    if t_arm is None:
        while sim.vehicle.commander.prearm_failures(sim.t):
            st.run(0.01)
    else:
        st.run(t_arm)
    ack = st.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack[0].result == M.MAV_RESULT_ACCEPTED
    t_armed = sim.t
    st.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 10.0)
    out = dict.fromkeys(("ground", "low", "ground_est", "low_est", "accel"), 0.0)
    out["t_armed"] = t_armed
    v_prev = np.array(sim.vehicle.status.velocity[:2])
    est = np.zeros(12)
    while sim.plant.state[2] < LOW_M:
        assert sim.t - t_armed < 10.0, "no lift-off in 10 s"
        st.run(SAMPLE_S)
        s = sim.plant.state
        v = np.array(sim.vehicle.status.velocity[:2])
        if s[2] < LOW_M:
            est[6:8] = sim.sample[1:3]    # the angles flown on (QP_ATT_SRC 1: the attitude filter's)
            for key, tilt in (("", tilt_deg(s)), ("_est", tilt_deg(est))):
                out["low" + key] = max(out["low" + key], tilt)
                if s[2] < GROUND_M:
                    out["ground" + key] = max(out["ground" + key], tilt)
            out["accel"] = max(out["accel"], float(np.hypot(*(v - v_prev))) / SAMPLE_S)
        v_prev = v
    return out


@pytest.mark.parametrize("t_arm", [1.0, 2.0, 3.0, 4.0, 6.0, 8.0])
def test_the_take_off_keeps_to_px4s_takeoff_checks(t_arm):
    f = take_off(t_arm)
    print(f"armed at {f['t_armed']:.2f} s: tilt below 0.1 m {f['ground']:.2f} deg (flown on {f['ground_est']:.2f}), "
          f"below 0.5 m {f['low']:.2f} ({f['low_est']:.2f}), horizontal acceleration {f['accel']:.2f} m/s^2")
    assert max(f["ground"], f["ground_est"]) <= TILT_GROUND_DEG
    assert max(f["low"], f["low_est"]) <= TILT_LOW_DEG
    assert f["accel"] <= ACCEL_LOW


@pytest.mark.xfail(strict=True, reason="issue 23, not fixed: armed at the earliest boundary the vehicle allows "
                   "(0.23 s) its EKF has not settled (height estimate -0.11 to +0.31 m in the first 0.5 s); the "
                   "vehicle skims and the ground stops it at 0.77 s: 5.0 m/s^2 (PX4 would not arm so soon)")
def test_the_earliest_take_off_keeps_to_px4s_takeoff_checks():
    f = take_off(None)
    assert max(f["ground"], f["ground_est"]) <= TILT_GROUND_DEG
    assert max(f["low"], f["low_est"]) <= TILT_LOW_DEG
    assert f["accel"] <= ACCEL_LOW


@pytest.mark.parametrize("controller", [0, 1])
def test_until_lift_off_the_fault_estimate_and_the_integral_are_held_at_zero(controller):
    """Both inner loops (QP_CTRL 0 LMI, 1 EKF-LQR): from the take-off until LIFTOFF_DZ up, each
    boundary leaves the fault estimate and the PI integral at zero (the attitude and rate
    estimates kept); then they run."""
    from autopilot import parameters as P
    from autopilot.vehicle.landing import LIFTOFF_DZ
    sim = make_simulation(ParameterRegistry(overrides={P.QP_CTRL: controller}), seed=0)
    st = _Station(sim)
    st.run(2.0)
    st.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    st.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 10.0)
    nav, fc = sim.vehicle.navigator, sim.vehicle.controller.fc
    z0 = nav.liftoff_z
    assert z0 is not None
    held = 0
    while nav.liftoff_z is not None:
        assert sim.t < 6.0, "no lift-off"
        st.run(0.01)
        if nav.liftoff_z is not None:
            held += 1
            assert np.all(fc.inner.estimate[6:9] == 0.0) and np.all(fc._pi == 0.0)
    assert held > 10                                            # the vehicle sat on the ground a while
    assert sim.vehicle.status.position[2] >= z0 + LIFTOFF_DZ
    st.run(1.0)
    assert np.any(fc.inner.estimate[6:9] != 0.0)                 # released: the estimator runs
