"""The inner attitude loop at 1 kHz: one interface, two implementations.

Both follow the control law (7), u_k = M x_{d,k} - [K, I] z^_k: state feedback on the
estimated attitude and compensation of the estimated actuator fault d^, implemented once
(`control_law`, a compiled kernel both loops' kernels call). They differ in the
estimator: the LMI design's constant-gain observer (6) (`ObserverStateFeedback`), or an
extended Kalman filter (`autopilot.ekf_lqr.EkfLqr`).

Each step reads the measured angles from a sensor sample (layout `quadwire.signals`) and writes
the three torques into a caller-owned array, so the 1 kHz path allocates nothing.
"""
from __future__ import annotations

import abc
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from autopilot.attitude_model import ANGLE_INDEX, AttitudeModel
from quadwire.signals import S_ANGLES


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
        `autopilot.flight_controller.cascade_step`, calls it,
        ``inner_step(sample, setpoints, command, *inner_args)`` (see `python_inner_step`).

        This default runs `step` through `python_inner_step`; loops with a compiled step return
        their kernel and its arrays instead, so the 1 kHz path makes one compiled call.
        """
        return python_inner_step, (self,)


def python_inner_step(sample: np.ndarray, setpoints: np.ndarray, command: np.ndarray, inner: InnerLoop) -> None:
    """One step of `inner` in the form of `InnerLoop.cascade_kernel`: it reads the angle
    set-points setpoints[0:3] [rad] (`autopilot.flight_controller.SETPOINT_FIELDS`) and the thrust
    command[0] [N], and writes the torques command[1:4] [N m] (`quadwire.signals.COMMAND_FIELDS`)."""
    inner.step(sample, setpoints[0:3], command[0], command[1:4])


@numba.njit(cache=True)
def control_law(z, angle_sp, law, u_out):
    """Control law (7), u_k = M x_{d,k} - K x^_k - d^_k, the one implementation of both inner
    loops (`observer_feedback_step`, and the EKF's `autopilot.ekf_lqr._ekf_lqr_step`).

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


@numba.njit(cache=True)
def observer_feedback_step(z, sample, angle_sp, obs, law, u_out, work):
    """Eqs. (7) then (6). obs = [A~_e | B~_e | H_e] (9x15), law = [K | M] (3x9): two packed
    arrays keep numba's per-argument dispatch cost (~50 ns each) below the arithmetic."""
    control_law(z, angle_sp, law, u_out)
    # innovation y - C_e z^ (C selects the angles)
    work[0] = sample[S_ANGLES] - z[0]
    work[1] = sample[S_ANGLES + 1] - z[2]
    work[2] = sample[S_ANGLES + 2] - z[4]
    # z^+ = A~_e z^ + B~_e u + H_e (y - C_e z^)   (eq. 6)
    for i in range(9):
        acc = 0.0
        for j in range(9):
            acc += obs[i, j] * z[j]
        for j in range(3):
            acc += obs[i, 9 + j] * u_out[j] + obs[i, 12 + j] * work[j]
        work[3 + i] = acc
    for i in range(9):
        z[i] = work[3 + i]


@numba.njit(cache=True)
def observer_inner_step(sample, setpoints, command, z, obs, law, work):
    """`observer_feedback_step` in the form of `InnerLoop.cascade_kernel` (see
    `python_inner_step`); (z, obs, law, work) are `ObserverStateFeedback.kernel_arrays()`."""
    observer_feedback_step(z, sample, setpoints[0:3], obs, law, command[1:4], work)


class ObserverStateFeedback(InnerLoop):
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
        self._work = np.zeros(12)

    def reset(self) -> None:
        self._z[:] = 0.0

    def step(self, sample, angle_sp, thrust, torque_out):
        observer_feedback_step(self._z, sample, angle_sp, self._obs, self._law, torque_out, self._work)

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """(z, obs, law, work): the arrays `observer_feedback_step` steps in place, for
        compiled callers (the cascade's `observer_cascade_step`); `reset` zeroes z in place."""
        return self._z, self._obs, self._law, self._work

    def cascade_kernel(self):
        return observer_inner_step, self.kernel_arrays()

    @property
    def estimate(self) -> np.ndarray:
        return self._z.copy()

    @property
    def K(self) -> np.ndarray:
        return self._K

    def linearization(self) -> LinearInnerLoop:
        m = self.model
        K_e = np.hstack([self._K, np.eye(3)])
        Phi = m.A_e - self.H_e @ m.C_e - m.B_e @ K_e
        return LinearInnerLoop(Phi=Phi, Gam_y=self.H_e.copy(), Gam_r=m.B_e @ self.M,
                               H_u=K_e, D_y=np.zeros((3, 3)), D_r=self.M.copy())
