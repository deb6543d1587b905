"""QP_ATT_SRC 1 does not fly on a gyro the vehicle has declared failed (issue 22; docs/fault_tilt.md
sec. 2): issue 22's vehicle (`gcs_tools.fault_delay.TUNING_3`: QP_TUNING 3, QP_ATT_SRC 1, MPC_Z_P
5) hovering at 10 m, lockstep (`Driver`, seed 0), its gyro failed with MAV_CMD_INJECT_FAILURE,
must do what the default vehicle (QP_TUNING 1, QP_ATT_SRC 0) does in the same flight
(test_imu_loss.py, test_estimate_failsafes.py):

* STUCK / OFF: "Gyro #0 fail:  STALE!" / "TIMEOUT!", Descend (AUTO.LAND) to the ground, level
  there, still armed (no failure-detector cut), its peak tilt within 1.5x the default's;
* GARBAGE (not a failed gyro, but the EKF judges it noisy: still filtered, the filter leaning on
  the measured angles by the gyro's scatter, `attitude_filter` (F3), said GYRO_NOISY, QP_TUNING
  3's gains kept): hold the hover.

Measured (seed 0; peak tilt after the injection [deg], LMI / EKF-LQR; "before": session 17's
filter without `gyro_health`; "switch": flying the measured angles without a gain switch):

=========  ===================  ======================  ==========================  ======================
failure    default vehicle      TUNING_3 before          TUNING_3, no gain switch    TUNING_3 now
=========  ===================  ======================  ==========================  ======================
STUCK      43.9 / 12.2, landed  157.3 / 161.9, cut       43.5 / 48.9 (1.21 km)       43.5 / 45.1, landed
OFF        7.8 / 13.1, landed   10.3 / 53.6 (345 m)      10.3 / 48.8 (1.29 km)       10.3 / 9.3, landed
GARBAGE    4.7 / 5.5, holds     3.7 / 5.4, holds         3.7 / 4.7, holds            the same
=========  ===================  ======================  ==========================  ======================

Since (issue 22): the LMI loop too flies QP_TUNING 1's gains on the measured angles
(`MEASURED_ANGLES_TUNING`, said LMI_MEASURED_GAINS), and a gyro the EKF judges noisy is flown on the
measured angles: TUNING_3 STUCK 28.6 / 45.1 deg, OFF 7.2 / 9.3 deg, both landed (injection to the
ground: LMI 11.2 / 12.0 s, it was 24.9 / 21.2: on QP_TUNING 3's LMI gains the measured angles' torque
noise saturated the rotors, which rectified the blind descent's thrust), GARBAGE 4.7 / 5.5 deg,
holds (the default vehicle's figures: the same loops on the same angles). Since (issue 22,
session 20): GARBAGE is filtered on, leaning (F3), on QP_TUNING 3's gains: 4.8 / 4.0 deg, holds
(the EKF-LQR reports a fault beyond rotor authority, and its end, in the 20 s: the
stiff loop's torque on the leaning filter's 0.10 deg saturates the rotors for moments: 18 times, seed 0).

(heights: 40 s after the injection, climbing away; landed: injection to the ground LMI 24.9 /
21.2 s, EKF-LQR 4.7 / 9.9 s.) Before, the filter flew a STUCK gyro: without the rate above the
crossover the inner loop had the angles low-passed at tau_c = 0.5 s, and the vehicle rolled over
and was cut. On the measured angles QP_TUNING 3's EKF-LQR (made for the filtered ones: R 6.22e-7
rad^2, a stiff LQR: M* 332 N m/rad against QP_TUNING 1's 9.8) puts N m of torque noise on the
rotors, they saturate and the vehicle climbs away (QP_ATT_SRC 0: 179 m up when the take-off of
`hover` gives up); the EKF's R alone does not help (R 3.5e-5, the paper's noise: 3.7 N m RMS in a
15 s hover on QP_ATT_SRC 0, climbing; on the filtered angles 0.12 N m). So a
controller built for it also builds QP_TUNING 1's EKF-LQR (`controller_assembly.MEASURED_ANGLES_TUNING`)
and flies it from the boundary the gyro is declared failed (said once: MEASURED_GAINS), the
estimate taken over (`EkfLqr.seed_from`), back on QP_TUNING 3's after the gyro's probation
(FILTERED_GAINS). The EKF-LQR's STUCK peak (45.1 deg at 1.5-2 s, the default vehicle's EKF-LQR
12.2) is TUNING_3's, not the gains': the filter flew the stuck gyro for the 0.5 s before "STALE"
(the vehicle at 16 deg, its estimate at 4), and the outer loops then command the 45 deg tilt limit
on the navigation estimate that spoiled, as with the LMI loop (43.5 deg at 2.5 s); it reaches the
ground at 3.7 m/s (the default vehicle's EKF-LQR, its blind Descend: 2.4 m/s).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from mavlink_helpers import Driver, hover
from test_estimate_failsafes import _inject, _texts_since

from autopilot.mavlink.dialect import Mode
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.vehicle.attitude import GYRO_FAILED, GYRO_NOISY, GYRO_PROBATION_S
from autopilot.vehicle.controller_assembly import FILTERED_GAINS, LMI_MEASURED_GAINS, MEASURED_GAINS
from gcs_tools.fault_delay import TUNING_3

GYRO = M.FAILURE_UNIT_SENSOR_GYRO
OFF, STUCK, GARBAGE = M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK, M.FAILURE_TYPE_GARBAGE
DEFAULT_PEAK_DEG = {STUCK: 43.9, OFF: 13.1, GARBAGE: 5.5}
"""The default vehicle's peak tilt in the same flight, worse of LMI and EKF-LQR [deg] (seed 0)."""
LANDED_WITHIN_S = 40.0
"""Injection to the ground [s] (the default vehicle: 10.3-14.1 s; TUNING_3 with LMI: 21.2-24.9 s)."""


def _tilt_deg(d) -> float:
    phi, theta = d.sim.plant.state[6:8]
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(phi) * math.cos(theta)))))


def _fly(ftype: int, ctrl: int, att_src: int = 1, seconds: float = LANDED_WITHIN_S) -> dict:
    d = Driver(params={**TUNING_3, "QP_ATT_SRC": att_src, "QP_CTRL": ctrl, "SYS_FAILURE_EN": 1})
    hover(d, 10.0)
    d.run(3.0)
    n = len(d.out)
    _inject(d, GYRO, ftype)
    peak, t0 = 0.0, d.t
    while d.t - t0 < (20.0 if ftype == GARBAGE else seconds):
        d.run(0.01)
        peak = max(peak, _tilt_deg(d))
        if ftype != GARBAGE and d.true_position[2] < 0.02:
            break
    d.run(2.0)
    return dict(peak=peak, tilt=_tilt_deg(d), z=d.true_position[2], mode=d.vehicle.mode, armed=d.vehicle.armed,
                events=list(d.vehicle.failsafe_events), texts=_texts_since(d, n), t=d.t - t0,
                measured=d.vehicle.controller.measured_angles)


CASES = [pytest.param(STUCK, 0, id="stuck-lmi"), pytest.param(STUCK, 1, id="stuck-ekf_lqr"),
         pytest.param(OFF, 0, id="off-lmi"), pytest.param(OFF, 1, id="off-ekf_lqr"),
         pytest.param(GARBAGE, 0, id="garbage-lmi"), pytest.param(GARBAGE, 1, id="garbage-ekf_lqr")]


@pytest.mark.parametrize("ftype, ctrl", CASES)
def test_att_src_1_does_what_the_default_vehicle_does_on_a_failed_gyro(ftype, ctrl):
    r = _fly(ftype, ctrl)
    print(f"ftype {ftype} ctrl {ctrl}: peak tilt {r['peak']:.1f} deg, end tilt {r['tilt']:.1f} deg, "
          f"z {r['z']:.2f} m after {r['t']:.1f} s, {r['mode']}, armed {r['armed']}, {r['events']}")
    assert r["peak"] < 1.5 * DEFAULT_PEAK_DEG[ftype], r
    assert r["armed"], r                                     # no failure-detector cut
    measured_gains = MEASURED_GAINS if ctrl == 1 else LMI_MEASURED_GAINS
    if ftype == GARBAGE:
        # judged noisy by the EKF: filtered on, leaning (said once: GYRO_NOISY), no gain switch
        assert abs(r["z"] - 10.0) < 1.0 and r["events"] == [] and GYRO_FAILED not in r["texts"], r
        assert r["texts"].count(GYRO_NOISY) == 1 and measured_gains not in r["texts"] and not r["measured"], r
        return
    # both loops fly QP_TUNING 1's gains on the measured angles from the failure on (said once)
    assert r["texts"].count(measured_gains) == 1 and r["measured"], r["texts"]
    why = "STALE" if ftype == STUCK else "TIMEOUT"
    assert f"Gyro #0 fail:  {why}!" in r["texts"], r["texts"]
    assert r["texts"].count(GYRO_FAILED) == 1, r["texts"]   # said once
    assert r["mode"] == Mode.LAND and r["events"] == ["height_lost"], r
    assert r["z"] < 0.02 and r["tilt"] < 3.0, r              # on the ground, level


def _sources():
    """The same AttitudeSource in the two kinds of host: one process (`attach_imu`) and split
    (`expect_imu_before`), each with a list of what it was told."""
    from autopilot.parameters import ParameterRegistry
    from autopilot.vehicle.attitude import AttitudeSource
    from quadwire.signals import RAW_SENSOR_FIELDS
    out = []
    for split in (False, True):
        said = []
        src = AttitudeSource(ParameterRegistry(overrides={"QP_ATT_SRC": 1}), tell=said.append)
        if split:
            src.expect_imu_before()
        else:
            src.attach_imu(np.zeros(len(RAW_SENSOR_FIELDS)))
        out.append((src, said))
    return out


def _host_step(src, k: int, raws: list, measured: np.ndarray) -> np.ndarray:
    """Step k of one host of `_sources`: its gyro (one process: step k's raw sensors in place;
    split: step k - 1's, as they come after the answer), then the sample with the `measured`
    angles through the filter. Returns the sample (angles at S_ANGLES)."""
    from quadwire.signals import S_ANGLES, SENSOR_FIELDS
    sample = np.zeros(len(SENSOR_FIELDS))
    sample[0] = k * 1e-3
    sample[S_ANGLES:S_ANGLES + 3] = measured
    if src.imu is not None:
        src.imu[:] = raws[k]
    elif k > 0:
        src.before[:] = raws[k - 1]
        src.offer(True)
    src.apply(sample)
    return sample


def test_failed_then_healthy_gyro_the_same_in_both_hosts_to_the_bit():
    """A constant 0.2 rad/s roll-rate gyro against measured angles at 0 (the gyro the filter would
    follow): healthy, the filtered roll leaves the measured angles; declared failed at a boundary,
    the measured angles pass unchanged from the next step, said once; healthy again for
    GYRO_PROBATION_S, the filter restarts on the measured angles (the first step equal to them)
    and follows the gyro again. One process and split give the same angles to the bit."""
    from autopilot.vehicle.attitude import GYRO_PROBATION_S
    from quadwire.signals import R_GYRO, R_VALID, S_ANGLES, VALID_GYRO
    rng = np.random.default_rng(0)
    hosts = _sources()
    raws = []
    health = {200: False, 260: True}                       # the boundary step -> what the checks say
    angles = np.zeros((2, 2000))
    n_probation = int(round(GYRO_PROBATION_S / 1e-3))
    for k in range(2000):
        raw = np.zeros(len(hosts[0][0].imu))
        raw[R_VALID] = VALID_GYRO
        raw[R_GYRO:R_GYRO + 3] = (0.2, 0.0, 0.0)
        raws.append(raw)
        measured = 1e-3 * rng.standard_normal(3)
        for h, (src, _said) in enumerate(hosts):
            if k % 10 == 0:
                healthy = [v for kk, v in sorted(health.items()) if kk <= k]
                src.gyro_health(healthy[-1] if healthy else True, k * 1e-3)
            sample = _host_step(src, k, raws, measured)
            angles[h, k] = sample[S_ANGLES]
            if 200 <= k < 260 + n_probation or k == 260 + n_probation:
                assert sample[S_ANGLES] == measured[0], (h, k)   # failed: passed through; then the restart
    np.testing.assert_array_equal(angles[0], angles[1])
    assert angles[0, 199] > 0.01 and angles[0, -1] > 0.01    # the gyro followed before and after
    for _src, said in hosts:
        assert said == [GYRO_FAILED]


def test_a_noisy_gyro_leans_the_same_in_both_hosts_to_the_bit():
    """A gyro of GARBAGE's white noise (0.5 rad/s a sample) from step 300 to 1300, the EKF's verdict
    "noisy" from boundary 330 to 1600 (it lags both ends): the filter keeps running, leaning
    (`attitude_filter` (F3)): its error 0.095 deg (P*: 0.10) against 0.45 deg on tau_c, back on tau_c's
    gain within 0.1 s of the noise's end though still judged noisy; said once (GYRO_NOISY), never
    failed; one process and split give the same angles to the bit."""
    from quadwire.signals import R_GYRO, R_VALID, S_ANGLES, VALID_GYRO
    rng = np.random.default_rng(3)
    hosts = _sources()
    raws, n = [], 2000
    angles = np.zeros((2, n, 3))
    gains = np.zeros(n)
    for k in range(n):
        raw = np.zeros(len(hosts[0][0].imu))
        raw[R_VALID] = VALID_GYRO
        raw[R_GYRO:R_GYRO + 3] = 0.5 * rng.standard_normal(3) if 300 <= k < 1300 else 0.0
        raws.append(raw)
        measured = np.radians(0.34) * rng.standard_normal(3)
        for h, (src, _said) in enumerate(hosts):
            if k % 10 == 0:
                src.gyro_health(True, k * 1e-3, 330 <= k < 1600)
            angles[h, k] = _host_step(src, k, raws, measured)[S_ANGLES:S_ANGLES + 3]
        m = hosts[0][0].filter.memory[0]
        gains[k] = max(1e-3 * np.sqrt(m["scatter"] / 6.0) / m["sigma_angle"], m["gain"]) if m["lean"] else m["gain"]
    np.testing.assert_array_equal(angles[0], angles[1])
    error = np.degrees(angles[0, 500:1300].std())
    print(f"error {error:.3f} deg")
    assert 0.06 < error < 0.14, error                          # P*: 0.10 deg
    assert gains[1000] > 20 * gains[0] and gains[1400] == gains[0] == 1e-3 / 0.5
    assert not hosts[0][0].gyro_failed
    for src, said in hosts:
        assert said == [GYRO_NOISY] and not src.measured


def test_ekf_lqr_back_on_its_gains_once_the_gyro_passes_its_probation():
    """TUNING_3's EKF-LQR, its gyro STUCK for 1 s in the 10 m hover and then restored
    (FAILURE_TYPE_OK): declared failed at 0.5 s, it flies QP_TUNING 1's gains (MEASURED_GAINS);
    healthy again for GYRO_PROBATION_S, the filter restarts and the EKF-LQR is back on QP_TUNING
    3's (FILTERED_GAINS), each said once; the vehicle holds the hover (no Descend: the altitude
    estimate is back before its failsafe), armed. Seed 0: peak tilt 14.1 deg, switched at 0.5 and
    2.01 s after the injection. (Before the navigation output spread a GNSS fix's correction,
    session 19's drift merge, the outer loops chased the estimate the stuck gyro spoiled in steps:
    37.0 deg, and the EKF judged the still shaking gyro noisy 2.4-3.6 s after the restoration, so
    it switched twice more.)"""
    d = Driver(params={**TUNING_3, "QP_CTRL": 1, "SYS_FAILURE_EN": 1})
    hover(d, 10.0)
    d.run(3.0)
    n = len(d.out)
    t0 = _inject(d, GYRO, STUCK)
    peak, switched, t_ok = 0.0, [], None
    while d.t - t0 < 9.0:
        if t_ok is None and d.t - t0 >= 1.0 - 1e-9:
            d.command(M.MAV_CMD_INJECT_FAILURE, GYRO, M.FAILURE_TYPE_OK, 0)
            t_ok = d.t
        before = d.vehicle.controller.measured_angles
        d.run(0.01)
        if d.vehicle.controller.measured_angles != before:
            switched.append(round(d.t - t0, 2))
        peak = max(peak, _tilt_deg(d))
    texts = _texts_since(d, n)
    print(f"switched at {switched} s after the injection; peak tilt {peak:.1f} deg, z {d.true_position[2]:.2f} m")
    assert len(switched) == 2 and 0.49 <= switched[0] <= 0.52, switched            # declared STALE at 0.5 s
    assert t_ok - t0 + GYRO_PROBATION_S <= switched[1] <= t_ok - t0 + GYRO_PROBATION_S + 0.05, switched
    assert texts.count(MEASURED_GAINS) == 1 and texts.count(FILTERED_GAINS) == 1, texts
    assert texts.count(GYRO_FAILED) == 1 and texts.count(GYRO_NOISY) == 0, texts
    assert not d.vehicle.controller.measured_angles
    assert d.vehicle.armed and d.vehicle.mode == Mode.LOITER and d.vehicle.failsafe_events == [], texts
    assert abs(d.true_position[2] - 10.0) < 1.0 and 10.0 < peak < 20.0, peak


def test_outer_gains_must_fly_the_measured_angles_gains_too():
    """A controller built with the measured angles' EKF-LQR (TUNING_3, QP_CTRL 1) checks an outer
    gain change against both loops' cascades (`ControllerAssembly.gain_refusal`): QP_VEL_P 30
    keeps QP_TUNING 3's EKF-LQR stable but not QP_TUNING 1's, so it is refused (it would not fly
    after a gyro failure); 12 is accepted. The LMI vehicle of TUNING_3 (its measured angles' loop
QP_TUNING 1's LMI, stable with both) takes 30."""
    from autopilot.parameters import ParameterRegistry
    from autopilot.vehicle.vehicle import Vehicle
    vehicle = Vehicle(ParameterRegistry(overrides={**TUNING_3, "QP_CTRL": 1}))
    assert vehicle.controller.fc is not None and vehicle.controller._measured is not None
    refused = vehicle.params.set("QP_VEL_P", 30.0)
    assert not refused.ok and "cascade unstable with k_p1 30" in refused.message, refused
    assert vehicle.params.set("QP_VEL_P", 12.0).ok
    lmi = Vehicle(ParameterRegistry(overrides=TUNING_3))
    assert lmi.controller._measured is not None and lmi.params.set("QP_VEL_P", 30.0).ok
