"""A complementary attitude filter of the 1 kHz gyro and the measured angles (not in the paper).

The paper's inner loop (6)-(7) measures the Euler angles with white noise (0.34 deg std,
scenario 1). A real vehicle's attitude estimate is gyro-integrated and far less noisy at high
frequency; issue 22's fault-estimator speed is bounded by that noise (docs/fault_tilt.md). This
filter gives the vehicle such an estimate from what the plant measures: the gyro (body rates,
bias and white noise, `sitl.sensors`) and the paper's noisy angles, one compiled step a sample:

    e_k^-  = e_{k-1} + Ts W(e_{k-1})^-1 omega_{k-1}                                   (F1)
    e_k    = e_k^- + g (y_k - e_k^-),   g = Ts / tau_c                                (F2)

e the filtered ZYX angles (phi, theta, psi) [rad], omega_{k-1} the gyro reading of the step
before (body FLU [rad/s]; the newest one a step's answer may use, as the plant integrates
x_k = x_{k-1} + Ts xdot_{k-1} by forward Euler), W^-1 the ZYX kinematics (body rates -> Euler
rates, the inverse of `sitl.sensors._gyro`'s map), y_k the measured angles, tau_c [s] the
crossover time constant. The angles' white noise sigma leaves e with the low-passed part,
std sigma sqrt(g / (2 - g)) (0.024 deg at tau_c 0.1 s), above the crossover the gyro's:
its white noise integrates to 1.2e-5 rad over 0.1 s, its bias b to a static offset b tau_c
(0.03 deg at the turn-on bias's 1 sigma). A gyro that is not valid (its R_VALID bit clear)
restarts the filter on the measured angles.

A gyro the navigation EKF judges noisy (a GARBAGE gyro: `lean`, set by the vehicle,
`autopilot.vehicle.attitude.AttitudeSource.gyro_health`) is still filtered, on the gain that
is optimal for its noise:

    g* = Ts sigma_gyro / sigma_angle,   tau_c* = Ts / g* = sigma_angle / sigma_gyro     (F3)
    sigma_gyro^2 = s_k / 6,   s_k = s_{k-1} + a (|omega_k - omega_{k-1}|^2 - s_{k-1})

within [Ts / tau_c, LEAN_GAIN_MAX]. For white gyro noise sigma_gyro (per sample) and white angle
noise sigma_angle, (F1)-(F2)'s error variance is, for g << 1, P = Ts^2 sigma_gyro^2 / (2 g) +
g sigma_angle^2 / 2 (the gyro's noise integrated and forgotten at rate g, the angles' let through
by g); dP/dg = 0 gives g*, and P* = Ts sigma_gyro sigma_angle. GARBAGE (0.5 rad/s a sample,
`sitl.sensors.GARBAGE_SCALE`) against the paper's 0.34 deg: tau_c* = 11.9 ms, 0.10 deg of error
(on tau_c 0.5 s: 0.45 deg, below 0.3 Hz). sigma_gyro is the gyro's own scatter: two white
samples differ by 2 sigma^2 an axis, 6 sigma^2 over three (the EKF's window metric, of the same
form, is low-passed over ~0.2 s, and its verdict clears ~0.3-0.4 s after the noise ends), a =
SCATTER_ALPHA: the noise's end is seen within ~0.1 s, when the clean gyro's scatter (its 0.9
mrad/s of white noise, the motion's change in a step) puts the gain back on Ts / tau_c. The
scatter is kept on every valid gyro and read only while `lean`, so a flight never judged noisy
flies (F1)-(F2) to the bit.

A host that has step k's raw sensors when it answers step k (one process) filters k, then keeps
that gyro (`attitude_filter_step`); one that has only step k - 1's then (the split shells:
SENSORS(k - 1) comes before SAMPLE(k), SENSORS(k) after it) keeps the gyro of k - 1, then
filters k (`attitude_filter_step_after`): the same operations in the same order over a run,
so the same estimates to the bit.

Pure: no clock, no transport. The vehicle runs it (`autopilot.vehicle.attitude`) with QP_ATT_SRC 1.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from quadwire.airframe import PAPER_ANGLE_NOISE_VAR
from quadwire.signals import R_GYRO, R_VALID, S_ANGLES, S_T, VALID_GYRO

__all__ = ["AttitudeFilter", "attitude_filter_step", "attitude_filter_step_after", "filtered_noise_std",
           "FILTER_MEMORY", "new_filter_memory"]

FILTER_MEMORY = np.dtype([
    ("est", np.float64, (3,)),   # e_k: the filtered angles (phi, theta, psi) [rad]
    ("gyro", np.float64, (3,)),  # omega_{k-1}: the gyro kept for the next step's (F1), body FLU [rad/s]
    ("ready", np.bool_),         # a valid gyro is kept (False: the next step restarts on the measured angles)
    ("gain", np.float64),        # g = Ts / tau_c of (F2)
    ("Ts", np.float64),          # step [s]
    ("lean", np.bool_),          # a gyro judged noisy: the gain follows its scatter (`_lean_gain`)
    ("scatter", np.float64),     # the gyro's step-to-step change |omega_k - omega_{k-1}|^2, low-passed
    ("sigma_angle", np.float64),  # the measured angles' white noise std [rad]
    ("t_last", np.float64),      # the time of the last sample filtered [s] (`_missed`)
], align=True)
"""The filter's memory, one record (a one-element array; `new_filter_memory`), read by name in
the kernels (`m.est`: a record field compiles to the flat array's constant-offset load)."""


def new_filter_memory(tau_c: float, Ts: float) -> np.ndarray:
    """A one-record FILTER_MEMORY array of crossover tau_c [s] and step Ts [s], no gyro kept yet."""
    memory = np.zeros(1, FILTER_MEMORY)
    m = memory[0]
    m["gain"], m["Ts"] = Ts / tau_c, Ts
    m["sigma_angle"] = SIGMA_ANGLE
    return memory


SIGMA_ANGLE = math.sqrt(PAPER_ANGLE_NOISE_VAR)
"""The measured angles' white noise std [rad] (the paper's scenario 1: 0.34 deg)."""
SCATTER_ALPHA = 0.1
"""Low-pass gain a step of the gyro's scatter (F3) (`_keep_gyro`): ~10 steps, ~60 degrees of
freedom (18 % on the noise's power), down by e^-5 50 ms after the noise ends."""
LEAN_GAIN_MAX = 0.1
"""Most gain (F2) a noisy gyro gives (tau_c* at least 10 steps): a gyro 8.5 times GARBAGE's is
not trusted more than this."""


@numba.njit(cache=True)
def _lean_gain(m):
    """(F3): (F2)'s gain while the gyro is judged noisy, g* = Ts sigma_gyro / sigma_angle with
    sigma_gyro^2 = scatter / 6, within [the gain of tau_c, LEAN_GAIN_MAX]."""
    g = m.Ts * math.sqrt(m.scatter / 6.0) / m.sigma_angle
    return min(max(g, m.gain), LEAN_GAIN_MAX)


MAX_MISSED_STEPS = 2000
"""Most missed steps the filter predicts through (`_missed`): 2 s of samples, as the inner
loops' estimators (`autopilot.control.inner_loop.MAX_CATCH_UP_STEPS`); a longer gap is taken
as none."""


@numba.njit(cache=True)
def _missed(t, t_last, Ts):
    """Samples missed between the last one filtered (time t_last [s]) and this one (t [s]): 0 in
    every flight that answers each step (one process, lockstep); a real-time autopilot behind its
    plant answers the newest sample and its times jump. `autopilot.control.inner_loop.missed_steps`'s
    rule (that room is not this one's to import): round((t - t_last) / Ts) - 1, 0 for NaN, a
    repeat, time going back or a gap past MAX_MISSED_STEPS."""
    gap = (t - t_last) / Ts
    if not gap > 1.5:
        return 0
    n = int(gap + 0.5) - 1
    return n if n <= MAX_MISSED_STEPS else 0


@numba.njit(cache=True)
def _predict_correct(m, sample):
    """(F1)-(F2) on the filter's memory (its record m), the result written into `sample`'s angles.

    Steps missed since the last sample filtered (`_missed`, from the samples' times) are predicted
    through on the gyro kept, (F1) once a step, and (F2) corrects with the gain of the steps
    elapsed, 1 - (1 - g)^(n + 1): the crossover stays tau_c of simulation time. (One (F1) step an
    answer followed a 25th of a rotation answered every 25th step, and ran degrees behind it.)"""
    est = m.est
    t = sample[S_T]
    if m.ready:
        gyro = m.gyro
        p, q, r = gyro[0], gyro[1], gyro[2]
        Ts = m.Ts
        g = _lean_gain(m) if m.lean else m.gain
        n = _missed(t, m.t_last, Ts)
        for _ in range(n + 1):
            phi, theta = est[0], est[1]
            sphi, cphi = math.sin(phi), math.cos(phi)
            cth = math.cos(theta)
            s_qr = q * sphi + r * cphi
            est[0] += Ts * (p + s_qr * math.sin(theta) / cth)
            est[1] += Ts * (q * cphi - r * sphi)
            est[2] += Ts * s_qr / cth
        if n:
            g = 1.0 - (1.0 - g) ** (n + 1)
        for i in range(3):
            est[i] += g * (sample[S_ANGLES + i] - est[i])
    else:
        for i in range(3):
            est[i] = sample[S_ANGLES + i]
    m.t_last = t
    for i in range(3):
        sample[S_ANGLES + i] = est[i]


@numba.njit(cache=True)
def _keep_gyro(m, raw):
    """The gyro of `raw` kept for the next step's (F1), or the filter restarted if it is not valid."""
    if int(raw[R_VALID]) & VALID_GYRO:
        gyro = m.gyro
        if m.ready:
            d2 = 0.0
            for i in range(3):
                d = raw[R_GYRO + i] - gyro[i]
                d2 += d * d
            m.scatter += SCATTER_ALPHA * (d2 - m.scatter)
        for i in range(3):
            gyro[i] = raw[R_GYRO + i]
        m.ready = True
    else:
        m.ready = False


@numba.njit(cache=True)
def attitude_filter_step(memory, sample, raw):
    """(F1)-(F2) for one sample (`memory`: a one-record FILTER_MEMORY array): the angles of
    `sample` (SENSOR_FIELDS) replaced in place by the filtered ones; `raw` the plant's raw
    sensors of the step (RAW_SENSOR_FIELDS), its gyro kept for the next step. Before the first
    valid gyro reading the angles pass unchanged. The host that has each step's raw sensors
    when it answers that step (one process)."""
    m = memory[0]
    _predict_correct(m, sample)
    _keep_gyro(m, raw)


@numba.njit(cache=True)
def attitude_filter_step_after(memory, sample, raw_before, have):
    """The same filter for a host that has, when it answers step k, the raw sensors of step
    k - 1 only (`raw_before`; the split shells): their gyro kept first (`have`; False: not
    there, the gyro kept before and its validity stay), then (F1)-(F2) for `sample`. Over a run
    this is `attitude_filter_step`'s sequence of operations (keep k - 1, filter k, keep k, ...)
    shifted by half a step: the same estimates, to the bit, when every step's raw sensors come."""
    m = memory[0]
    if have:
        _keep_gyro(m, raw_before)
    _predict_correct(m, sample)


def filtered_noise_std(sigma: float, tau_c: float, Ts: float = 1e-3) -> float:
    """Std of white angle noise `sigma` after (F2) with g = Ts / tau_c: sigma sqrt(g / (2 - g))."""
    g = Ts / tau_c
    return float(sigma * math.sqrt(g / (2.0 - g)))


class AttitudeFilter:
    """(F1)-(F2) with its memory (`attitude_filter_step`).

    Parameters
    ----------
    tau_c : float
        Crossover time constant [s] (> Ts): below 1 / tau_c the measured angles, above it the gyro.
    Ts : float
        Step [s].
    """

    def __init__(self, tau_c: float = 0.5, Ts: float = 1e-3):
        if not tau_c > Ts:
            raise ValueError(f"tau_c {tau_c} s must exceed the step {Ts} s")
        self.memory = new_filter_memory(tau_c, Ts)

    @property
    def memory(self) -> np.ndarray:
        """The filter's memory, one FILTER_MEMORY record."""
        return self._memory

    @memory.setter
    def memory(self, memory: np.ndarray) -> None:
        # the fields read at every boundary as views of it, made once: a field of the record
        # (memory[0]["ready"]) costs ~5x a view's element
        self._memory = memory
        self._ready, self._lean, self._est = memory["ready"], memory["lean"], memory["est"][0]

    @property
    def ready(self) -> bool:
        """A valid gyro is kept: the next step predicts on it (False: it restarts on the measured angles)."""
        return bool(self._ready[0])

    @property
    def estimate(self) -> np.ndarray:
        """The filtered angles (phi, theta, psi) [rad] of the last step."""
        return self._est

    @property
    def lean(self) -> bool:
        """The filter leans on the measured angles (a gyro judged noisy: `AttitudeSource.gyro_health`)."""
        return bool(self._lean[0])

    @lean.setter
    def lean(self, on: bool) -> None:
        self._lean[0] = on

    def reset(self) -> None:
        """Start again on the next measured angles."""
        self._ready[0] = False

    def step(self, sample: np.ndarray, raw: np.ndarray) -> None:
        """The sample's angles replaced by the filtered ones (`attitude_filter_step`)."""
        attitude_filter_step(self.memory, sample, raw)

    def step_after(self, sample: np.ndarray, raw_before: np.ndarray, have: bool) -> None:
        """The same with the raw sensors of the step before (`attitude_filter_step_after`)."""
        attitude_filter_step_after(self.memory, sample, raw_before, have)
