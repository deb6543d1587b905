"""The observer-based feedback with the command delay in its model (docs/delay_design.md sec. 5).

The paper's loop (`autopilot.control.inner_loop.ObserverStateFeedback`) predicts with the newest
command u_k while, on a vehicle whose commands reach the rotors D_m steps late, u_{k-D_m} acts.
This loop keeps the commands it issued in a delay line [u_{k-1}; ..; u_{k-D_m}] (it knows them:
it issued them) and

- predicts with the command that acts, eq. (D8):
  z^_{k+1} = A~_e z^_k + B~_e u_{k-D_m} + H_e (y_k - C_e z^_k);
- feeds back the state predicted over the D_m steps still in the line, eq. (D9):
  u_k = M x_d - K x^_{k+D_m|k} - d^_k = M x_d - K_z z^_k - K_l line_k
  (`autopilot.control.delay_design.predictor_law`).

The line holds the torques the rotors realise (`acting_torques`), as the paper loop's
prediction does. Missed samples are predicted through with the held command entering the line.
D_m = 0 is not this class (it is the paper's loop).
"""
from __future__ import annotations

import numba
import numpy as np

from autopilot.control.attitude_model import AttitudeModel
from autopilot.control.inner_loop import (
    LinearInnerLoop,
    ObserverLoopBase,
    acting_torques,
    missed_steps,
    observer_predict,
)
from quadwire.signals import S_ANGLES, S_T

LEAN_YAW = 0.3
"""The yaw loop's bandwidth while the gyro is judged noisy (`lean_law`): the yaw rows' angle gains
times LEAN_YAW^2, their rate gains times LEAN_YAW (the yaw double integrator's poles scaled by it,
its damping kept). A GARBAGE gyro leaves the attitude filter's yaw no better than the measured
angles' 0.34 deg white noise within the loop's band (attitude_filter (F3): the leaning filter's
0.10 deg up to ~13 Hz), and QP_TUNING 3's yaw loop flew it at 30-44 mrad/s of true yaw rate
(healthy 1.4-2.3), the rate the vehicle still had when the gyro came back: PX4's IMU sequence's
calm-after-GARBAGE check failed on yaw in seeds 1, 3, 5 (docs/fault_tilt.md sec. 6). Measured
(TUNING_3, seeds 0-5): 0.3 passes the yaw check for the LMI loop; 0.15-0.3 alone do not for the
EKF-LQR (its yaw fault estimate eats the junk too: `EkfLqrPredictor.set_leaning`)."""


LEAN_H_FAULT = 0.5
"""The LMI loop's roll and pitch fault-observer gains (H_e's d^ rows) times this while the gyro is
judged noisy (`lean_observer_gain`). Law (7) subtracts d^ in full, and a fast d^ ate the leaning
filter's junk: QP_TUNING 3's vehicle moved at 88-107 mrad/s of true roll / pitch rate through the
GARBAGE (healthy 11-33), a motion still there at the OK, which PX4's calm-after-GARBAGE check
reads in its cleared window's first ~0.1 s (seeds 4, 5: 60-70 % of the excess over the same
window without garbage, which passes: pitch 22.9 of 26.6 mrad/s, roll 28.4 of 31.1). Measured
(TUNING_3, LMI, seeds 0-9): 1 -> 0.7 / 0.5 / 0.3 / 0.1 take that motion down 4-6 / 7-10 / 10-14 / 12-16 %
and seed 4's pitch 26.6 -> 24.3 / 24.0 / 24.3 / 24.4 (limit 26.6), seed 5's roll 33.4 -> 30.5 /
29.9 / 29.6 / 29.7 (31.1); seeds 0-3, 6-9 pass either way. The cost, a true roll / pitch fault
that starts while the gyro is junk: its estimate slower, the linear pitch peak after -10 N m
32.8 -> 45.0 deg (`delay_design.line_axis_figures`; 55.1 at 0.3); flown (seed 0, a -1 N m pitch fault 1 s
into the GARBAGE) 4.33 -> 5.68 deg (a clean gyro: 4.55)."""


def lean_observer_gain(H_e: np.ndarray) -> np.ndarray:
    """H_e of the lean mode: the roll and pitch fault rows' gains times LEAN_H_FAULT (yaw's kept:
    its law is softened instead, `lean_gains`)."""
    H = np.array(H_e, dtype=float)
    H[6, 0] *= LEAN_H_FAULT
    H[7, 1] *= LEAN_H_FAULT
    return H


def lean_gains(K: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, M) of the lean mode: K's yaw row softened (angle gain times LEAN_YAW^2, rate gain times
    LEAN_YAW) and the set-point matrix M scaled with it (the pre-filter M* = K's angle columns keeps
    its unit steady-state gain; the plain selector stays). The gains the lean certificates are of
    (`delay_design.tuning3_lean_design`, `ekf_predictor.verify_tuning3_lean`)."""
    K = np.array(K, dtype=float)
    prefilter = np.array_equal(M, K[:, (0, 2, 4)])
    K[2, 4] *= LEAN_YAW * LEAN_YAW
    K[2, 5] *= LEAN_YAW
    M = K[:, (0, 2, 4)].copy() if prefilter else np.array(M, dtype=float)
    return K, M


def lean_law(K: np.ndarray, M: np.ndarray, model_delay: int, model: AttitudeModel) -> np.ndarray:
    """The delay-line law [K_z | M | K_l] (`autopilot.control.delay_design.predictor_law`) of the
    lean mode's gains (`lean_gains`)."""
    from autopilot.control.delay_design import predictor_law
    K, M = lean_gains(K, M)
    K_z, K_l = predictor_law(K, model_delay, model)
    return np.ascontiguousarray(np.hstack([K_z, M, K_l]))


@numba.njit(cache=True)
def _observer_update(z, obs, u_acting, innovation, z_next):
    """z^+ = A~_e z^ + B~_e u_acting + H_e innovation (eq. (D8)); z_next (9) scratch."""
    for i in range(9):
        acc = 0.0
        for j in range(9):
            acc += obs[i, j] * z[j]
        for j in range(3):
            acc += obs[i, 9 + j] * u_acting[j] + obs[i, 12 + j] * innovation[j]
        z_next[i] = acc
    for i in range(9):
        z[i] = z_next[i]


@numba.njit(cache=True)
def _line_push(line, u):
    """The line moves one step on: [u; u_{k-1}; ..; u_{k-D+1}]."""
    for i in range(line.shape[0] - 1, 2, -1):
        line[i] = line[i - 3]
    for i in range(3):
        line[i] = u[i]


@numba.njit(cache=True)
def predictor_law_step(z, line, angle_sp, law, u_out):
    """(D9): u = M x_d - K_z z^ - K_l line, law = [K_z | M | K_l] (3x(12+3D)) [N m]."""
    for i in range(3):
        acc = 0.0
        for j in range(3):
            acc += law[i, 9 + j] * angle_sp[j]
        for j in range(9):
            acc -= law[i, j] * z[j]
        for j in range(line.shape[0]):
            acc -= law[i, 12 + j] * line[j]
        u_out[i] = acc


@numba.njit(cache=True)
def predictor_feedback_step(z, line, sample, angle_sp, thrust, obs, law, u_out, work):
    """Eqs. (D9) then (D8). obs = [A~_e | B~_e | H_e] (9x15), law = [K_z | M | K_l] (3x(12+3D)),
    line (3D) the acting torques of the last D steps, newest first [N m]."""
    D3 = line.shape[0]
    w = work[0]                 # the INNER_WORK record
    n = missed_steps(sample[S_T], w.t_last, w.Ts)
    u_act = w.u_act
    for _ in range(n):          # the plant held u_act; the observer sees no measurement
        observer_predict(z, obs, line[D3 - 3:D3], w)
        _line_push(line, u_act)
    w.t_last = sample[S_T]
    predictor_law_step(z, line, angle_sp, law, u_out)
    acting_torques(thrust, u_out, w.rotors[:], u_act[:], w.acting[:])   # arrays: the paper loop's signature
    nu = w.innovation
    nu[0] = sample[S_ANGLES] - z[0]
    nu[1] = sample[S_ANGLES + 1] - z[2]
    nu[2] = sample[S_ANGLES + 2] - z[4]
    _observer_update(z, obs, line[D3 - 3:D3], nu, w.z_next)   # (D8): u_{k-D} acts
    _line_push(line, u_act)


@numba.njit(cache=True)
def predictor_inner_step(sample, setpoints, command, z, line, obs, law, work):
    """`predictor_feedback_step` in the form of `InnerLoop.cascade_kernel`."""
    predictor_feedback_step(z, line, sample, setpoints[0:3], command[0], obs, law, command[1:4], work)


def seed_line(line: np.ndarray, other, u_act: np.ndarray) -> None:
    """A delay line (3 D_m commands) taken over from the loop `other` at a switch of gains in
    flight: `other`'s own line if it has one as long, else each entry the torques `u_act` [N m]
    that acted last (the commands of the last D_m ms, which a loop without a line did not keep,
    taken as held). In place."""
    theirs = getattr(other, "_line", None)
    if theirs is not None and theirs.shape == line.shape:
        line[:] = theirs
        return
    for i in range(len(line) // 3):
        line[3 * i:3 * i + 3] = u_act


class PredictorStateFeedback(ObserverLoopBase):
    """Observer-based state feedback with fault estimation and the delay D_m in the model.

    Parameters
    ----------
    K : ndarray (3, 6)
        State-feedback gain on the predicted state [N m/rad, N m s/rad].
    H_e : ndarray (9, 3)
        Observer gain.
    model_delay : int
        D_m >= 1 [steps of Ts].
    model : AttitudeModel
    prefilter : bool
        Exact pre-filter M* (`setpoint_matrix`); its unit steady-state gain holds with the
        prediction (at rest x^_{k+D|k} = x^_k).
    """

    def __init__(self, K: np.ndarray, H_e: np.ndarray, model_delay: int, model: AttitudeModel,
                 prefilter: bool = False, name: str = "lmi", design_key: str = ""):
        from autopilot.control.delay_design import predictor_law
        if int(model_delay) < 1:
            raise ValueError("model_delay must be >= 1 (0 is the paper's loop)")
        self.model_delay = int(model_delay)
        self._line = np.zeros(3 * self.model_delay)
        super().__init__(K, H_e, model, prefilter, name, design_key)
        self.K_z, self.K_l = predictor_law(self._K, self.model_delay, model)
        self._law = np.ascontiguousarray(np.hstack([self.K_z, self.M, self.K_l]))
        self._laws = (self._law.copy(), lean_law(self._K, self.M, self.model_delay, model))
        """The law as designed and the one flown while the gyro is judged noisy (`set_leaning`)."""
        self._observers = (self._obs.copy(), np.hstack([model.A_e, model.B_e, lean_observer_gain(self.H_e)]))
        """The observer [A~_e | B~_e | H_e] as designed and while the gyro is judged noisy."""
        self.leaning = False

    def reset(self) -> None:
        super().reset()
        self._line[:] = 0.0

    def set_leaning(self, on: bool) -> None:
        """While the gyro is judged noisy (the attitude filter leaning on the measured angles,
        `autopilot.vehicle.attitude`), fly the yaw-softened law (`lean_law`) and the slower roll /
        pitch fault observer (`lean_observer_gain`), else the designed ones; in place, between two
        steps (the kernel's arrays are bound). Roll and pitch keep their feedback gains: softened,
        they lagged the outer loops' set-points and the vehicle caught up after the clear."""
        if on != self.leaning:
            self.leaning = bool(on)
            self._law[:] = self._laws[1 if on else 0]
            self._obs[:] = self._observers[1 if on else 0]

    def seed_from(self, other) -> None:
        """`ObserverLoopBase.seed_from`, and the delay line (`seed_line`)."""
        super().seed_from(other)
        seed_line(self._line, other, self._work[0]["u_act"])

    def step(self, sample, angle_sp, thrust, torque_out):
        predictor_feedback_step(self._z, self._line, sample, angle_sp, float(thrust), self._obs, self._law,
                                torque_out, self._work)

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """(z, line, obs, law, work), stepped in place by `predictor_feedback_step`."""
        return self._z, self._line, self._obs, self._law, self._work

    def cascade_kernel(self):
        return predictor_inner_step, self.kernel_arrays()

    def seed_yaw(self, psi: float) -> None:
        """Set the yaw estimate psi^ [rad] (the flight controller's heading start)."""
        self._z[4] = psi

    def linearization(self) -> LinearInnerLoop:
        """s = [z^ (9); line (3 D_m)]: s+ = Phi s + Gam_y y + Gam_r a_d, u = -H_u s + D_r a_d."""
        m, D = self.model, self.model_delay
        n = 9 + 3 * D
        H_u = np.hstack([self.K_z, self.K_l])
        Phi = np.zeros((n, n))
        Phi[:9, :9] = m.A_e - self.H_e @ m.C_e
        Phi[:9, n - 3:] = m.B_e                 # the oldest command acts (D8)
        Phi[9:12] = -H_u                        # the newest enters the line
        for i in range(1, D):
            Phi[9 + 3 * i:12 + 3 * i, 9 + 3 * (i - 1):12 + 3 * (i - 1)] = np.eye(3)
        Gam_y = np.zeros((n, 3))
        Gam_y[:9] = self.H_e
        Gam_r = np.zeros((n, 3))
        Gam_r[9:12] = self.M
        return LinearInnerLoop(Phi=Phi, Gam_y=Gam_y, Gam_r=Gam_r, H_u=H_u, D_y=np.zeros((3, 3)), D_r=self.M.copy())
