"""Stability of the whole cascade for a gain set against the inner design in hand.

The cascade of Figure 2 is linearised at hover (method.md section 9a): the attitude model
A~, B, the translation x_dd = g theta, y_dd = -g phi, z_dd = dF_t / m (Euler-discretised like
the plant), the inner loop's own linear form, and the outer PI/P loops with eq. (10) at
small angles. The outer loops run every `outer_every` inner steps and hold their outputs,
so the exact linear model is the map over one outer period T_o:

    X_{j+1} = S^n O X_j

with O the outer update and S one inner step. The cascade is stable iff every eigenvalue of
S^n O lies inside the unit circle. Each eigenvalue lambda corresponds to a continuous decay
rate sigma = -ln|lambda| / T_o; the slowest one tells how close to the edge a gain set is.

The rule of thumb from the same analysis (x/y loops stable only if roughly
K_angle < k_p1 k_p2 / k_i2, before counting the inner loop's lag) is reported alongside.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.attitude_model import AttitudeModel
from autopilot.inner_loop import LinearInnerLoop
from autopilot.outer_loop import OuterGains
from sitl.params import TABLE2, QuadrotorParams

MARGINAL_DECAY_RATE = 0.05
"""Slowest decay rate [1/s] below which a stable cascade with an oscillatory slow mode is
called marginal (time constant over 20 s: slower than any of the paper's flights). A slow
real mode is only the PI integrator with a small k_i2, which settles without oscillating."""


@dataclass(frozen=True)
class CascadeReport:
    """Outcome of `check_cascade`.

    Attributes
    ----------
    spectral_radius : float
        max |lambda| of the outer-period map.
    slowest_decay_rate : float
        min over eigenvalues of -ln|lambda| / T_o [1/s]; negative when unstable.
    slowest_is_oscillatory : bool
        Whether the slowest mode is a complex pair.
    verdict : {"stable", "marginal", "unstable"}
    K_angle : tuple of float
        Angle entries of K for roll and pitch [N m/rad].
    rule_of_thumb_bound : float
        k_p1 k_p2 / k_i2: with the plain selector M the x/y loops need K_angle below it
        (NaN with the pre-filter, where it does not apply).
    """

    spectral_radius: float
    slowest_decay_rate: float
    slowest_is_oscillatory: bool
    verdict: str
    K_angle: tuple
    rule_of_thumb_bound: float

    @property
    def stable(self) -> bool:
        return self.verdict != "unstable"

    def describe(self) -> str:
        k = max(self.K_angle)
        text = (f"cascade {self.verdict}: spectral radius {self.spectral_radius:.6f} per T_o, "
                f"slowest decay {self.slowest_decay_rate:+.4f} 1/s")
        if not math.isnan(self.rule_of_thumb_bound):
            text += f"; K_angle {k:.2f} vs k_p1 k_p2/k_i2 = {self.rule_of_thumb_bound:.2f}"
        if self.verdict == "unstable":
            text += " -- these outer gains do not fit this inner loop: retune them"
        elif self.verdict == "marginal":
            text += " -- barely stable: expect a slowly decaying oscillation"
        elif self.slowest_decay_rate < MARGINAL_DECAY_RATE:
            text += f" (slow real integrator mode, time constant {1 / self.slowest_decay_rate:.0f} s)"
        return text


def cascade_matrices(inner: LinearInnerLoop, K: np.ndarray, gains: OuterGains, model: AttitudeModel,
                     params: QuadrotorParams = TABLE2, outer_every: int = 10):
    """The outer update O and the inner step S of the linearised cascade.

    State X = [x_a (6), p (3), v (3), s (n_s), I (3), e_prev (3), a_d (3), dF (1)]: attitude,
    position and velocity deviations, inner-loop state, PI integral and previous error, held
    angle set-points and held thrust deviation.

    Returns
    -------
    O, S : ndarray
        Square matrices of the state's size.
    """
    n_s = inner.Phi.shape[0]
    idx = {}
    sizes = (("xa", 6), ("p", 3), ("v", 3), ("s", n_s), ("I", 3), ("e", 3), ("ad", 3), ("dF", 1))
    start = 0
    for name, size in sizes:
        idx[name] = slice(start, start + size)
        start += size
    n = start
    Ts, g, m = model.Ts, params.g, params.m
    T_o = outer_every * Ts

    # One inner step with held a_d and dF: eq. (7) on the inner state, plant at hover.
    S = np.zeros((n, n))
    C = model.C
    xa, p, v, s, ad, dF = idx["xa"], idx["p"], idx["v"], idx["s"], idx["ad"], idx["dF"]
    # u = -H_u s + D_y C x_a + D_r a_d
    U = np.zeros((3, n))
    U[:, s] = -inner.H_u
    U[:, xa] = inner.D_y @ C
    U[:, ad] = inner.D_r
    S[xa, xa] = model.A_nom
    S[xa, :] += model.B @ U
    S[s, s] = inner.Phi
    S[s, xa] += inner.Gam_y @ C
    S[s, ad] += inner.Gam_r
    S[p, p] = np.eye(3)
    S[p, v] = Ts * np.eye(3)
    S[v, v] = np.eye(3)
    # x_dd = g theta, y_dd = -g phi, z_dd = dF / m
    S[v.start + 0, xa.start + 2] = Ts * g
    S[v.start + 1, xa.start + 0] = -Ts * g
    S[v.start + 2, dF.start] = Ts / m
    for name in ("I", "e", "ad", "dF"):
        S[idx[name], idx[name]] = np.eye(idx[name].stop - idx[name].start)

    # Outer update, eqs. (12), (11), (10) linearised, reference at zero: e = -p.
    O = np.eye(n)
    I_, e_ = idx["I"], idx["e"]
    O[I_, :] = 0.0
    O[I_, I_] = np.eye(3)
    O[I_, p] = -0.5 * T_o * np.eye(3)
    O[I_, e_] = 0.5 * T_o * np.eye(3)
    O[e_, :] = 0.0
    O[e_, p] = -np.eye(3)
    # v_d = k_p2 e + k_i2 I_new; u~ = k_p1 (v_d - v)
    Vd = gains.k_p2 * O[e_, :] + gains.k_i2 * O[I_, :]
    Ut = gains.k_p1 * (Vd - np.eye(n)[v, :])
    O[ad, :] = 0.0
    O[ad.start + 0, :] = -Ut[1] / g   # phi_d = -u~2 / g
    O[ad.start + 1, :] = Ut[0] / g    # theta_d = u~1 / g
    O[dF, :] = m * Ut[2]
    return O, S


def check_cascade(inner: LinearInnerLoop, K: np.ndarray, gains: OuterGains,
                  model: AttitudeModel | None = None, params: QuadrotorParams = TABLE2,
                  outer_every: int = 10) -> CascadeReport:
    """Eigenvalues of the linearised cascade over one outer period; see the module text."""
    model = model or AttitudeModel.from_params(params=params)
    O, S = cascade_matrices(inner, K, gains, model, params, outer_every)
    period = np.linalg.matrix_power(S, outer_every) @ O
    eig = np.linalg.eigvals(period)
    lam = np.abs(eig)
    rho = float(lam.max())
    T_o = outer_every * model.Ts
    with np.errstate(divide="ignore"):
        decay = -np.log(np.maximum(lam, 1e-300)) / T_o
    i = int(np.argmin(decay))
    slowest = float(decay[i])
    oscillatory = bool(abs(eig[i].imag) > 1e-9)
    if rho >= 1.0:
        verdict = "unstable"
    elif slowest < MARGINAL_DECAY_RATE and oscillatory:
        verdict = "marginal"
    else:
        verdict = "stable"
    # The rule of thumb is about the plain selector M; with the pre-filter it does not apply.
    plain = np.allclose(inner.D_r, np.eye(3))
    bound = (gains.k_p1 * gains.k_p2 / gains.k_i2 if gains.k_i2 != 0 else math.inf) if plain else math.nan
    return CascadeReport(rho, slowest, oscillatory, verdict, (float(K[0, 0]), float(K[1, 2])), bound)
