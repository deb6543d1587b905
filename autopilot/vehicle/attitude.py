"""The angles the inner loop flies on (QP_ATT_SRC; not in the paper; docs/fault_tilt.md).

QP_ATT_SRC 0 (default): the plant's measured angles as they come (the paper's measurement,
white noise of 0.34 deg std). QP_ATT_SRC 1: the complementary filter of the 1 kHz gyro and
those angles (`autopilot.estimation.attitude_filter`, crossover time constant QP_ATT_TAU),
written into every sample before the cascade answers it, as the navigation room writes the
estimate's position. The filter's step k uses the gyro of step k - 1 (F1). Two kinds of host
give it:

* one process (`attach_imu`: `gcs_tools.standalone.make_simulation`): the array the plant's
  sensor model writes each step before the vehicle answers it; the filter keeps its gyro after
  answering, for the next step (`attitude_filter_step`).
* the split shells (`expect_imu_before`: `autopilot.shells.vehicle_shell`, when the plant
  offers sensors): before answering SAMPLE(k) the shell writes the raw sensors of SENSORS(k - 1)
  into `before` (`autopilot.shells.imu_feed`; the plant publishes SENSORS(k - 1) before
  SAMPLE(k), so in lockstep it is there) and says whether it did (`offer`); the filter keeps
  that gyro first, then filters step k (`attitude_filter_step_after`):
  the same operations in the same order, so both hosts fly the same trajectory to the bit.
  The shell never waits for it: a step whose SENSORS(k - 1) is not there holds the gyro kept
  before (counted in `gyro_held`, said once); after HOLD_STEPS such steps in a row the filter
  restarts on the measured angles, as on an invalid gyro, until a gyro comes again.

A gyro the vehicle's sensor checks declare failed ("Gyro #0 fail": not current, or stale, as
`SensorReadings.healthy` says at each boundary; `Vehicle.poll` tells `gyro_health` after the
boundary's SENSORS in either host, so at the same step in both) is not filtered: the measured
angles pass as they come (QP_ATT_SRC 0's), said once (GYRO_FAILED); healthy again for
GYRO_PROBATION_S, the filter restarts on the measured angles. A gyro the navigation EKF judges
noisy (GARBAGE) is still filtered, the filter leaning on the measured angles by the gyro's own
scatter (`autopilot.estimation.attitude_filter`, (F3)), said once an episode (GYRO_NOISY): the
same loop, no gain switch, and the filter back on QP_ATT_TAU within ~0.1 s of the gyro's noise
ending (issue 22). While the measured angles are
flown on QP_ATT_SRC 1 (`measured`), an EKF-LQR made for the filtered ones flies gains made for
the measured ones (`autopilot.vehicle.controller_assembly.ControllerAssembly.fly_measured_angles`).

A vehicle with neither (a plant without sensors, ``sitl up --no-sensors``) flies the measured
angles on QP_ATT_SRC 1, as QP_NAV_SRC 1 flies the plant's exact position there ("else 0"), and
says so when it arms (`on_arm`: a WARNING STATUSTEXT), so that QP_ATT_SRC 1 can be a default
(issue 22's vehicle, QP_TUNING 3): a default has to arm on every plant, as PX4's do.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from autopilot import parameters as P
from autopilot.estimation.attitude_filter import AttitudeFilter, attitude_filter_step_after
from quadwire.compiled import bound
from quadwire.signals import RAW_SENSOR_FIELDS, SENSOR_FIELDS

__all__ = ["AttitudeSource", "GYRO_FAILED", "GYRO_NOISY", "GYRO_NOISY_S", "GYRO_PROBATION_S", "HOLD_STEPS", "NO_GYRO"]

NO_GYRO = "QP_ATT_SRC 1: no gyro, flying measured angles"
"""What the vehicle says when it arms on QP_ATT_SRC 1 without a gyro (the plant has no sensors)."""

GYRO_FAILED = "Attitude filter: gyro failed, measured angles"
"""What the vehicle says (WARNING, once a failure) when QP_ATT_SRC 1 drops to the measured angles
because the vehicle's sensor checks declare the gyro failed (`AttitudeSource.gyro_health`)."""

GYRO_NOISY = "Attitude filter: gyro noisy, leaning on angles"
"""What it says (WARNING, once an episode: the verdict held GYRO_NOISY_S, then quiet for
GYRO_PROBATION_S ends it) when the navigation EKF judges the gyro noisy (a GARBAGE gyro:
`autopilot.estimation.ekf._imu_sigma`) and the filter leans on the measured angles (F3)."""

GYRO_NOISY_S = 0.2
"""The EKF's verdict "noisy" is said (GYRO_NOISY), and keeps a failed gyro in its probation, once
it has held this long [s] (boundaries in a row): a single window's verdict at a gyro's return
from STUCK, or after a GARBAGE cleared, is not a noisy gyro. The filter leans (F3) from the
first window of the verdict: a lean on a clean gyro changes nothing (its scatter is the sensor's
noise, the gain stays Ts / tau_c)."""

GYRO_PROBATION_S = 1.0
"""A gyro declared failed is filtered again once declared healthy this long [s] (boundaries in a
row; as the EKF's IMU_PROBATION_S), so a check that flickers during a fault does not hand the
filter a bad gyro between its flags."""

HOLD_STEPS = 10
"""Split shells: most steps in a row the filter predicts on the gyro kept before when the raw
sensors of the step before are not there (10 ms: a boundary); then it restarts on the measured
angles until a gyro comes again."""


class AttitudeSource:
    """QP_ATT_SRC's choice and the filter it runs.

    Parameters
    ----------
    params : ParameterRegistry
    Ts : float
        Step [s].
    tell : callable, optional
        ``tell(text)``: say something to the operator (the vehicle's STATUSTEXT, WARNING).
    """

    def __init__(self, params, Ts: float = 1e-3, tell: Callable[[str], None] | None = None):
        self.params = params
        self.Ts = Ts
        self.tell = tell
        self.filter = AttitudeFilter(params[P.QP_ATT_TAU], Ts)
        self.imu: np.ndarray | None = None
        """One process: the raw sensors of the current step (RAW_SENSOR_FIELDS), written by the
        host before each answer (None: not this kind of host)."""
        self.imu_before = False
        """Split shells: the host offers the raw sensors of the step before each answer (`offer`)."""
        self.before = np.zeros(len(RAW_SENSOR_FIELDS))
        """Split shells: the raw sensors of the step before the next sample (RAW_SENSOR_FIELDS),
        written by the host before it says so (`offer`)."""
        self._have = False
        self._owed = False
        """The last step filtered owes its gyro to the next one (split: kept at the next step)."""
        self._held_run = 0
        self.gyro_held = 0
        """Split shells: steps answered without the raw sensors of the step before (the gyro
        kept before predicted on)."""
        self.gyro_restarts = 0
        """Split shells: restarts on the measured angles after HOLD_STEPS held steps in a row."""
        self.gyro_failed = False
        """The vehicle's sensor checks declare the gyro failed (`gyro_health`): the measured
        angles are flown as they come."""
        self._healthy_since: float | None = None
        self._noisy_since: float | None = None
        self._quiet_since: float | None = None
        self._told_noisy = False
        self._step_after = self._bound()
        self._src_filter = params.get_int(P.QP_ATT_SRC) == 1
        """QP_ATT_SRC is 1 (kept by `_param_changed`: `active` is asked ~7 times a boundary)."""
        params.on_change(self._param_changed)

    def _bound(self):
        """`attitude_filter_step_after` on this filter's memory and `before`, through its entry
        point (`quadwire.compiled.bound`: the samples are float64 arrays of SENSOR_FIELDS)."""
        return bound(attitude_filter_step_after, self.filter.memory,
                     then=(np.zeros(len(SENSOR_FIELDS)), self.before, True))

    def _param_changed(self, name: str, value: float) -> None:
        if name == P.QP_ATT_TAU:
            self.filter = AttitudeFilter(float(value), self.Ts)
            self._step_after = self._bound()
            self._owed = False
        elif name == P.QP_ATT_SRC:
            self._src_filter = int(value) == 1
            self._restart()   # the gyro kept before the restart is not the one after it

    def attach_imu(self, raw: np.ndarray) -> None:
        """The host's array of each step's raw sensors (`sitl.sensors.SensorModel.raw`)."""
        self.imu = raw

    def expect_imu_before(self, offered: bool = True) -> None:
        """The host offers, before each sample, the raw sensors of the step before (`offer`)."""
        self.imu_before = offered

    @property
    def active(self) -> bool:
        """QP_ATT_SRC 1 with a 1 kHz IMU (attached or offered)."""
        return (self.imu is not None or self.imu_before) and self._src_filter

    @property
    def leaning(self) -> bool:
        """The filter runs and leans on the measured angles (a gyro judged noisy, `gyro_health`):
        the inner loop then flies its lean mode (`ControllerAssembly.fly_leaning`)."""
        return self.active and not self.gyro_failed and self.filter.lean

    @property
    def measured(self) -> bool:
        """QP_ATT_SRC 1 flies the measured angles now: without a 1 kHz gyro (`on_arm` says so), or
        with the gyro declared failed (`gyro_health`). QP_ATT_SRC 0: False (not the filter's
        fallback: the parameter's choice)."""
        return self._src_filter and (not self.active or self.gyro_failed)

    def prearm_failures(self) -> list[str]:
        """Why QP_ATT_SRC forbids arming: never (without a 1 kHz gyro QP_ATT_SRC 1 flies the
        measured angles, said at arming: `on_arm`)."""
        return []

    def on_arm(self) -> None:
        """At arming: QP_ATT_SRC 1 without a 1 kHz gyro says that the measured angles are flown."""
        if self.params.get_int(P.QP_ATT_SRC) == 1 and not self.active and self.tell is not None:
            self.tell(NO_GYRO)

    def offer(self, have: bool) -> None:
        """Split shells, before the vehicle answers a sample: whether `before` holds the raw
        sensors of the step before it (checked by the shell: `autopilot.shells.imu_feed`)."""
        self._have = have

    def gyro_health(self, healthy: bool, t: float, noisy: bool = False) -> None:
        """At each boundary (`Vehicle.poll`, after the boundary's SENSORS in either host, so the
        same steps in both): whether the vehicle's sensor checks call the gyro healthy at time t
        [s] (`SensorReadings.healthy`: current and not stale, the rule of "Gyro #0 fail") and
        whether the navigation EKF judges it noisy (`noisy`: a GARBAGE gyro, the SYS_STATUS bit
        `Navigation.imu_noisy_bits` clears). Declared failed, the filter stops and the measured
        angles pass as they come (QP_ATT_SRC 0's angles), said once (GYRO_FAILED); healthy and
        quiet again for GYRO_PROBATION_S, the filter restarts on the measured angles, and the loops
        of MEASURED_ANGLES_TUNING fly in between (`ControllerAssembly.fly_measured_angles`).

        Judged noisy, the filter keeps running and leans on the measured angles while the gyro's
        own step-to-step scatter says it is noisy (`attitude_filter`'s (F3): tau_c* = sigma_angle /
        sigma_gyro, 12 ms for GARBAGE's 0.5 rad/s against the angles' 0.34 deg: 0.10 deg of error
        instead of 0.45 deg on QP_ATT_TAU's crossover), said once an episode (GYRO_NOISY). The
        scatter falls within ~0.1 s of the noise's end, the gain with it, so the filter is back on
        QP_ATT_TAU while the EKF's low-passed verdict still says noisy (~0.3-0.4 s), with no gain
        switch and no probation. Before (session 19), a noisy gyro was a failed one: QP_TUNING 1's
        loop on the measured angles for the verdict plus GYRO_PROBATION_S, as rough in the 3 s after
        PX4's GARBAGE as QP_TUNING 1's hover (seed 0, LMI: SCALED_IMU std 66 / 93 / 16.6 mrad/s
        against PX4's 2 x healthy 41.5 / 64.6 / 3.6); leaning: 34.8 / 31.8 / 2.2 (EKF-LQR 29.2 /
        34.6 / 4.0 against 41.4 / 68.2 / 4.8). Filtering on QP_ATT_TAU's crossover (session 17) the
        0.45 deg of low-passed noise shook TUNING_3 until the EKF called the gyro healthy again."""
        if not noisy:
            self._noisy_since = None
        elif self._noisy_since is None:
            self._noisy_since = t
        held = noisy and t - self._noisy_since >= GYRO_NOISY_S - 1e-9
        if healthy and not self.gyro_failed:
            # a noisy gyro is filtered on, the filter leaning on the measured angles (F3)
            self.filter.lean = noisy
            if noisy:
                self._quiet_since = None
            elif self._quiet_since is None:
                self._quiet_since = t
            if held and not self._told_noisy:
                self._told_noisy = True
                if self.tell is not None:
                    self.tell(GYRO_NOISY)
            elif self._told_noisy and not noisy and t - self._quiet_since >= GYRO_PROBATION_S - 1e-9:
                self._told_noisy = False
            return
        noisy = held
        if not healthy or noisy:
            self._healthy_since = None
            if not self.gyro_failed:
                self.gyro_failed = True
                self.filter.lean = False
                if self.tell is not None:
                    self.tell(GYRO_FAILED)
            return
        if not self.gyro_failed:
            return
        if self._healthy_since is None:
            self._healthy_since = t
        if t - self._healthy_since >= GYRO_PROBATION_S:
            self.gyro_failed = False
            self._healthy_since = None
            self._restart()

    def _restart(self) -> None:
        """The filter restarts on the next step's measured angles (its state cleared)."""
        self.filter.reset()
        self._owed = False   # the first step after the restart keeps no gyro (split), as one process

    def on_ground(self) -> None:
        """At touchdown (`Landing`: the first boundary the loops are held on the ground): restart
        the filter on the measured angles. The plant's ground (`sitl.ground`) levels the vehicle at touchdown in
        one step, a rotation the gyro never sees, so the filter kept the tilt of touchdown (and
        of any hop, up to 1.7 deg) for tau_c, and the inner loop pushed the ground to undo it
        (5 N m, QP_TUNING 3). On the ground the measured angles are the attitude."""
        self._restart()

    def apply(self, sample: np.ndarray) -> None:
        """The sample's angles replaced by the filtered ones (one compiled call); unchanged while
        the gyro is declared failed (`gyro_health`)."""
        if self.gyro_failed:
            self._have = False
            return
        if self.imu is not None:
            self.filter.step(sample, self.imu)
            return
        have, self._have = self._have and self._owed, False
        if self._owed and not have:
            self._held(sample)
        else:
            self._held_run = 0
        self._step_after(sample, self.before, have)
        self._owed = True

    def _held(self, sample: np.ndarray) -> None:
        """A step without the raw sensors of the step before: the gyro kept before is held, for
        HOLD_STEPS steps in a row at most, then the filter restarts on the measured angles."""
        self.gyro_held += 1
        self._held_run += 1
        if self.gyro_held == 1 and self.tell is not None:
            self.tell(f"Attitude filter: gyro late at t={sample[0]:.3f} s, held")
        if self._held_run > HOLD_STEPS and self.filter.ready:
            self.filter.reset()
            self.gyro_restarts += 1
