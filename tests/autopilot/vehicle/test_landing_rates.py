"""Issue 22's vehicle lands without the inner loop winding up on the ground (docs/fault_tilt.md sec. 6).

`gcs_tools.fault_delay.TUNING_3` (QP_TUNING 3, QP_ATT_SRC 1, MPC_Z_P 5), lockstep (`Driver`,
seed 0): hover at 5 m, NAV_LAND after `extra` s, flown to 1 s after "Landing detected". From
touchdown (the plant's z first at 0) the peak of ATTITUDE's body rates (the inner loop's
observer estimate, `messages._attitude`) and, from 50 ms after it, of the plant's true body
rates (every step) must stay within 1.5x the default vehicle's (QP_TUNING 1, QP_ATT_SRC 0) in the
same flights, worse of the two, at least + 5 deg/s: the scenario checks' margin for rates (1.5x),
with a floor where the default's is 0. The first 50 ms are the
impact, flown before any detector can know it (the first outer step after the ground stopped
the vehicle): printed, not checked.

Measured (seed 0, extra 2 / 3 s) [deg/s]: ATTITUDE from touchdown, true from 50 ms after it
(the impact's in brackets):

===========  ==========================  ==========================  ==========================
loop         default (QP_TUNING 1)       TUNING_3 before             TUNING_3 now
===========  ==========================  ==========================  ==========================
LMI          37.0 / 23.5, 8.0 / 1.0      94.9 / 93.2, 0.0 / 60.2     0.0 / 0.0, 0.0 / 0.0
             (6.6 / 39.2)                (31.5 / 69.1)               (31.5 / 60.3)
EKF-LQR      24.0 / 12.6, 0.0 / 0.0      50.8 / 20.3, 34.4 / 50.6    0.0 / 0.0, 0.0 / 0.0
             (0.9 / 1.5)                 (28.2 / 40.6)               (28.2 / 40.6)
===========  ==========================  ==========================  ==========================

The commanded torque on the ground (from IMPACT_S to landed, printed, not checked: the rotors at
the thrust floor do not realise it, the true rates stay 0) is not yet the default's: [N m] default
2.49 / 1.59 (LMI), 0.36 / 0.38 (EKF-LQR); TUNING_3 before 8.98 / 9.90, 9.86 / 14.87; now 0.28 /
3.57, 1.06 / 13.92 (the filter restarted at touchdown still integrates the impact's hop, up to
1 deg, and the reset estimator re-converges to it every 10 ms).

Before, the observer integrated the ground's reaction from touchdown until PX4's ground-contact
hysteresis (LNDMC_TRIG_TIME / 3 = 0.33 s) reset it: its pitch-rate estimate ran to -123 deg/s
with the vehicle at rest, its torque to 10 N m, and the vehicle hopped (true 60 deg/s); after the
reset the attitude filter's leftover touchdown tilt (the ground levels the plant in one step,
unseen by the gyro) had the loop push 5 N m against the ground until landed.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from mavlink_helpers import Driver, hover

from autopilot.mavlink.dialect import mavlink2 as M
from gcs_tools.fault_delay import TUNING_3

MARGIN = 1.5
"""The scenario checks' margin on rates (`max_rate` limits: the worst measured times 1.5)."""
DEFAULT_ATT_DEG_S = {0: 37.0, 1: 24.0}
"""The default vehicle's ATTITUDE peak in the same flights, worse of extra 2 and 3 s (LMI, EKF-LQR)."""
DEFAULT_TRUE_DEG_S = {0: 8.0, 1: 0.0}
"""Its true body-rate peak from IMPACT_S after touchdown (LMI, EKF-LQR)."""
FLOOR_DEG_S = 5.0
"""The least margin over the default's figure [deg/s] (its EKF-LQR's true rate on the ground is 0)."""
IMPACT_S = 0.05
"""The impact window after touchdown [s], not checked (see the module docstring): the hop of the
first outer step after the ground stopped the vehicle lasts 20-30 ms in these flights."""


def _limit(default: float) -> float:
    return max(MARGIN * default, default + FLOOR_DEG_S)


def _land(params: dict, extra: float) -> dict:
    d = Driver(params=params)
    hover(d, 5.0)
    d.run(extra)
    n = len(d.out)
    d.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    plant, t_touch, t_landed, true_peak, impact_peak = d.sim.plant, None, None, 0.0, 0.0
    fc, torque_peak = d.vehicle.controller.fc, 0.0
    while t_landed is None or d.t < t_landed + 1.0:
        for _ in range(10):                      # Driver.run's chunk, the plant read every step
            d.sim.run_steps(1)
            if t_touch is None and plant.state[2] <= 0.0:
                t_touch = d.t
            if t_touch is not None:
                w = float(np.max(np.abs(plant.state[9:12])))
                if d.t - t_touch < IMPACT_S:
                    impact_peak = max(impact_peak, w)
                else:
                    true_peak = max(true_peak, w)
                    if d.vehicle.status.flying:
                        torque_peak = max(torque_peak, float(np.max(np.abs(fc.command[1:4]))))
        d.out.extend(m for _link, m in d.sim.poll(d.t_wall))
        if t_landed is None and t_touch is not None and not d.vehicle.status.flying:
            t_landed = d.t
        assert d.t < 60.0, "no landing"
    att = [max(abs(m.rollspeed), abs(m.pitchspeed), abs(m.yawspeed)) for m in d.out[n:]
           if m.get_type() == "ATTITUDE" and m.time_boot_ms * 1e-3 >= t_touch]
    return dict(att=math.degrees(max(att)), true=math.degrees(true_peak), impact=math.degrees(impact_peak),
                torque=torque_peak,
                t_touch=t_touch, t_landed=t_landed, armed=d.vehicle.armed)


@pytest.mark.slow
@pytest.mark.parametrize("extra", [2.0, 3.0])
@pytest.mark.parametrize("ctrl", [0, 1], ids=["lmi", "ekf_lqr"])
def test_tuning_3_lands_within_the_default_vehicles_body_rates(ctrl, extra):
    r = _land({**TUNING_3, "QP_CTRL": ctrl}, extra)
    print(f"ctrl {ctrl} extra {extra}: ATTITUDE {r['att']:.1f} deg/s, true {r['true']:.1f} deg/s "
          f"(impact {r['impact']:.1f}), ground torque {r['torque']:.2f} N m, "
          f"touchdown {r['t_touch']:.3f} s, landed {r['t_landed']:.3f} s")
    assert r["t_landed"] - r["t_touch"] < 1.5, r          # PX4's three states: 1.0-1.1 s
    assert r["att"] < _limit(DEFAULT_ATT_DEG_S[ctrl]), r
    assert r["true"] < _limit(DEFAULT_TRUE_DEG_S[ctrl]), r


def test_the_touchdown_restart_is_the_same_in_both_hosts_to_the_bit():
    """`AttitudeSource.on_ground` at a boundary (step 300) in the two kinds of host (one process,
    split: `test_attitude_gyro_failed._sources`): the next step's angles are the measured ones
    (the restart), the filter follows the gyro again after it, and both hosts give the same
    angles to the bit over the run."""
    from test_attitude_gyro_failed import _host_step, _sources

    from quadwire.signals import R_GYRO, R_VALID, S_ANGLES, VALID_GYRO
    rng = np.random.default_rng(1)
    hosts = _sources()
    raws, angles = [], np.zeros((2, 600))
    for k in range(600):
        raw = np.zeros(len(hosts[0][0].imu))
        raw[R_VALID] = VALID_GYRO
        raw[R_GYRO:R_GYRO + 3] = 0.3 * rng.standard_normal(3)
        raws.append(raw)
        measured = 1e-2 * rng.standard_normal(3)
        for h, (src, _said) in enumerate(hosts):
            if k == 300:
                src.on_ground()
            sample = _host_step(src, k, raws, measured)
            angles[h, k] = sample[S_ANGLES]
            if k == 300:
                assert sample[S_ANGLES] == measured[0], h
            elif k in (299, 301):
                assert sample[S_ANGLES] != measured[0], (h, k)
    np.testing.assert_array_equal(angles[0], angles[1])
