"""A gyro or accelerometer lost, slow or intermittent on the default vehicle (the EKF flies the
outer loops, QP_NAV_SRC 1; the LMI inner loop, QP_CTRL 0), lockstep (`Driver`, seed 0), in a
hover at 10 m and during PX4's square mission, each failure type injected with
MAV_CMD_INJECT_FAILURE.

What PX4 does and what the vehicle does (MAVLINK.md, *Failsafes on estimate loss*):

* OFF, STUCK (found stale after IMU_STALE_S, 0.5 s), INTERMITTENT (off half of every second):
  PX4's sensors module says "Gyro #0 fail:  TIMEOUT!" / "Accel #0 fail:  STALE!" (EMERGENCY)
  and EKF2, which runs on the IMU, stops; the commander finds its local position stale after
  1 s. Here the EKF coasts without the IMU and its estimate is invalid once the IMU has been
  missing 1 s in one outage (LPOS_STALE_S; an intermittent IMU's outage does not end), then
  COM_POS_FS_DELAY (1 s): position and height lost together, "No valid altitude estimate",
  Descend (AUTO.LAND): PX4's blind descent, level, at a thrust below hover. PX4 with its only
  IMU gone has no attitude left; this vehicle's inner loop flies on the paper's measured angles,
  so it still holds itself level on the way down. Landed, it stays armed (the land detector
  needs a vertical velocity), as in the GNSS-and-baro loss.
* SLOW (one sample in ten, 100 Hz): one sample per EKF window is enough; nothing is said, SYS_STATUS
  stays healthy, the hover and the mission fly as healthy (PX4's vehicle_imu reconfigures its
  integrator to the new rate and says nothing).
"""
from __future__ import annotations

import math

import pytest
from mavlink_helpers import Driver, hover
from test_estimate_failsafes import _inject, _run_until_text, _square_mission, _texts_since

from autopilot.mavlink.dialect import Mode
from autopilot.mavlink.dialect import mavlink2 as M
from gcs_tools.fault_delay import TUNING_3

ENABLED = {"SYS_FAILURE_EN": 1, "QP_CTRL": 0}
GYRO, ACCEL = M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_UNIT_SENSOR_ACCEL
OFF, STUCK, SLOW, INTERMITTENT = (M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK, M.FAILURE_TYPE_SLOW,
                                  M.FAILURE_TYPE_INTERMITTENT)
NAME = {GYRO: "Gyro", ACCEL: "Accel"}
BIT = {GYRO: M.MAV_SYS_STATUS_SENSOR_3D_GYRO, ACCEL: M.MAV_SYS_STATUS_SENSOR_3D_ACCEL}
DESCEND_TEXT = "Failsafe activated: switching to Descend"
DESCEND_AT_S = {OFF: 2.0, STUCK: 2.5, INTERMITTENT: 3.0}
"""Injection to Descend [s]: found (OFF at once, STUCK after IMU_STALE_S 0.5 s), missing for
LPOS_STALE_S 1 s (INTERMITTENT: 1 s missing takes 1.5 s of its half-off seconds, plus the window
in which it first drops), then COM_POS_FS_DELAY 1 s."""
WHY = {OFF: "TIMEOUT", STUCK: "STALE", INTERMITTENT: "TIMEOUT"}
LOST = [pytest.param(u, f, id=f"{NAME[u].lower()}-{n}") for u in (GYRO, ACCEL)
        for f, n in ((OFF, "off"), (STUCK, "stuck"), (INTERMITTENT, "intermittent"))]
SLOW_MARK = pytest.mark.slow   # the same code path as a faster case; `pytest -m slow` runs them


def _health(d) -> int:
    return d.of_type("SYS_STATUS")[-1].onboard_control_sensors_health


def _hovering(alt=10.0, params: dict | None = None) -> Driver:
    d = Driver(params={**ENABLED, **(params or {})})
    hover(d, alt)
    d.run(3.0)
    return d


def _lost_then_descend(d, unit, ftype) -> float:
    """Inject; the sensor's failure text and the Descend at their times; returns the time of
    the Descend after the injection [s]."""
    n = len(d.out)
    _inject(d, unit, ftype)
    t = _run_until_text(d, DESCEND_TEXT, 5.0)
    assert t == pytest.approx(DESCEND_AT_S[ftype], abs=0.06)
    texts = _texts_since(d, n)
    failed = f"{NAME[unit]} #0 fail:  {WHY[ftype]}!"
    assert texts.index(failed) < texts.index("No valid altitude estimate") < texts.index(DESCEND_TEXT), texts
    assert d.vehicle.mode == Mode.LAND and d.vehicle.commander.failsafes.estimate.events == ["height_lost"]
    assert d.vehicle.system_status == M.MAV_STATE_CRITICAL
    assert not _health(d) & BIT[unit]            # unhealthy for the whole outage (INTERMITTENT too)
    return t


LOST_TUNING_3 = [pytest.param(GYRO, f, id=f"gyro-{n}-tuning_3", marks=SLOW_MARK)
                 for f, n in ((OFF, "off"), (STUCK, "stuck"), (INTERMITTENT, "intermittent"))]
"""Issue 22's vehicle (TUNING_3: QP_TUNING 3 on the filtered angles, MPC_Z_P 5) with its gyro lost:
the filter drops to the measured angles and its LMI loop to QP_TUNING 1's gains
(`controller_assembly.MEASURED_ANGLES_TUNING`). On QP_TUNING 3's own LMI gains the measured
angles' torque noise (0.69 N m RMS against 0.43) saturated the rotors, which rectified the blind
descent's thrust (4.85-4.88 N realised of 4.755): 19.3 s to the ground after the Descend (OFF,
seed 0; 21-25 s from the injection), not within the 15 s. All slow: TUNING_3 is the default
vehicle since session 20 (tests/autopilot/test_parameters.py holds it), so the default cases ({})
fly it."""


@pytest.mark.parametrize("unit, ftype, params", [pytest.param(*p.values, {}, id=p.id, marks=p.marks) for p in LOST]
                         + [pytest.param(*p.values, TUNING_3, id=p.id, marks=p.marks) for p in LOST_TUNING_3])
def test_imu_lost_in_hover_descends_level_to_the_ground(unit, ftype, params):
    d = _hovering(params=params)
    x0, y0, z0 = d.true_position
    _lost_then_descend(d, unit, ftype)
    z_peak = d.true_position[2]
    t = d.run_until(lambda: d.true_position[2] < 0.02, 15.0)
    x, y, _ = d.true_position
    # Measured (seed 0): down 5.8-10.3 s after the Descend (the blind descent's thrust is 0.3 m/s^2
    # short of hover), 0.1-4.4 m from where it hovered (it flew on an estimate that coasted
    # without its IMU until the Descend); limits ~1.5x.
    print(f"{NAME[unit]} {ftype}: on the ground {t:.1f} s after the Descend, {math.hypot(x - x0, y - y0):.2f} m away")
    # TUNING_3, STUCK: the 0.5 s before "STALE" and the 2 s to the Descend on the spoilt estimate
    # leave it with 1.7 m/s at the Descend, 15.2 m away (seeds 1-3: 15.8, 19.2, 10.5 m); the
    # default vehicle's seeds 0-3 give 4.4, 23.0, 6.0, 12.7 m: seed 0's 4.4 m is its luck.
    # TUNING_3, OFF: 6.73 m since its navigation output spreads a fix's correction (session 19's
    # drift merge; 1.6 m before): where a blind descent lands is chance, as the seeds above show.
    away = 25.0 if d.vehicle.params.get_int("QP_TUNING") == 3 else 6.5
    assert z_peak < z0 + 0.5 and t < 15.0 and math.hypot(x - x0, y - y0) < away
    d.run(3.0)
    assert d.true_position[2] < 0.02 and d.vehicle.armed and d.vehicle.mode == Mode.LAND


@pytest.mark.parametrize("unit", [GYRO, pytest.param(ACCEL, marks=SLOW_MARK)], ids=["gyro", "accel"])
def test_imu_back_during_the_descent_returns_to_the_hold(unit):
    d = _hovering()
    _lost_then_descend(d, unit, OFF)
    d.run(2.0)
    n = len(d.out)
    _inject(d, unit, M.FAILURE_TYPE_OK)
    # IMU_PROBATION_S (1 s without a gap ends the outage) + the commander's 1 s probation
    t = _run_until_text(d, "Estimate regained: back to AUTO.LOITER", 3.0)
    assert 2.0 <= t < 2.1, _texts_since(d, n)
    assert d.vehicle.mode == Mode.LOITER and _health(d) & BIT[unit]
    z = d.true_position[2]
    d.run(10.0)
    # holds where it came back to (measured: 8.1 m gyro, 6.0 m accel, after 2-5 m of descent)
    assert z > 4.0 and abs(d.true_position[2] - z) < 2.5 and d.vehicle.armed
    assert d.vehicle.commander.failsafes.estimate.events == ["height_lost", "estimate_regained"]


@pytest.mark.parametrize("unit", [GYRO, ACCEL], ids=["gyro", "accel"])
def test_imu_slow_in_hover_is_ridden_through_silently(unit):
    d = _hovering()
    p0 = d.true_position
    n = len(d.out)
    _inject(d, unit, SLOW)
    worst = 0.0
    for _ in range(200):                                    # 20 s
        d.run(0.1)
        worst = max(worst, math.dist(d.true_position, p0))
    assert worst < 0.3                                      # measured 0.10 m (healthy: the same)
    assert _texts_since(d, n) == [f"Failure: {NAME[unit].lower()} slow at t={d.t - 20.0:.3f} s"]
    assert _health(d) & BIT[unit] and d.vehicle.mode == Mode.LOITER
    assert d.vehicle.failsafe_events == []


MISSION_LOST = [p if p.id.endswith("off") else pytest.param(*p.values, id=p.id, marks=SLOW_MARK) for p in LOST]
MISSION_LOST_TUNING_3 = [pytest.param(*p.values, TUNING_3, id=f"{p.id}-tuning_3", marks=p.marks) for p in LOST_TUNING_3]
"""TUNING_3 in the mission (issue 22): session 19's switch trial (slow suite, on the switch branch
before f5aa185 was merged into it) failed the intermittent gyro, not on the ground within 15 s of
the Descend: the LMI loop flew QP_TUNING 3's own gains on the measured angles, whose torque noise
the saturating rotors rectify into thrust (the gyro OFF's cause, `MEASURED_ANGLES_TUNING`; seed 0,
that entry removed: on the ground 20.0 s after the Descend, sinking at 1.3-1.4 m/s at the end
against 2.0). Since f5aa185 the LMI loop flies QP_TUNING 1's gains on the measured angles
(`controller_assembly.MEASURED_ANGLES_TUNING`): 6.8 s after the Descend, 21.3 m from the failure
(the default vehicle: 7.2 s, 24.0 m)."""


@pytest.mark.parametrize("unit, ftype, params",
                         [pytest.param(*p.values, {}, id=p.id, marks=p.marks) for p in MISSION_LOST]
                         + MISSION_LOST_TUNING_3)
def test_imu_lost_during_mission_descends_where_it_is(unit, ftype, params):
    d = Driver(params={**ENABLED, **params})
    _square_mission(d)
    x0, y0, _ = d.true_position
    _lost_then_descend(d, unit, ftype)
    t = d.run_until(lambda: d.true_position[2] < 0.02, 15.0)
    x, y, _ = d.true_position
    print(f"on the ground {t:.1f} s after the Descend")
    # Level on the way down, so it keeps much of the 5 m/s it flew the leg with: measured
    # 13-24 m from where the IMU failed (PX4's Descend has no horizontal correction either).
    print(f"{NAME[unit]} {ftype}: down {math.hypot(x - x0, y - y0):.1f} m from the failure")
    assert math.hypot(x - x0, y - y0) < 36.0
    assert 3 not in d.vehicle.reached and d.vehicle.mode == Mode.LAND   # never returned


@pytest.mark.parametrize("unit, ctrl", [pytest.param(GYRO, 0, id="gyro"),
                                        pytest.param(ACCEL, 0, id="accel", marks=SLOW_MARK),
                                        pytest.param(ACCEL, 1, id="accel-ekf_lqr", marks=SLOW_MARK)])
def test_imu_slow_during_mission_finishes_it(unit, ctrl):
    # EKF-LQR's touchdown once flew it off: its accelerometer's one sample in ten caught the
    # ground-contact spike and the EKF took it for 10 ms of acceleration; the slow sensor
    # outputs the mean of its samples now (`sitl.sensors.SLOW_FACTOR`).
    d = Driver(params={**ENABLED, "QP_CTRL": ctrl})
    _square_mission(d)
    _inject(d, unit, SLOW)
    worst = 0.0
    while d.vehicle.armed:
        d.run(0.1)
        worst = max(worst, math.dist(d.true_position, d.vehicle.position))
        assert d.t < 120.0
    assert d.vehicle.reached == [0, 1, 2, 3] and math.hypot(*d.true_position[:2]) < 1.0
    assert worst < 0.3                                      # the estimate's error; measured 0.09-0.14 m
    assert d.vehicle.failsafe_events == []


# -- SYS_STATUS tells the truth about a noisy IMU ------------------------------------------------

GARBAGE_CASES = [pytest.param(u, n, {}, id=f"{ni}-{ui}", marks=SLOW_MARK if n == 0 else ())
                 for n, ni in ((1, "ekf"), (0, "exact")) for u, ui in ((GYRO, "gyro"), (ACCEL, "accel"))]
GARBAGE_CASES.append(pytest.param(GYRO, 1, TUNING_3, id="ekf-gyro-tuning_3", marks=SLOW_MARK))   # = ekf-gyro


@pytest.mark.parametrize("unit, nav_src, params", GARBAGE_CASES)
def test_a_garbage_imu_is_unhealthy_in_sys_status_while_it_lasts(unit, nav_src, params):
    """PX4 clears the health bit of an IMU its checks flag; here the EKF's IMU noise check
    (`ekf._imu_sigma`, which runs whatever the vehicle flies on) judges the GARBAGE one noisy.
    TUNING_3: the attitude filter flew the garbage gyro (0.45 deg of low-passed angle noise), its
    stiff loops shook the vehicle, and the check, which tells white junk from motion, called the
    gyro healthy again within the 3 s; session 19 dropped to the measured angles while the EKF
    judged its gyro noisy; now (issue 22) the filter leans on the measured angles by the gyro's
    scatter (`attitude_filter` (F3), 0.10 deg of error) and the check keeps the gyro unhealthy."""
    d = Driver(params={**ENABLED, "QP_NAV_SRC": nav_src, **params})
    hover(d, 10.0)
    other = BIT[ACCEL if unit == GYRO else GYRO]
    assert _health(d) & BIT[unit] and _health(d) & other
    _inject(d, unit, M.FAILURE_TYPE_GARBAGE)
    t = d.run_until(lambda: not _health(d) & BIT[unit], 2.0)
    assert t <= 1.1 and _health(d) & other                  # SYS_STATUS at 1 Hz; judged within windows
    for _ in range(30):
        d.run(0.1)
        assert not _health(d) & BIT[unit]                   # for as long as it lasts
    _inject(d, unit, M.FAILURE_TYPE_OK)
    assert d.run_until(lambda: _health(d) & BIT[unit], 2.0) <= 1.1
    assert d.vehicle.failsafe_events == []


@pytest.mark.parametrize("ctrl", [0, 1], ids=["lmi", "ekf_lqr"])
def test_a_touchdown_is_not_an_unhealthy_imu(ctrl):
    """The ground's jolts at touchdown look like white noise to the EKF's window-to-window IMU
    check (it widens its process noise for them, which is right), but they are not a fault of the
    IMU: SYS_STATUS keeps both IMU bits healthy through a landing (PX4's health checks do not
    clear them at a touchdown). Found in the recorded wire session: 0.8 s of accel unhealthy."""
    d = Driver(params={"QP_CTRL": ctrl})
    hover(d, 5.0)
    d.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    judged, reported = 0, 0
    while d.vehicle.status.armed:
        d.run(0.01)
        assert d.t < 60.0
        judged += int(d.vehicle.navigation.ekf.st["imu_noisy"]) != 0
        reported += d.vehicle.navigation.imu_noisy_bits() != 0
    print(f"QP_CTRL {ctrl}: judged noisy {judged * 10} ms, reported {reported * 10} ms")
    assert reported == 0 and _health(d) & BIT[GYRO] and _health(d) & BIT[ACCEL]
