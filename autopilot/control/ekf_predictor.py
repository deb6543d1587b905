"""The EKF-LQR with the command delay in its model (docs/delay_design.md sec. 6).

The paper's baseline (`autopilot.control.ekf_lqr.EkfLqr`) predicts with the newest command u_k
and feeds back the filtered state. This loop keeps the commands it issued in a delay line
[u_{k-1}; ..; u_{k-D_m}], as the LMI loop of QP_TUNING 2 does
(`autopilot.control.predictor_loop`), and

- updates with y_k as the EKF does (`_ekf_update`), then
- feeds back the state predicted over the D_m steps still in the line, eq. (D9) on the
  filtered estimate: u_k = M x_d - K x^_{k+D_m|k} - d^_{k|k} = M x_d - K_z z^_{k|k} - K_l line_k
  (`autopilot.control.delay_design.predictor_law`);
- predicts with the command that acts, eq. (D8): z^_{k+1|k} = f(z^_{k|k}, u_{k-D_m}).

The line holds the torques the rotors realise (`acting_torques`). Missed samples are
predicted through with the line's oldest command while the held one enters the line.
"""
from __future__ import annotations

from pathlib import Path

import numba
import numpy as np

from autopilot.control.ekf_lqr import (
    EkfLqr,
    _ekf_predict,
    _ekf_update,
    _omega_d,
    _predict_held,
)
from autopilot.control.inner_loop import LinearInnerLoop, acting_torques, missed_steps
from autopilot.control.predictor_loop import _line_push, lean_law, predictor_law_step, seed_line
from quadwire.signals import S_T

LEAN_Q_D_PSI = 0.01
"""The yaw fault's process noise q_d_psi times this while the gyro is judged noisy (`set_leaning`).
QP_TUNING 3's fast yaw fault estimate ate the leaning filter's junk: d^ yaw 0.04 N m std, peaks
0.13 N m against a yaw authority of ~0.2 N m at hover thrust, subtracted in full by law (7). With
the softened yaw law alone the calm-after-GARBAGE check still failed yaw in seeds 1, 3, 5 (4.6-5.2
mrad/s against 4.7-4.9); with both it passes seeds 0-5 (3.9-4.0 at most in those three). A real
yaw fault's onset within the garbage would be estimated 10 times slower (not measured)."""


@numba.njit(cache=True)
def ekf_predictor_step(buf, cst, line, law, sample, angle_sp, thrust, u_out):
    """Update with y_k, law (D9) on z^_{k|k} and the line, prediction with u_{k-D_m} (D8).

    law = [K_z | M | K_l] (3 x (12 + 3 D_m)); line (3 D_m) the acting torques of the last D_m
    steps, newest first [N m]; buf, cst the EKF-LQR's one-record arrays
    (`autopilot.control.ekf_lqr.EKF_LQR_BUFFER`, `EKF_LQR_CONSTANTS`)."""
    b, c = buf[0], cst[0]
    D3 = line.shape[0]
    u_act = b.u_act
    for _ in range(missed_steps(sample[S_T], b.t_last, c.Ts)):
        _predict_held(b, c, line[D3 - 3:D3])
        _line_push(line, u_act)
    b.t_last = sample[S_T]
    _ekf_update(b, c, sample)
    zp = b.zp
    predictor_law_step(zp, line, angle_sp, law, u_out)
    acting_torques(thrust, u_out, c.rotors[:], u_act[:], b.scr[:])
    b.thrust_last = thrust
    for i in range(3):
        b.u_last[i] = u_out[i]
    oldest = line[D3 - 3:D3]
    omega_d = _omega_d(thrust, oldest, zp[6:9], c, b.rot[:])
    _ekf_predict(b, c, oldest, omega_d)
    _line_push(line, u_act)


@numba.njit(cache=True)
def ekf_predictor_inner_step(sample, setpoints, command, buf, cst, line, law):
    """`ekf_predictor_step` in the form of `InnerLoop.cascade_kernel`."""
    ekf_predictor_step(buf, cst, line, law, sample, setpoints[0:3], command[0], command[1:4])


class EkfLqrPredictor(EkfLqr):
    """EKF-LQR with the delay D_m in its model (module text).

    Parameters
    ----------
    model_delay : int
        D_m >= 1 [steps of Ts] (0 is `EkfLqr`).
    **options
        Passed to `EkfLqr` (K, q_x, q_d, q_d_psi, prefilter, ...); the numba backend only.
    """

    name = "ekf_lqr"

    def __init__(self, model_delay: int, **options):
        from autopilot.control.delay_design import predictor_law
        if int(model_delay) < 1:
            raise ValueError("model_delay must be >= 1 (0 is the paper's EkfLqr)")
        if options.get("backend", "numba") != "numba":
            raise ValueError("the delay-line EKF-LQR has the numba kernel only")
        self.model_delay = int(model_delay)
        self._line = np.zeros(3 * self.model_delay)
        super().__init__(**options)
        self.K_z, self.K_l = predictor_law(self._K, self.model_delay, self.model)
        self._plaw = np.ascontiguousarray(np.hstack([self.K_z, self.M, self.K_l]))
        self._laws = (self._plaw.copy(), lean_law(self._K, self.M, self.model_delay, self.model))
        """The law as designed and the one flown while the gyro is judged noisy (`set_leaning`)."""
        q_d_psi = float(self._cst[0]["q_d_psi"])
        self._q_d_psi = (q_d_psi, q_d_psi * LEAN_Q_D_PSI)
        self.leaning = False

    def reset(self) -> None:
        super().reset()
        self._line[:] = 0.0

    def set_leaning(self, on: bool) -> None:
        """While the gyro is judged noisy (`predictor_loop.PredictorStateFeedback.set_leaning`):
        the yaw-softened law (`predictor_loop.lean_law`) and the yaw fault's process noise times
        LEAN_Q_D_PSI (its estimate held near what it was), else the designed ones; in place,
        between two steps."""
        if on != self.leaning:
            self.leaning = bool(on)
            self._plaw[:] = self._laws[1 if on else 0]
            self._cst[0]["q_d_psi"] = self._q_d_psi[1 if on else 0]

    def seed_from(self, other: EkfLqr) -> None:
        """`EkfLqr.seed_from`, and the delay line (`predictor_loop.seed_line`, on the torques that
        acted at `other`'s last step)."""
        super().seed_from(other)
        seed_line(self._line, other, other._b["u_act"])

    def step(self, sample, angle_sp, thrust, torque_out):
        ekf_predictor_step(self._buf, self._cst, self._line, self._plaw, sample, angle_sp, float(thrust),
                           torque_out)

    def cascade_kernel(self):
        return ekf_predictor_inner_step, (self._buf, self._cst, self._line, self._plaw)

    def linearization(self) -> LinearInnerLoop:
        """At hover with the steady-state gain L; s = [z^_{k|k-1} (9); line (3 D_m)]:

            update   z^_{k|k} = (I - L C_e) z^_{k|k-1} + L y_k
            control  u_k      = M a_d - K_z z^_{k|k} - K_l line_k
            predict  z^_{k+1|k} = A~_e z^_{k|k} + B~_e u_{k-D_m},  line_{k+1} = [u_k; line_k[:-1]]
        """
        m, D = self.model, self.model_delay
        n = 9 + 3 * D
        I_LC = np.eye(9) - self.L_ss @ m.C_e
        H_u = np.hstack([self.K_z @ I_LC, self.K_l])
        D_y = -self.K_z @ self.L_ss
        Phi = np.zeros((n, n))
        Phi[:9, :9] = m.A_e @ I_LC
        Phi[:9, n - 3:] = m.B_e                 # the oldest command acts (D8)
        Phi[9:12] = -H_u                        # the newest enters the line
        for i in range(1, D):
            Phi[9 + 3 * i:12 + 3 * i, 9 + 3 * (i - 1):12 + 3 * (i - 1)] = np.eye(3)
        Gam_y = np.zeros((n, 3))
        Gam_y[:9] = m.A_e @ self.L_ss
        Gam_y[9:12] = D_y
        Gam_r = np.zeros((n, 3))
        Gam_r[9:12] = self.M
        return LinearInnerLoop(Phi=Phi, Gam_y=Gam_y, Gam_r=Gam_r, H_u=H_u, D_y=D_y, D_r=self.M.copy())

    def delayed_loop_matrix(self, rates, delay: int, params=None) -> np.ndarray:
        """The loop with the plant `delay` steps late at the rates (phi_dot, theta_dot, psi_dot)
        [rad/s], w = [x (6); z^_{k|k-1} (9); u_{k-1} .. u_{k-L}], L = max(delay, D_m): the filter
        as in `linearization` (steady-state gain L_ss, model A(0): the filter linearised at
        hover), the plant A(x) of eq. (5) with the coupling at the rates
        (`delay_design.delayed_loop_matrix`'s layout, so `delay_design.axis_blocks(L)` splits it)."""
        from autopilot.control.attitude_model import discrete_A
        from quadwire.airframe import TABLE2
        m, D = self.model, self.model_delay
        L = max(int(delay), D)
        n = 15 + 3 * L
        Zkk = np.zeros((9, n))                   # z^_{k|k} = (I - L C_e) z^_{k|k-1} + L C x
        Zkk[:, :6] = self.L_ss @ m.C
        Zkk[:, 6:15] = np.eye(9) - self.L_ss @ m.C_e
        U = -self.K_z @ Zkk                      # (D9) on the filtered estimate and the line
        U[:, 15:15 + 3 * D] -= self.K_l

        def acting(lag):                         # u_{k-lag} as rows over w
            if lag == 0:
                return U
            E = np.zeros((3, n))
            E[:, 15 + 3 * (lag - 1):15 + 3 * lag] = np.eye(3)
            return E
        M = np.zeros((n, n))
        M[:6, :6] = discrete_A(np.asarray(rates, float), m.Ts, params or TABLE2)
        M[:6] += m.B @ acting(int(delay))
        M[6:15] = m.A_e @ Zkk + m.B_e @ acting(D)     # (D8): the prediction with u_{k-D_m}
        M[15:18] = U
        for i in range(1, L):
            M[15 + 3 * i:18 + 3 * i, 15 + 3 * (i - 1):15 + 3 * i] = np.eye(3)
        return M

    def line_blocks(self, params=None):
        """(tau, psi_dot) -> (roll/pitch block, yaw block, L) of `delayed_loop_matrix`
        (`constant_delay.BlockMatrices`)."""
        from autopilot.control.delay_design import axis_blocks

        def blocks(tau: int, psi_dot: float):
            M = self.delayed_loop_matrix((0.0, 0.0, psi_dot), tau, params)
            L = max(int(tau), self.model_delay)
            rp, yaw = axis_blocks(L)
            both = np.concatenate([rp, yaw])
            return M[np.ix_(rp, rp)], M[np.ix_(yaw, yaw)], L, M[np.ix_(both, both)]
        return blocks


# --------------------------------------------------------------------------------------------
# QP_TUNING 2's EKF-LQR (docs/delay_design.md sec. 6)
# --------------------------------------------------------------------------------------------
TUNING2_MODEL_DELAY = 18
"""D_m of QP_TUNING 2's EKF-LQR [steps of 1 ms] (its LMI loop's: 14, `delay_design.PREDICTOR_MODEL_DELAY`)."""
TUNING2_H = 30
"""Delays QP_TUNING 2's EKF-LQR is checked for [steps of 1 ms]: its gains were searched with the
linear loop stable over 0..36 (0..30 flipped the rotor-limited hover at 30 ms), flown at 30."""
TUNING2_Q_U = (1.192e4, 9.569, 1.192e4, 9.569, 1.276e4, 10.42)
"""Diagonal of the LQR state weight Q_u of QP_TUNING 2 (R_u = I) [1/rad^2, s^2/rad^2]."""
TUNING2_Q_D = 3.95e-5
"""q_d of the roll and pitch faults in QP_TUNING 2 [(N m)^2]."""
TUNING2_Q_D_PSI = 9.7e-5
"""q_d of the yaw fault in QP_TUNING 2 [(N m)^2]."""
TUNING2_Q_X = 1.44e-6
"""q_x of QP_TUNING 2 [rad^2, rad^2/s^2]."""


def tuning2_ekf_lqr(prefilter: bool, **options) -> EkfLqrPredictor:
    """QP_TUNING 2's EKF-LQR: the delay line with D_m = TUNING2_MODEL_DELAY, the LQR of TUNING2_Q_U
    and the noise TUNING2_Q_D, TUNING2_Q_D_PSI, TUNING2_Q_X; `options` to `EkfLqr` (omega_d_source, ...)."""
    return delay_line_ekf_lqr(TUNING2_MODEL_DELAY, TUNING2_Q_U, prefilter, q_d=TUNING2_Q_D, q_d_psi=TUNING2_Q_D_PSI,
                              q_x=TUNING2_Q_X, **options)


def delay_line_ekf_lqr(model_delay: int, q_u_diag, prefilter: bool, **options) -> EkfLqrPredictor:
    """The delay-line EKF-LQR of D_m = `model_delay` steps with the LQR of the state weight
    diag(`q_u_diag`) (R_u = I) on the vehicle's attitude model at 1 kHz; `options` (q_d,
    q_d_psi, q_x, noise_variance, omega_d_source, ...) to `EkfLqr`. QP_TUNING 2's and 3's
    builders, and bench/ekf_tuning3_search.py's candidates."""
    from autopilot.control.attitude_model import AttitudeModel
    from autopilot.control.lqr import LqrWeights, design_lqr
    model = AttitudeModel.from_params(1e-3)
    K = design_lqr(LqrWeights(q_u_diag=tuple(q_u_diag)), model)
    return EkfLqrPredictor(model_delay, K=K, model=model, prefilter=prefilter, **options)


TUNING2_CHECKED_H = 36
"""Constant delays QP_TUNING 2's EKF-LQR gains were searched stable for [steps of 1 ms] (sec. 6);
its per-delay certificate is computed over 0..TUNING2_CHECKED_H."""
TUNING2_RATE_BOUND = 2 * np.pi
"""Rate box of its per-delay certificate [rad/s] (the LMI loops' `delay_design.VEHICLE_RATE_BOUND`)."""


TUNING2_CONSTANT_FILE = Path(__file__).resolve().parent / "designs" / "ekf_tuning2_constant.npz"
"""Its per-delay certificate, made by ``python -m autopilot.control.delay_design --ekf``."""


def certify_tuning2_constant(path, progress=print):
    """Write the per-delay certificate (docs/delay_design.md eq. (C1)) of QP_TUNING 2's EKF-LQR
    linearised at hover with the steady-state gain (`EkfLqrPredictor.delayed_loop_matrix`: the
    plant's coupling at the rate vertices, the filter's model A(0)), delays 0..TUNING2_CHECKED_H,
    with the gains it was computed for (K_z, K_l, L_ss)."""
    return _certify_constant(path, tuning2_ekf_lqr, TUNING2_CHECKED_H, TUNING2_RATE_BOUND, TUNING2_H, progress,
                             verify_tuning2_constant)


def _certify_constant(path, build, checked_h: int, rate_bound: float, h: int, progress, verify, retries=()):
    """Per-delay certificate of the EKF-LQR `build(prefilter=True)` over delays 0..checked_h,
    written to path with the gains (K_z, K_l, L_ss), re-checked by `verify(path)`; `retries` to
    `constant_delay.certify_constant_delays`."""
    import time

    from autopilot.control.constant_delay import certify_constant_delays
    inner = build(prefilter=True)
    t0 = time.perf_counter()
    cert = certify_constant_delays(inner.line_blocks(), range(checked_h + 1), rate_bound, progress, retries=retries)
    sec = time.perf_counter() - t0
    _save_certificate(path, inner, rate_bound, h, {"constant_solve_time_s": sec}, cert)
    report = verify(path)
    progress(f"{report}\nwrote {path} ({sec:.0f} s)")
    return report


def verify_tuning2_constant(path=TUNING2_CONSTANT_FILE, params=None):
    """Re-check the stored per-delay certificate of QP_TUNING 2's EKF-LQR in numpy on the loop
    rebuilt from the code (`constant_delay.constant_delay_report`); ValueError when the stored
    gains are not the ones the code builds (the certificate is then of another loop)."""
    return _verify_constant(path, tuning2_ekf_lqr, params)


def _verify_constant(path, build, params=None):
    """`verify_tuning2_constant` for the EKF-LQR `build(prefilter=True)`."""
    from autopilot.control.constant_delay import ConstantDelayCertificate, constant_delay_report
    inner = build(prefilter=True)
    with np.load(path, allow_pickle=False) as f:
        for name, X in (("K_z", inner.K_z), ("K_l", inner.K_l), ("L_ss", inner.L_ss)):
            if f[name].shape != X.shape or not np.allclose(f[name], X, rtol=1e-9, atol=1e-12 * np.abs(X).max()):
                raise ValueError(f"the stored certificate is of other gains ({name})")
        cert = ConstantDelayCertificate.from_arrays({k: f[k] for k in f.files if k.startswith("cd_")})
        rate_bound = float(f["rate_bound"])
    if cert is None:
        raise ValueError("no per-delay certificate stored")
    return constant_delay_report(cert, inner.line_blocks(params), rate_bound)


# --------------------------------------------------------------------------------------------
# QP_TUNING 3's EKF-LQR (docs/fault_tilt.md): QP_TUNING 2's delay line on the filtered angles
# --------------------------------------------------------------------------------------------
TUNING3_MODEL_DELAY = 19
"""D_m of QP_TUNING 3's EKF-LQR [steps of 1 ms] (QP_TUNING 2's: 18); weights from
`bench/ekf_tuning3_search.py` (docs/fault_tilt.md sec. 4)."""
TUNING3_Q_U = (1.74e5, 104.0, 1.74e5, 104.0, 8.71e3, 3.95)
"""Diagonal of QP_TUNING 3's LQR state weight Q_u (R_u = I) [1/rad^2, s^2/rad^2]: the roll/pitch
rate weight 3.5 times that of the hand-tuned set before (1e5, 30, 1e5, 30, 1.276e4, 10.42), which
with D_m 19 keeps the frozen roll/pitch loop stable at |psi_dot| = pi with 30 ms of delay."""
TUNING3_Q_D = 1.90e-4
"""q_d of the roll and pitch faults in QP_TUNING 3 [(N m)^2]."""
TUNING3_Q_D_PSI = 8.72e-4
"""q_d of the yaw fault in QP_TUNING 3 [(N m)^2]."""
TUNING3_Q_X = 1.26e-6
"""q_x of QP_TUNING 3 [rad^2, rad^2/s^2]."""
TUNING3_NOISE_VARIANCE = 6.22e-7
"""The angle noise variance QP_TUNING 3's EKF is designed for [rad^2]: about 18 times the
white-noise part the complementary filter leaves (QP_ATT_SRC 1, QP_ATT_TAU 0.5 s: (1.9e-4 rad)^2
= 3.5e-8; `autopilot.estimation.attitude_filter.filtered_noise_std`), against the paper's 3.5e-5."""
TUNING3_H = 30
"""Delays QP_TUNING 3's EKF-LQR is checked and flown for [steps of 1 ms] (its linear cascade's margin)."""
TUNING3_RATE_BOUND = np.pi
"""Rate box of its per-delay certificate [rad/s]: the largest yaw rate a parameter asks
(MPC_YAWRAUTO_MAX <= 180 deg/s); at 30 ms its frozen loop is unstable beyond about 4.6 rad/s."""
TUNING3_RETRIES = (0.97, 0.98, 0.99, 0.995, 0.998)
"""Gap fractions its certificate tries after the bisection (`constant_delay.certify_roll_pitch`:
near the edge the solver's answer is not monotone in lam)."""
TUNING3_CONSTANT_FILE = Path(__file__).resolve().parent / "designs" / "ekf_tuning3_constant.npz"
"""Its per-delay certificate, made by ``python -m autopilot.control.delay_design --ekf-tuning3``."""


def tuning3_ekf_lqr(prefilter: bool, **options) -> EkfLqrPredictor:
    """QP_TUNING 3's EKF-LQR: QP_TUNING 2's delay line with D_m = TUNING3_MODEL_DELAY, the LQR
    of TUNING3_Q_U, the noise TUNING3_Q_D, TUNING3_Q_D_PSI, TUNING3_Q_X and the measurement noise
    TUNING3_NOISE_VARIANCE of the filtered angles (QP_ATT_SRC 1); `options` to `EkfLqr`."""
    return delay_line_ekf_lqr(TUNING3_MODEL_DELAY, TUNING3_Q_U, prefilter, q_d=TUNING3_Q_D, q_d_psi=TUNING3_Q_D_PSI,
                              q_x=TUNING3_Q_X, noise_variance=TUNING3_NOISE_VARIANCE, **options)


def certify_tuning3_constant(path, progress=print):
    """`certify_tuning2_constant` for QP_TUNING 3's EKF-LQR, delays 0..TUNING3_H over the pi box
    TUNING3_RATE_BOUND (shrunk per delay where it fails), with TUNING3_RETRIES."""
    return _certify_constant(path, tuning3_ekf_lqr, TUNING3_H, TUNING3_RATE_BOUND, TUNING3_H, progress,
                             verify_tuning3_constant, retries=TUNING3_RETRIES)


def verify_tuning3_constant(path=TUNING3_CONSTANT_FILE, params=None):
    """`verify_tuning2_constant` for QP_TUNING 3's EKF-LQR."""
    return _verify_constant(path, tuning3_ekf_lqr, params)


# --------------------------------------------------------------------------------------------
# QP_TUNING 3's EKF-LQR in its lean mode (the gyro judged noisy, `EkfLqrPredictor.set_leaning`)
# --------------------------------------------------------------------------------------------
TUNING3_LEAN_FILE = Path(__file__).resolve().parent / "designs" / "ekf_tuning3_lean.npz"
"""The per-delay certificate of QP_TUNING 3's EKF-LQR in its lean mode over the designed law's
delays 0..TUNING3_H and pi box, made by ``python -m autopilot.control.delay_design --tuning3-lean``."""


def tuning3_ekf_lqr_lean(prefilter: bool, **options) -> EkfLqrPredictor:
    """QP_TUNING 3's EKF-LQR as it flies while the gyro is judged noisy: the yaw row of its K
    softened (`predictor_loop.lean_gains`) and its yaw fault process noise times LEAN_Q_D_PSI,
    the filter's steady-state gain that of this noise (the mode held: `set_leaning` switches the
    EKF's Q, its covariance follows)."""
    from autopilot.control.predictor_loop import lean_gains
    base = tuning3_ekf_lqr(prefilter)
    K, _ = lean_gains(base.K, base.K[:, (0, 2, 4)])
    return EkfLqrPredictor(TUNING3_MODEL_DELAY, K=K, model=base.model, prefilter=prefilter, q_d=TUNING3_Q_D,
                           q_d_psi=TUNING3_Q_D_PSI * LEAN_Q_D_PSI, q_x=TUNING3_Q_X,
                           noise_variance=TUNING3_NOISE_VARIANCE, **options)


def _save_certificate(path, inner, rate_bound: float, h: int, notes: dict, cert) -> None:
    """Write a per-delay certificate `cert` of the EKF-LQR `inner` to path (.npz, atomically: a
    temporary file replaced) with the gains it is of (K_z, K_l, L_ss), its rate bound [rad/s],
    h and `notes` (JSON)."""
    import json
    import os

    arrays = dict(K_z=inner.K_z, K_l=inner.K_l, L_ss=inner.L_ss, model_delay=np.int64(inner.model_delay),
                  rate_bound=np.float64(rate_bound), h=np.int64(h), notes_json=np.array(json.dumps(notes)),
                  **cert.arrays())
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def certify_tuning3_lean(path, progress=print):
    """The per-delay certificate (eq. (C1)) of QP_TUNING 3's lean EKF-LQR: the roll/pitch block is
    the designed one (the lean mode touches yaw only; its P_tau kept from TUNING3_CONSTANT_FILE,
    `constant_delay.yaw_recertified`: the steady-state gains' roll/pitch entries differ by round-off,
    ~1e-9 of the block), the yaw block's P_tau new; written with the gains (K_z, K_l, L_ss) and
    re-checked on the whole lean loop (`verify_tuning3_lean`)."""

    from autopilot.control.constant_delay import ConstantDelayCertificate, yaw_recertified
    inner = tuning3_ekf_lqr_lean(prefilter=True)
    with np.load(TUNING3_CONSTANT_FILE, allow_pickle=False) as f:
        base = ConstantDelayCertificate.from_arrays({k: f[k] for k in f.files if k.startswith("cd_")})
    cert = yaw_recertified(base, inner.line_blocks(), tuning3_ekf_lqr(prefilter=True).line_blocks(), rtol=1e-6)
    _save_certificate(path, inner, TUNING3_RATE_BOUND, TUNING3_H, {"roll_pitch_from": TUNING3_CONSTANT_FILE.name},
                      cert)
    report = verify_tuning3_lean(path)
    progress(f"{report}\nwrote {path}")
    return report


def verify_tuning3_lean(path=TUNING3_LEAN_FILE, params=None):
    """`verify_tuning2_constant` for QP_TUNING 3's lean EKF-LQR (`tuning3_ekf_lqr_lean`):
    ValueError when the stored gains are not the lean mode's as the code builds them."""
    return _verify_constant(path, tuning3_ekf_lqr_lean, params)
