"""The inner attitude loop at 1 kHz: one interface, two implementations.

Both follow the control law (7), u_k = M x_{d,k} - [K, I] z^_k: state feedback on the
estimated attitude and compensation of the estimated actuator fault d^, implemented once
(`control_law`, a compiled kernel both loops' kernels call). They differ in the
estimator: the LMI design's constant-gain observer (6) (`ObserverStateFeedback`), or an
extended Kalman filter (`autopilot.control.ekf_lqr.EkfLqr`).

Each step reads the measured angles from a sensor sample (layout `quadwire.signals`) and writes
the three torques into a caller-owned array, so the 1 kHz path allocates nothing.
"""
from __future__ import annotations

import abc
import math
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from autopilot.control.attitude_model import ANGLE_INDEX, AttitudeModel
from quadwire.airframe import QuadrotorParams
from quadwire.mixing import rotor_speeds, wrench_from_rotor_speeds
from quadwire.signals import S_ANGLES, S_T


@dataclass(frozen=True)
class LinearInnerLoop:
    """An inner loop as a discrete linear system from (y, a_d) to u, for cascade analysis.

    With the controller state s (the estimate z^ of the observer),

        s_{k+1} = Phi s_k + Gam_y y_k + Gam_r a_d,k
        u_k     = -H_u s_k + D_y y_k + D_r a_d,k

    y: measured angles [rad]; a_d: angle set-points [rad]; u: torques [N m].
    """

    Phi: np.ndarray
    Gam_y: np.ndarray
    Gam_r: np.ndarray
    H_u: np.ndarray
    D_y: np.ndarray
    D_r: np.ndarray


def setpoint_matrix(K: np.ndarray, prefilter: bool) -> np.ndarray:
    """The matrix that maps the angle set-points (phi_d, theta_d, psi_d) to torques in (7).

    Parameters
    ----------
    K : ndarray, shape (3, 6)
        State-feedback gain.
    prefilter : bool
        False: the paper's plain selector M (identity on the angle entries), which leaves a
        steady-state angle gain of about 1/K_angle for the outer loops to absorb.
        True: the exact pre-filter M* = K[:, (0, 2, 4)], unit steady-state angle gain.
    """
    return K[:, ANGLE_INDEX].copy() if prefilter else np.eye(3)


class InnerLoop(abc.ABC):
    """Interface of an inner attitude loop stepped at Ts."""

    name: str = "inner"

    @abc.abstractmethod
    def reset(self) -> None:
        """Return to the initial estimate (hover, no fault)."""

    @abc.abstractmethod
    def step(self, sample: np.ndarray, angle_sp: np.ndarray, thrust: float, torque_out: np.ndarray) -> None:
        """Run one step of the control law (7) and its estimator.

        Parameters
        ----------
        sample : ndarray
            Sensor sample, layout `quadwire.signals.SENSOR_FIELDS`; the angles are read [rad].
        angle_sp : ndarray, shape (3,)
            Angle set-points (phi~_d, theta~_d, psi~_d) of eq. (10) [rad].
        thrust : float
            Commanded total thrust F~_t [N] (for the gyroscopic term of the estimator).
        torque_out : ndarray, shape (3,)
            Written with (tau_phi, tau_theta, tau_psi) [N m].
        """

    def clear_faults(self) -> None:  # noqa: B027 - optional: a loop without a fault estimate has none
        """Zero the fault estimate d^ (the rest of the estimate is kept), between two steps:
        the vehicle on the ground before lift-off (`autopilot.vehicle.landing`). A loop without
        one has nothing to clear."""

    def set_rotor_limits(self, params: QuadrotorParams, omega_max: float) -> None:
        """Predict with the torques the rotors realise (`acting_torques`): the plant saturates
        the rotor speeds to [0, omega_max] [rad/s] (b, d from `params`). inf: the commanded
        torques act (the paper's plant, the default). Not in the paper; changes nothing
        linear (`linearization`) as long as no rotor saturates."""
        raise NotImplementedError(f"{type(self).__name__} does not model rotor limits")

    @abc.abstractmethod
    def linearization(self) -> LinearInnerLoop:
        """The loop linearised at hover, for the cascade stability check."""

    @property
    @abc.abstractmethod
    def estimate(self) -> np.ndarray:
        """The current estimate z^ = [x^ (6); d^ (3)] (a copy)."""

    @property
    @abc.abstractmethod
    def K(self) -> np.ndarray:
        """State-feedback gain (3x6)."""

    def cascade_kernel(self) -> tuple[Callable, tuple]:
        """(inner_step, inner_args): this loop's step in the form the cascade's one order,
        `autopilot.control.flight_controller.cascade_step`, calls it,
        ``inner_step(sample, setpoints, command, *inner_args)`` (see `python_inner_step`).

        This default runs `step` through `python_inner_step`; loops with a compiled step return
        their kernel and its arrays instead, so the 1 kHz path makes one compiled call.
        """
        return python_inner_step, (self,)

    def estimate_buffer(self) -> np.ndarray | None:
        """The array `estimate` copies, updated in place by the compiled step (for compiled
        callers that log it, `gcs_tools.flight_loop`); None for a loop without one."""
        return None


def python_inner_step(sample: np.ndarray, setpoints: np.ndarray, command: np.ndarray, inner: InnerLoop) -> None:
    """One step of `inner` in the form of `InnerLoop.cascade_kernel`: it reads the angle
    set-points setpoints[0:3] [rad] (`autopilot.control.flight_controller.SETPOINT_FIELDS`) and the thrust
    command[0] [N], and writes the torques command[1:4] [N m] (`quadwire.signals.COMMAND_FIELDS`)."""
    inner.step(sample, setpoints[0:3], command[0], command[1:4])


@numba.njit(cache=True)
def control_law(z, angle_sp, law, u_out):
    """Control law (7), u_k = M x_{d,k} - K x^_k - d^_k, the one implementation of both inner
    loops (`observer_feedback_step`, and the EKF's `autopilot.control.ekf_lqr._ekf_lqr_step`).

    Parameters
    ----------
    z : ndarray (9,)
        Estimate z^ = [x^ (6); d^ (3)] [rad, rad/s, ...; N m].
    angle_sp : ndarray (3,)
        Angle set-points (phi~_d, theta~_d, psi~_d) of eq. (10) [rad]: the angle entries of x_d
        (its rate entries are zero, so M x_d is M applied to these three).
    law : ndarray (3, 9)
        [K | M]: state-feedback gain K (3x6) and set-point matrix M (3x3, `setpoint_matrix`).
    u_out : ndarray (3,)
        Written with the torques (tau_phi, tau_theta, tau_psi) [N m].
    """
    for i in range(3):
        acc = -z[6 + i]
        for j in range(3):
            acc += law[i, 6 + j] * angle_sp[j]
        for j in range(6):
            acc -= law[i, j] * z[j]
        u_out[i] = acc


MAX_CATCH_UP_STEPS = 2000
"""Most missed steps an estimator predicts through (`missed_steps`): 2 s of samples [steps].
A longer gap (the failsafes act long before) is taken as no gap."""

INNER_WORK = np.dtype([
    ("innovation", np.float64, (3,)),  # y - C_e z^ of the step [rad]
    ("z_next", np.float64, (9,)),      # z^+ before it replaces z^ (scratch)
    ("t_last", np.float64),            # time of the last sample answered [s] (NaN after a reset: no gap counted)
    ("Ts", np.float64),                # sampling time [s]
    ("rotors", np.float64, (3,)),      # (b, d, omega_max) the plant realises the command with (`acting_torques`);
                                       #   omega_max = inf (the default, the paper's plant): torques act as given
    ("u_act", np.float64, (3,)),       # the torques that acted at the last step [N m]
    ("acting", np.float64, (8,)),      # rotor speeds and wrench of `acting_torques` (scratch)
], align=True)
"""The observer loops' work record (one-element array; `new_inner_work`): their clock, the rotors
they assume, the torques that acted and their scratch, by name."""


def new_inner_work(Ts: float) -> np.ndarray:
    """A one-record INNER_WORK array at sampling time Ts [s], rotors unlimited, no sample yet."""
    work = np.zeros(1, INNER_WORK)
    w = work[0]
    w["Ts"] = Ts
    w["rotors"] = 0.0, 0.0, math.inf
    w["t_last"] = np.nan
    return work


@numba.njit(cache=True)
def missed_steps(t, t_last, Ts):
    """Samples missed between the last one answered (time t_last [s]) and this one (t [s]).

    An autopilot that answered nothing for a while (a stall: the plant held the last command)
    gets the next sample with its time t jumped by more than Ts. In lockstep (and in every
    in-process flight) no sample is missed and this is 0.

    Returns
    -------
    int
        round((t - t_last) / Ts) - 1, clamped to [0, MAX_CATCH_UP_STEPS] (0 as well when t_last
        is NaN, after a reset, or the gap exceeds MAX_CATCH_UP_STEPS).
    """
    gap = (t - t_last) / Ts
    if not gap > 1.5:  # NaN, a repeat, time going back, or the next step
        return 0
    n = int(gap + 0.5) - 1
    return n if n <= MAX_CATCH_UP_STEPS else 0


@numba.njit(cache=True)
def acting_torques(thrust, u, rotors, out, scratch):
    """The torques the plant realises from the command (thrust [N], u [N m]), written to out.

    With rotor limits (rotors = (b, d, omega_max), omega_max finite) the command goes through
    eq. (4) with the rotor speeds saturated to [0, omega_max] and back through eq. (3)
    (`quadwire.mixing`), as the plant realises it; else (omega_max = inf) out = u. The
    estimators predict with these torques: predicting with commanded torques the rotors cannot
    give makes the fault estimate d^ integrate the difference (observer wind-up), which after
    an 80 ms stall or a 5 deg / 1 rad/s kick in hover kept the LMI loop in a +-38 deg limit
    cycle. scratch: 8 floats.
    """
    if not rotors[2] < math.inf:
        for i in range(3):
            out[i] = u[i]
        return
    omega = scratch[0:4]
    wrench = scratch[4:8]
    rotor_speeds(thrust, u[0], u[1], u[2], rotors[0], rotors[1], rotors[2], omega)
    wrench_from_rotor_speeds(omega, rotors[0], rotors[1], wrench)
    for i in range(3):
        out[i] = wrench[1 + i]


@numba.njit(cache=True)
def observer_predict(z, obs, u, w):
    """Observer (6) without a measurement, z^+ = A~_e z^ + B~_e u, for a step whose sample was
    missed while the plant held the command acting with the torques u [N m] (w: the INNER_WORK
    record, its z_next the scratch)."""
    z_next = w.z_next
    for i in range(9):
        acc = 0.0
        for j in range(9):
            acc += obs[i, j] * z[j]
        for j in range(3):
            acc += obs[i, 9 + j] * u[j]
        z_next[i] = acc
    for i in range(9):
        z[i] = z_next[i]


@numba.njit(cache=True)
def observer_feedback_step(z, sample, angle_sp, thrust, obs, law, u_out, work):
    """Eqs. (7) then (6). obs = [A~_e | B~_e | H_e] (9x15), law = [K | M] (3x9): two packed
    arrays keep numba's per-argument dispatch cost (~50 ns each) below the arithmetic.

    Two additions, neither acting in the paper's flights (bit for bit the paper's eqs.):

    - samples missed since the last one (`missed_steps` from the sample's time t,
      w.t_last and w.Ts of the INNER_WORK record work[0]) are first predicted through with the torques that acted
      meanwhile, the held command's (`observer_predict`): correcting the stale prediction
      with the one innovation of the whole gap would load it onto d^ (an 80 ms stall in
      hover: d^ 0.7 N m off at once, 4.6 N m within 0.1 s);
    - eq. (6) predicts with the torques the rotors realise (`acting_torques`, w.rotors).
    """
    w = work[0]
    n = missed_steps(sample[S_T], w.t_last, w.Ts)
    u_act = w.u_act
    for _ in range(n):
        observer_predict(z, obs, u_act, w)
    w.t_last = sample[S_T]
    control_law(z, angle_sp, law, u_out)
    # the record's fields as arrays ([:]): acting_torques and the mixing keep the one signature
    # the EKF-LQR's and the plant's calls compile (a NestedArray is another type to numba)
    acting_torques(thrust, u_out, w.rotors[:], u_act[:], w.acting[:])
    # innovation y - C_e z^ (C selects the angles)
    nu = w.innovation
    nu[0] = sample[S_ANGLES] - z[0]
    nu[1] = sample[S_ANGLES + 1] - z[2]
    nu[2] = sample[S_ANGLES + 2] - z[4]
    # z^+ = A~_e z^ + B~_e u + H_e (y - C_e z^)   (eq. 6)
    z_next = w.z_next
    for i in range(9):
        acc = 0.0
        for j in range(9):
            acc += obs[i, j] * z[j]
        for j in range(3):
            acc += obs[i, 9 + j] * u_act[j] + obs[i, 12 + j] * nu[j]
        z_next[i] = acc
    for i in range(9):
        z[i] = z_next[i]


@numba.njit(cache=True)
def observer_inner_step(sample, setpoints, command, z, obs, law, work):
    """`observer_feedback_step` in the form of `InnerLoop.cascade_kernel` (see
    `python_inner_step`); (z, obs, law, work) are `ObserverStateFeedback.kernel_arrays()`."""
    observer_feedback_step(z, sample, setpoints[0:3], command[0], obs, law, command[1:4], work)


class ObserverLoopBase(InnerLoop):
    """What the observer-based loops share (this module's `ObserverStateFeedback` and
    `autopilot.control.predictor_loop.PredictorStateFeedback`): the gains, the model, the set-point
    matrix, the packed observer [A~_e | B~_e | H_e], the estimate z^ and the work array (clock,
    rotors, acting torques). Parameters as `ObserverStateFeedback`'s."""

    def __init__(self, K: np.ndarray, H_e: np.ndarray, model: AttitudeModel,
                 prefilter: bool = False, name: str = "lmi", design_key: str = ""):
        self._K = np.ascontiguousarray(K, dtype=float)
        self.H_e = np.ascontiguousarray(H_e, dtype=float)
        self.model = model
        self.name = name
        self.design_key = design_key
        self.M = setpoint_matrix(self._K, prefilter)
        self._obs = np.hstack([model.A_e, model.B_e, self.H_e])
        self._law = np.hstack([self._K, self.M])
        self._z = np.zeros(9)
        self._work = new_inner_work(model.Ts)
        """Clock, rotors, acting torques and scratch (one INNER_WORK record)."""
        self.reset()

    def reset(self) -> None:
        self._z[:] = 0.0
        w = self._work[0]
        w["t_last"] = np.nan
        w["u_act"] = 0.0

    def clear_faults(self) -> None:
        self._z[6:9] = 0.0

    def set_rotor_limits(self, params: QuadrotorParams, omega_max: float) -> None:
        self._work[0]["rotors"] = params.b, params.d, omega_max

    def seed_from(self, other: ObserverLoopBase) -> None:
        """Take over the running estimate of `other` (another observer loop, e.g. QP_TUNING 3's
        `PredictorStateFeedback`) between two steps, for a switch of gains in flight
        (`autopilot.vehicle.controller_assembly.ControllerAssembly.fly_measured_angles`): z^
        (angles, rates, faults), the time of the last sample and the torques that acted last are
        copied, so the next step's torque is this loop's law on `other`'s estimate (no reset).
        Copies in place."""
        self._z[:] = other._z
        w, o = self._work[0], other._work[0]
        w["t_last"] = o["t_last"]
        w["u_act"] = o["u_act"]

    @property
    def estimate(self) -> np.ndarray:
        return self._z.copy()

    def estimate_buffer(self) -> np.ndarray:
        return self._z

    @property
    def K(self) -> np.ndarray:
        return self._K


class ObserverStateFeedback(ObserverLoopBase):
    """Observer-based state feedback with fault estimation, eqs. (6) and (7).

    Parameters
    ----------
    K : ndarray, shape (3, 6)
        State-feedback gain [N m/rad, N m s/rad].
    H_e : ndarray, shape (9, 3)
        Observer gain [H_i; H_f].
    model : AttitudeModel
        Nominal model (A~_e, B~_e, C_e) at the inner-loop sampling time.
    prefilter : bool
        Use the exact pre-filter M* instead of the paper's selector M (see `setpoint_matrix`).
    name : str
        Label in reports.
    design_key : str
        Cache key of the design the gains come from (what tuned outer gains depend on).
    """

    def step(self, sample, angle_sp, thrust, torque_out):
        observer_feedback_step(self._z, sample, angle_sp, float(thrust), self._obs, self._law, torque_out,
                               self._work)

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """(z, obs, law, work): the arrays `observer_feedback_step` steps in place, for
        compiled callers (the cascade's `observer_cascade_step`); `reset` zeroes z in place
        (and forgets the last sample's time, t_last of the INNER_WORK record)."""
        return self._z, self._obs, self._law, self._work

    def cascade_kernel(self):
        return observer_inner_step, self.kernel_arrays()

    def linearization(self) -> LinearInnerLoop:
        m = self.model
        K_e = np.hstack([self._K, np.eye(3)])
        Phi = m.A_e - self.H_e @ m.C_e - m.B_e @ K_e
        return LinearInnerLoop(Phi=Phi, Gam_y=self.H_e.copy(), Gam_r=m.B_e @ self.M,
                               H_u=K_e, D_y=np.zeros((3, 3)), D_r=self.M.copy())
