"""Reference trajectories of Section 3.4: Bernstein point-to-point segments and the lemniscate.

Two kinds of segment are chained by a piecewise :class:`Trajectory`:

* :class:`BernsteinSegment` -- eqs. (15)-(18): on ``[t0, t1]`` each coordinate is
  ``g . b(t)`` with the Bernstein basis of degree ``n_b`` (9 in the paper) in
  ``tau = (t - t0) / (t1 - t0)``. :meth:`BernsteinSegment.point_to_point` applies the paper's
  coefficient choice (first five coefficients ``p0``, last five ``p1``), which makes velocity,
  acceleration, jerk and snap vanish at both ends, so consecutive segments join C3 (in fact C4).
* :class:`LemniscateSegment` -- eq. (19): the lemniscate of Bernoulli of half-width ``n_a`` at
  constant altitude, with curve parameter ``s = w (t - t0)`` (the paper has ``w = 1`` rad/s).

Frame and units: the paper's inertial frame, z up; positions [m], times [s], velocities [m/s],
accelerations [m/s^2], jerk [m/s^3].

Notes on the printed equations
------------------------------
* Eq. (15) prints ``j in {1, ..., n_b}``; the basis vector (16) runs from ``b_{i,0}``, so the
  index set is ``{0, ..., n_b}`` (``n_b + 1`` coefficients, as in (17)).
* Eq. (19) starts at ``(x_c + n_a, y_c)`` with velocity ``(0, n_a w)`` and acceleration
  ``(-3 n_a w^2, 0)``: flown as printed after a hover it is a step in the velocity reference.
  :class:`LemniscateSegment` keeps the printed form by default; its optional ``ramp`` blends the
  angular rate smoothly from 0 to ``w`` (and back at the end) with the same degree-9 5/5
  Bernstein profile, which makes the junctions C3. This is an addition, not in the paper.
"""
from __future__ import annotations

import abc
import bisect
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "PAPER_DEGREE",
    "Segment",
    "BernsteinSegment",
    "LemniscateSegment",
    "Trajectory",
    "brake_segments",
    "bernstein_basis",
    "midpoint_speed_factor",
    "KinematicLimits",
    "LinearSegment",
    "state_segment",
    "segment_peaks",
    "within_limits",
    "plan_from_state",
    "rest_to_rest_duration",
    "cruise_segments",
]

#: Degree ``n_b`` of the Bernstein polynomials used in the paper (Section 3.4).
PAPER_DEGREE = 9


# ---------------------------------------------------------------------------------------------
# Bernstein machinery
# ---------------------------------------------------------------------------------------------
def bernstein_basis(n: int, tau: np.ndarray, sig: np.ndarray | None = None) -> np.ndarray:
    """Bernstein basis of degree ``n``, eq. (15), evaluated at many points.

    Parameters
    ----------
    n : int
        Degree (``n >= 0``).
    tau : array_like, shape (N,)
        Normalised time ``(t - t_{i-1}) / (t_i - t_{i-1})`` [-].
    sig : array_like, shape (N,), optional
        ``(t_i - t) / (t_i - t_{i-1})``; defaults to ``1 - tau``. Passing it computed from ``t_i``
        (as eq. (15) writes it) avoids the cancellation of ``1 - tau`` near ``tau = 1``.

    Returns
    -------
    ndarray, shape (N, n + 1)
        ``B[k, j] = C(n, j) tau_k^j sig_k^(n - j)``. All terms are non-negative on [0, 1], so the
        sum ``B @ g`` has no cancellation; at ``tau = 0`` and ``tau = 1`` it is exactly the first
        and last coefficient.
    """
    tau = np.asarray(tau, dtype=float)
    sig = 1.0 - tau if sig is None else np.asarray(sig, dtype=float)
    j = np.arange(n + 1)
    binom = np.array([math.comb(n, k) for k in range(n + 1)], dtype=float)
    return binom * tau[:, None] ** j * sig[:, None] ** (n - j)


def _derivative_coefficients(coeffs: np.ndarray, duration: float) -> list[np.ndarray]:
    """Coefficients of all time derivatives of a Bernstein polynomial.

    The k-th derivative of ``sum_j g_j B_{n,j}(tau)`` with ``tau = (t - t0)/T`` is
    ``n!/(n-k)! / T^k * sum_j (Delta^k g)_j B_{n-k,j}(tau)`` (forward differences ``Delta``).

    Returns
    -------
    list of ndarray
        Entry ``k`` (``k = 0..n``) has shape ``(n + 1 - k, dim)``.
    """
    n = coeffs.shape[0] - 1
    out = []
    for k in range(n + 1):
        scale = math.perm(n, k) / duration**k
        out.append(scale * np.diff(coeffs, n=k, axis=0))
    return out


def _eval_bernstein(dcoef: list[np.ndarray], tau: np.ndarray, sig: np.ndarray,
                    order: int) -> np.ndarray:
    """Evaluate value and derivatives ``0..order`` from precomputed derivative coefficients.

    Returns an array of shape ``(order + 1, N, dim)``; derivatives above the degree are zero.
    """
    n = len(dcoef) - 1
    dim = dcoef[0].shape[1]
    out = np.zeros((order + 1, tau.shape[0], dim))
    for k in range(min(order, n) + 1):
        out[k] = bernstein_basis(n - k, tau, sig) @ dcoef[k]
    return out


def midpoint_speed_factor(degree: int = PAPER_DEGREE) -> float:
    """Peak-speed factor of a point-to-point segment with the half/half coefficient rule.

    For odd ``n`` and the first ``(n+1)/2`` coefficients ``p0``, the rest ``p1``, the speed is
    largest at the midpoint, where it equals ``factor * |p1 - p0| / (t1 - t0)`` with
    ``factor = n C(n-1, (n-1)/2) / 2^(n-1)`` (``9 * 70 / 256 = 2.4609...`` for ``n = 9``). Use it
    to choose segment durations that respect a speed limit (the paper's remark after (18)).

    Parameters
    ----------
    degree : int
        Odd degree ``n``.

    Returns
    -------
    float
        The factor [-].
    """
    if degree < 1 or degree % 2 == 0:
        raise ValueError("the half/half rule needs an odd degree >= 1")
    m = (degree - 1) // 2
    return degree * math.comb(degree - 1, m) / 2.0 ** (degree - 1)


# ---------------------------------------------------------------------------------------------
# Segments
# ---------------------------------------------------------------------------------------------
class Segment(abc.ABC):
    """A smooth reference on a closed time interval ``[t0, t1]``.

    Subclasses implement :meth:`derivatives`. Outside ``[t0, t1]`` a segment extrapolates its own
    formula; clamping and holding is the job of :class:`Trajectory`.
    """

    t0: float
    t1: float

    @property
    def duration(self) -> float:
        """Length of the interval ``t1 - t0`` [s]."""
        return self.t1 - self.t0

    @abc.abstractmethod
    def derivatives(self, t: float | np.ndarray, order: int = 2) -> np.ndarray:
        """Position and its time derivatives up to ``order``.

        Parameters
        ----------
        t : float or array_like, shape (N,)
            Times [s].
        order : int
            Highest derivative (0 position, 1 velocity, 2 acceleration, 3 jerk, ...).

        Returns
        -------
        ndarray, shape (order + 1, N, 3)
            ``out[k]`` is the k-th derivative [m/s^k]; N = 1 for a scalar ``t``.
        """

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position [m], velocity [m/s] and acceleration [m/s^2] at ``t`` [s], each shape (3,)."""
        d = self.derivatives(t, 2)
        return d[0, 0].copy(), d[1, 0].copy(), d[2, 0].copy()

    @property
    def start_point(self) -> np.ndarray:
        """Position at ``t0`` [m], shape (3,)."""
        return self.derivatives(self.t0, 0)[0, 0]

    @property
    def end_point(self) -> np.ndarray:
        """Position at ``t1`` [m], shape (3,)."""
        return self.derivatives(self.t1, 0)[0, 0]


class BernsteinSegment(Segment):
    """Bernstein polynomial segment, eqs. (15)-(18).

    On ``t in [t0, t1]``, with ``tau = (t - t0)/(t1 - t0)`` and ``sig = (t1 - t)/(t1 - t0)``,

        p(t) = sum_{j=0}^{n} g_j C(n, j) tau^j sig^(n-j)

    per coordinate (eq. (18): ``x_d = g_x . b``, and likewise y and z). Derivatives use the
    Bernstein derivative formula: the k-th derivative has coefficients
    ``n!/(n-k)! Delta^k g / (t1 - t0)^k`` on the basis of degree ``n - k``.

    Parameters
    ----------
    t0, t1 : float
        Interval ``[t_{i-1}, t_i]`` [s], ``t1 > t0``.
    coeffs : array_like, shape (n + 1, 3)
        Coefficient matrix; column s in {x, y, z} is the vector ``g_{i,s}`` of eq. (17) [m].
        Any degree ``n >= 0`` is accepted; the paper uses ``n = 9``.

    See Also
    --------
    BernsteinSegment.point_to_point : the paper's 5/5 coefficient rule.
    """

    def __init__(self, t0: float, t1: float, coeffs: np.ndarray):
        t0 = float(t0)
        t1 = float(t1)
        if not (np.isfinite(t0) and np.isfinite(t1) and t1 > t0):
            raise ValueError(f"need finite t1 > t0, got t0={t0}, t1={t1}")
        g = np.array(coeffs, dtype=float)
        if g.ndim != 2 or g.shape[1] != 3 or g.shape[0] < 1:
            raise ValueError(f"coeffs must have shape (n+1, 3), got {g.shape}")
        if not np.all(np.isfinite(g)):
            raise ValueError("coeffs must be finite")
        self.t0 = t0
        self.t1 = t1
        self.coeffs = g
        self.coeffs.setflags(write=False)
        self._dcoef = _derivative_coefficients(g, t1 - t0)

    @property
    def degree(self) -> int:
        """Polynomial degree ``n_b``."""
        return self.coeffs.shape[0] - 1

    @classmethod
    def point_to_point(cls, t0: float, t1: float, p0: Sequence[float], p1: Sequence[float],
                       degree: int = PAPER_DEGREE) -> BernsteinSegment:
        """Rest-to-rest segment from ``p0`` to ``p1`` with the paper's coefficient choice.

        The first ``(n+1)/2`` coefficients equal ``p0`` and the last ``(n+1)/2`` equal ``p1``
        (five and five for ``n = 9``). Since the k-th derivative at ``tau = 0`` (``tau = 1``)
        depends only on ``g_0..g_k`` (``g_{n-k}..g_n``), derivatives 1 to ``(n-1)/2`` vanish at
        both ends (velocity, acceleration, jerk and snap for ``n = 9``), so consecutive segments
        are C3-continuous at the knots as eq. (18) requires.

        Parameters
        ----------
        t0, t1 : float
            Start and end time [s].
        p0, p1 : array_like, shape (3,)
            Start and end point [m].
        degree : int
            Odd degree ``n_b`` (default 9).

        Returns
        -------
        BernsteinSegment
        """
        if degree < 1 or degree % 2 == 0:
            raise ValueError("the half/half coefficient rule needs an odd degree >= 1")
        p0 = _as_point(p0, "p0")
        p1 = _as_point(p1, "p1")
        half = (degree + 1) // 2
        g = np.vstack([np.tile(p0, (half, 1)), np.tile(p1, (half, 1))])
        return cls(t0, t1, g)

    def derivatives(self, t: float | np.ndarray, order: int = 2) -> np.ndarray:
        """Position and time derivatives up to ``order``, eqs. (15)-(18).

        Parameters
        ----------
        t : float or array_like, shape (N,)
            Times [s]; outside ``[t0, t1]`` the polynomial is extrapolated.
        order : int
            Highest derivative.

        Returns
        -------
        ndarray, shape (order + 1, N, 3)
            ``out[k]`` in [m/s^k].
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        T = self.t1 - self.t0
        tau = (t - self.t0) / T
        sig = (self.t1 - t) / T
        return _eval_bernstein(self._dcoef, tau, sig, int(order))

    @property
    def start_point(self) -> np.ndarray:
        """Position at ``t0`` [m]: exactly the first coefficient row."""
        return self.coeffs[0].copy()

    @property
    def end_point(self) -> np.ndarray:
        """Position at ``t1`` [m]: exactly the last coefficient row."""
        return self.coeffs[-1].copy()

    def __repr__(self) -> str:
        return (f"BernsteinSegment(t0={self.t0}, t1={self.t1}, degree={self.degree}, "
                f"start={self.coeffs[0].tolist()}, end={self.coeffs[-1].tolist()})")


# Phase profile for the optional lemniscate ramp: H(u) = int_0^u h, where h is the degree-9 5/5
# smooth step (h = 0 -> 1 with four vanishing derivatives at each end). Integrating Bernstein
# polynomials, int_0^u B_{9,j} = (1/10) sum_{k>j} B_{10,k}(u), gives H's degree-10 coefficients
# (k - 5)/10 for k >= 6, 0 otherwise; H(1) = 1/2.
_RAMP_H = np.array([0, 0, 0, 0, 0, 0, 1, 2, 3, 4, 5], dtype=float)[:, None] / 10.0
_RAMP_DCOEF = _derivative_coefficients(_RAMP_H, 1.0)


def _ramp_profile(u: np.ndarray) -> np.ndarray:
    """``H(u), h(u), h'(u), h''(u)`` for ``u`` in [0, 1]; shape (4, N)."""
    return _eval_bernstein(_RAMP_DCOEF, u, 1.0 - u, 3)[:, :, 0]


class LemniscateSegment(Segment):
    """Lemniscate of Bernoulli at constant altitude, eq. (19).

    With the curve parameter ``s(t)``,

        x = x_c + n_a cos(s) / (1 + sin^2 s)
        y = y_c + n_a sin(s) cos(s) / (1 + sin^2 s)
        z = z_c

    and ``s = w (t - t0)`` (the printed eq. (19) is ``w = 1`` rad/s, ``x_c = y_c = 0``). The
    curve starts at ``(x_c + n_a, y_c)``, crosses the centre at ``s = pi/2 (mod pi)`` and has
    period ``2 pi / |w|`` [s]. Derivatives up to third order are analytic (quotient rule on
    ``N = f D`` with ``D = 1 + sin^2 s``, then the chain rule in ``s(t)``).

    Parameters
    ----------
    t0, t1 : float
        Interval [s], ``t1 > t0``.
    half_width : float
        ``n_a`` [m], > 0.
    center : array_like, shape (2,)
        ``(x_c, y_c)`` [m].
    altitude : float
        Constant ``z`` [m] (z up).
    rate : float
        Angular rate ``w`` [rad/s], non-zero; negative flies the curve the other way.
    ramp : float
        Optional blend time ``T_r`` [s] (default 0, the paper's form). If positive, the rate
        ``ds/dt`` rises from 0 to ``w`` over ``[t0, t0 + T_r]`` and falls back to 0 over
        ``[t1 - T_r, t1]`` along the degree-9 5/5 Bernstein smooth step, so velocity,
        acceleration and jerk are zero at both ends. The total phase is then
        ``w (t1 - t0 - T_r)``. Requires ``2 T_r <= t1 - t0``.
    """

    def __init__(self, t0: float, t1: float, half_width: float,
                 center: Sequence[float] = (0.0, 0.0), altitude: float = 0.0,
                 rate: float = 1.0, ramp: float = 0.0):
        t0 = float(t0)
        t1 = float(t1)
        if not (np.isfinite(t0) and np.isfinite(t1) and t1 > t0):
            raise ValueError(f"need finite t1 > t0, got t0={t0}, t1={t1}")
        if not (np.isfinite(half_width) and half_width > 0):
            raise ValueError("half_width must be positive")
        if not (np.isfinite(rate) and rate != 0.0):
            raise ValueError("rate must be finite and non-zero")
        ramp = float(ramp)
        if not (ramp >= 0.0 and 2.0 * ramp <= (t1 - t0) * (1 + 1e-12)):
            raise ValueError("ramp must satisfy 0 <= 2 ramp <= t1 - t0")
        c = np.asarray(center, dtype=float).reshape(-1)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError("center must be a finite 2-vector (x_c, y_c)")
        self.t0 = t0
        self.t1 = t1
        self.half_width = float(half_width)
        self.center = c
        self.altitude = float(altitude)
        self.rate = float(rate)
        self.ramp = ramp

    @classmethod
    def whole_periods(cls, t0: float, half_width: float, periods: float = 1.0,
                      center: Sequence[float] = (0.0, 0.0), altitude: float = 0.0,
                      rate: float = 1.0, ramp: float = 0.0) -> LemniscateSegment:
        """Segment flying ``periods`` times around the curve (phase ``2 pi periods``).

        The duration is ``2 pi periods / |w| + T_r`` [s]; the segment ends where it starts.
        """
        if not periods > 0:
            raise ValueError("periods must be positive")
        duration = 2.0 * math.pi * periods / abs(rate) + ramp
        return cls(t0, t0 + duration, half_width, center, altitude, rate, ramp)

    @property
    def period(self) -> float:
        """Period of the curve at the full rate, ``2 pi / |w|`` [s]."""
        return 2.0 * math.pi / abs(self.rate)

    def phase(self, t: float | np.ndarray) -> np.ndarray:
        """Curve parameter ``s`` and its time derivatives.

        Parameters
        ----------
        t : float or array_like, shape (N,)
            Times [s].

        Returns
        -------
        ndarray, shape (4, N)
            ``s`` [rad], ``ds/dt`` [rad/s], ``d2s/dt2`` [rad/s^2], ``d3s/dt3`` [rad/s^3].
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        w = self.rate
        tau = t - self.t0
        out = np.zeros((4, t.shape[0]))
        out[0] = w * tau
        out[1] = w
        Tr = self.ramp
        if Tr > 0.0:
            D = self.duration
            out[0] -= 0.5 * w * Tr
            m_in = tau < Tr
            if np.any(m_in):
                u = tau[m_in] / Tr
                H = _ramp_profile(u)
                out[0, m_in] = w * Tr * H[0]
                out[1, m_in] = w * H[1]
                out[2, m_in] = w * H[2] / Tr
                out[3, m_in] = w * H[3] / Tr**2
            m_out = (tau > D - Tr) & ~m_in
            if np.any(m_out):
                u = (self.t1 - t[m_out]) / Tr
                H = _ramp_profile(u)
                out[0, m_out] = w * (D - Tr) - w * Tr * H[0]
                out[1, m_out] = w * H[1]
                out[2, m_out] = -w * H[2] / Tr
                out[3, m_out] = w * H[3] / Tr**2
        return out

    @staticmethod
    def shape_derivatives(s: np.ndarray) -> np.ndarray:
        """Unit lemniscate ``(cos s, sin s cos s) / (1 + sin^2 s)`` and its s-derivatives.

        Parameters
        ----------
        s : array_like, shape (N,)
            Curve parameter [rad].

        Returns
        -------
        ndarray, shape (4, N, 2)
            ``out[k, :, 0]`` = d^k x / ds^k and ``out[k, :, 1]`` = d^k y / ds^k for half-width 1.

        Notes
        -----
        With ``D = 1 + sin^2 s = (3 - cos 2s)/2`` and ``f = N / D``, Leibniz on ``N = f D`` gives
        ``f' = (N' - f D')/D``, ``f'' = (N'' - 2 f' D' - f D'')/D`` and
        ``f''' = (N''' - 3 f'' D' - 3 f' D'' - f D''')/D``, with ``D' = sin 2s``,
        ``D'' = 2 cos 2s``, ``D''' = -4 sin 2s``; ``N_x = cos s`` and ``N_y = sin(2s)/2``.
        """
        s = np.asarray(s, dtype=float)
        c, sn = np.cos(s), np.sin(s)
        c2, s2 = np.cos(2 * s), np.sin(2 * s)
        D = 1.0 + sn * sn
        D1, D2, D3 = s2, 2.0 * c2, -4.0 * s2
        out = np.empty((4,) + s.shape + (2,))
        for col, N in ((0, (c, -sn, -c, sn)), (1, (0.5 * s2, c2, -2.0 * s2, -4.0 * c2))):
            f0 = N[0] / D
            f1 = (N[1] - f0 * D1) / D
            f2 = (N[2] - 2.0 * f1 * D1 - f0 * D2) / D
            f3 = (N[3] - 3.0 * f2 * D1 - 3.0 * f1 * D2 - f0 * D3) / D
            out[0, ..., col] = f0
            out[1, ..., col] = f1
            out[2, ..., col] = f2
            out[3, ..., col] = f3
        return out

    def derivatives(self, t: float | np.ndarray, order: int = 2) -> np.ndarray:
        """Position and time derivatives up to ``order`` (at most 3), eq. (19).

        Parameters
        ----------
        t : float or array_like, shape (N,)
            Times [s]; outside ``[t0, t1]`` the formulas are extrapolated.
        order : int
            Highest derivative, 0 to 3.

        Returns
        -------
        ndarray, shape (order + 1, N, 3)
            ``out[k]`` in [m/s^k]; the z column is the constant altitude and zeros.
        """
        order = int(order)
        if not 0 <= order <= 3:
            raise ValueError("LemniscateSegment provides derivatives up to order 3")
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ph = self.phase(t)
        f = self.shape_derivatives(ph[0])
        s1, s2, s3 = ph[1][:, None], ph[2][:, None], ph[3][:, None]
        out = np.zeros((order + 1, t.shape[0], 3))
        a = self.half_width
        out[0, :, :2] = self.center + a * f[0]
        out[0, :, 2] = self.altitude
        # Chain rule (Faa di Bruno) for x(s(t)).
        if order >= 1:
            out[1, :, :2] = a * f[1] * s1
        if order >= 2:
            out[2, :, :2] = a * (f[2] * s1**2 + f[1] * s2)
        if order >= 3:
            out[3, :, :2] = a * (f[3] * s1**3 + 3.0 * f[2] * s1 * s2 + f[1] * s3)
        return out

    def __repr__(self) -> str:
        return (f"LemniscateSegment(t0={self.t0}, t1={self.t1}, half_width={self.half_width}, "
                f"center={self.center.tolist()}, altitude={self.altitude}, rate={self.rate}, "
                f"ramp={self.ramp})")


# ---------------------------------------------------------------------------------------------
# Legs from a moving state, with velocity, acceleration and jerk limits (not in the paper)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class KinematicLimits:
    """Peak magnitudes a planned segment may reach (PX4's MPC_* limits).

    Attributes
    ----------
    v_xy, v_up, v_dn : float
        Horizontal speed, climb and descent speed [m/s].
    a_xy, a_up, a_dn : float
        Horizontal acceleration, upward and downward acceleration [m/s^2].
    j_xy, j_z : float
        Horizontal and vertical jerk [m/s^3].
    """

    v_xy: float
    v_up: float
    v_dn: float
    a_xy: float
    a_up: float
    a_dn: float
    j_xy: float
    j_z: float

    def as_array(self) -> np.ndarray:
        return np.array([self.v_xy, self.v_up, self.v_dn, self.a_xy, self.a_up, self.a_dn, self.j_xy, self.j_z])


class LinearSegment(Segment):
    """Constant velocity ``p0 + v (t - t0)`` on ``[t0, t1]`` (an offboard velocity target).

    Parameters
    ----------
    t0, t1 : float
        Interval [s].
    p0 : array_like (3,)
        Position at t0 [m].
    velocity : array_like (3,)
        [m/s].
    """

    def __init__(self, t0: float, t1: float, p0: Sequence[float], velocity: Sequence[float]):
        if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
            raise ValueError(f"need finite t1 > t0, got t0={t0}, t1={t1}")
        self.t0, self.t1 = float(t0), float(t1)
        self.p0 = _as_point(p0, "p0")
        self.velocity = _as_point(velocity, "velocity")

    def derivatives(self, t: float | np.ndarray, order: int = 2) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.zeros((int(order) + 1, t.shape[0], 3))
        out[0] = self.p0 + (t - self.t0)[:, None] * self.velocity
        if order >= 1:
            out[1] = self.velocity
        return out


def _state_coefficients(state, T: float, n: int = PAPER_DEGREE) -> np.ndarray:
    """First five coefficients ``g_0..g_4`` of a degree-n Bernstein segment of duration T [s]
    whose position, velocity, acceleration and jerk at its start are ``state = (p, v, a, j)``
    and whose snap there is zero.

    The k-th derivative at tau = 0 is ``n!/(n-k)! Delta^k g_0 / T^k``, so the forward
    differences are ``Delta^k g_0 = (n-k)!/n! T^k x^(k)(0)``, and ``g_k = sum_i C(k, i)
    Delta^i g_0``. With ``v = a = j = 0`` all five equal p (the paper's 5/5 rule).
    """
    p, v, a, j = (np.asarray(x, dtype=float) for x in state)
    d1 = v * T / n
    d2 = a * T**2 / (n * (n - 1))
    d3 = j * T**3 / (n * (n - 1) * (n - 2))
    return np.array([p, p + d1, p + 2 * d1 + d2, p + 3 * d1 + 3 * d2 + d3, p + 4 * d1 + 6 * d2 + 4 * d3])


def state_segment(t0: float, T: float, state, target=None, velocity=None) -> BernsteinSegment:
    """Degree-9 Bernstein segment (15)-(18) on ``[t0, t0 + T]`` that starts from a moving state.

    Start: position, velocity, acceleration and jerk of ``state = (p, v, a, j)`` (zero snap),
    so it joins the reference it replaces C3-continuously. End, by what is given:

    * ``target`` (3,) [m]: at rest there, ``g_5..g_9 = target`` (velocity, acceleration, jerk
      and snap zero), the paper's end condition;
    * ``velocity`` (3,) [m/s]: moving at that velocity with zero acceleration, jerk and snap
      (``g_5..g_9`` an arithmetic progression from ``g_4``), wherever that is;
    * neither: at rest at ``g_4`` (a stop: the velocity falls monotonically from v to 0, each
      coordinate's Bernstein velocity coefficients being v, ..., v + ..., 0, 0, 0, 0, 0 for a
      state without acceleration).

    With ``v = a = j = 0`` and a target this is exactly `BernsteinSegment.point_to_point`.
    """
    target = None if target is None else _as_point(target, "target")
    velocity = None if velocity is None else _as_point(velocity, "velocity")
    return BernsteinSegment(t0, t0 + T, _segment_coefficients(state, T, target, velocity))


def _segment_coefficients(state, T: float, target, velocity) -> np.ndarray:
    """The (10, 3) coefficients of `state_segment` (target / velocity arrays or None)."""
    n = PAPER_DEGREE
    head = _state_coefficients(state, T, n)
    if target is not None:
        tail = np.broadcast_to(target, (5, 3))
    elif velocity is not None:
        tail = head[4] + np.arange(1, 6)[:, None] * (velocity * (T / n))
    else:
        tail = np.broadcast_to(head[4], (5, 3))
    return np.vstack([head, tail])


_PEAK_GRID = np.linspace(0.0, 1.0, 129)
_PEAK_BASIS = {k: bernstein_basis(PAPER_DEGREE - k, _PEAK_GRID) for k in (1, 2, 3)}
_PEAK_OPS = {k: math.perm(PAPER_DEGREE, k) * _PEAK_BASIS[k] @ np.diff(np.eye(PAPER_DEGREE + 1), n=k, axis=0)
             for k in (1, 2, 3)}
"""k-th derivative on the grid of a degree-9 segment of unit duration: _PEAK_OPS[k] @ coeffs."""
_PEAK_STACK = np.vstack([_PEAK_OPS[1], _PEAK_OPS[2], _PEAK_OPS[3]])
_NG = _PEAK_GRID.shape[0]


def segment_peaks(coeffs: np.ndarray, T: float) -> np.ndarray:
    """Peaks of a degree-9 Bernstein segment's derivatives, from its derivative polynomials
    evaluated on 129 points of [0, 1].

    Returns
    -------
    ndarray (8,)
        In the order of `KinematicLimits`: horizontal speed, climb, descent speed [m/s];
        horizontal, upward, downward acceleration [m/s^2]; horizontal, vertical jerk [m/s^3].
    """
    g = np.asarray(coeffs, dtype=float)
    if g.shape != (PAPER_DEGREE + 1, 3):
        raise ValueError(f"a degree-{PAPER_DEGREE} segment's (10, 3) coefficients expected, got {g.shape}")
    d = _PEAK_STACK @ g
    xy = np.hypot(d[:, 0], d[:, 1])
    z = d[:, 2]
    n = _NG
    v, a, j = 1.0 / T, 1.0 / T**2, 1.0 / T**3
    return np.array([xy[:n].max() * v, max(z[:n].max(), 0.0) * v, max(-z[:n].min(), 0.0) * v,
                     xy[n:2 * n].max() * a, max(z[n:2 * n].max(), 0.0) * a, max(-z[n:2 * n].min(), 0.0) * a,
                     xy[2 * n:].max() * j, np.abs(z[2 * n:]).max() * j])


def within_limits(peaks: np.ndarray, limits: KinematicLimits | np.ndarray, slack: float = 1e-6) -> bool:
    """All peaks (`segment_peaks`) at most the limits times (1 + slack)."""
    lim = limits.as_array() if isinstance(limits, KinematicLimits) else limits
    return bool(np.all(peaks <= lim * (1.0 + slack)))


def _effective_limits(state, limits: KinematicLimits) -> np.ndarray:
    """The limits, raised to what the start state already has (a leg that starts faster than a
    lowered speed limit may keep its start speed: no jump to get under the limit)."""
    _, v, a, j = (np.asarray(x, dtype=float) for x in state)
    now = np.array([math.hypot(v[0], v[1]), max(v[2], 0.0), max(-v[2], 0.0), math.hypot(a[0], a[1]),
                    max(a[2], 0.0), max(-a[2], 0.0), math.hypot(j[0], j[1]), abs(j[2])])
    return np.maximum(limits.as_array(), now * (1.0 + 1e-9))


def plan_from_state(t0: float, state, limits: KinematicLimits, target=None, velocity=None,
                    t_min: float = 0.1, t_max: float = 600.0) -> tuple[BernsteinSegment, bool]:
    """The shortest `state_segment` (to `target`, to `velocity`, or a stop) whose peak speed,
    acceleration and jerk respect `limits` (checked on its derivative polynomials), and whether
    one does.

    The duration is searched upwards from t_min by factors of 1.15, then refined by bisection
    against the last infeasible value (to 0.1 %). The peaks are not monotone in T when the state moves
    away from the target or accelerates (a longer segment keeps the initial acceleration
    longer), so the first feasible duration is taken; if none up to t_max is feasible (a state
    whose acceleration and jerk drive it on, or a reversal one segment cannot make within the
    limits: brake first), the duration with the smallest largest peak/limit ratio and False.
    """
    lim = _effective_limits(state, limits)
    target = None if target is None else _as_point(target, "target")
    velocity = None if velocity is None else _as_point(velocity, "velocity")

    def peaks(T):
        return segment_peaks(_segment_coefficients(state, T, target, velocity), T)

    T_prev, T = None, max(float(t_min), 1e-3)
    best_T, best_ratio = T, math.inf
    while T <= t_max:
        pk = peaks(T)
        ratio = float(np.max(pk / lim))
        if ratio <= 1.0 + 1e-6:
            if T_prev is not None:
                lo, hi = T_prev, T
                for _ in range(8):   # 1.15 ** (1 / 256): 0.05 %
                    mid = 0.5 * (lo + hi)
                    if float(np.max(peaks(mid) / lim)) <= 1.0 + 1e-6:
                        hi = mid
                    else:
                        lo = mid
                T = hi
            return state_segment(t0, T, state, target, velocity), True
        if ratio < best_ratio:
            best_T, best_ratio = T, ratio
        T_prev, T = T, T * 1.15
    return state_segment(t0, best_T, state, target, velocity), False


_UNIT_PEAKS = segment_peaks(np.outer([0.0] * 5 + [1.0] * 5, [1.0, 0.0, 0.0]), 1.0)[[0, 3, 6]]
"""Peak speed, acceleration and jerk of a unit-length, unit-time 5/5 segment (the speed one is
`midpoint_speed_factor`)."""


def rest_to_rest_duration(p0, p1, limits: KinematicLimits, t_min: float = 0.0) -> float:
    """Shortest duration [s] of a 5/5 segment from p0 to p1 [m] within `limits`: its peaks scale
    as L/T, L/T^2, L/T^3 (L the horizontal or vertical distance), so T is the largest of the
    nine bounds (and t_min)."""
    p0, p1 = _as_point(p0, "p0"), _as_point(p1, "p1")
    cv, ca, cj = _UNIT_PEAKS
    L = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
    dz = p1[2] - p0[2]
    v_z = limits.v_up if dz > 0 else limits.v_dn
    T = float(t_min)
    # A 5/5 profile accelerates and decelerates equally: vertically both limits apply.
    a_z = min(limits.a_up, limits.a_dn)
    for dist, v, a, j in ((L, limits.v_xy, limits.a_xy, limits.j_xy), (abs(dz), v_z, a_z, limits.j_z)):
        if dist > 0:
            T = max(T, cv * dist / v, math.sqrt(ca * dist / a), (cj * dist / j) ** (1.0 / 3.0))
    return T


# ---------------------------------------------------------------------------------------------
# Piecewise trajectory
# ---------------------------------------------------------------------------------------------
def _as_point(p, name: str) -> np.ndarray:
    p = np.asarray(p, dtype=float).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be a finite 3-vector [m]")
    return p


class Trajectory:
    """Segments chained in time, with holds before, between and after them.

    * ``t < t0`` of the first segment: hold the first segment's start point.
    * inside a segment ``[t0_i, t1_i)``: the segment's formula.
    * in a gap ``[t1_i, t0_{i+1})`` and after the last segment: hold the end point of the
      previous segment.

    Holds have zero velocity, acceleration and jerk. Sampling is right-continuous: at a knot the
    later piece is used (``side="left"`` in :meth:`evaluate` gives the left limit).

    Parameters
    ----------
    segments : iterable of Segment, optional
        In time order, non-overlapping (``t0_{i+1} >= t1_i``).
    """

    def __init__(self, segments: Iterable[Segment] = ()):
        self._segments: list[Segment] = []
        for seg in segments:
            self.append(seg)

    # -- construction -------------------------------------------------------------------------
    def append(self, segment: Segment) -> Trajectory:
        """Append a segment that starts at or after the current end; returns ``self``."""
        if not isinstance(segment, Segment):
            raise TypeError("segment must be a Segment")
        if self._segments and segment.t0 < self._segments[-1].t1:
            raise ValueError(f"segment starts at {segment.t0} s, before the current end "
                             f"{self._segments[-1].t1} s")
        self._segments.append(segment)
        self._rebuild()
        return self

    @classmethod
    def from_waypoints(cls, times: Sequence[float], points: np.ndarray,
                       degree: int = PAPER_DEGREE) -> Trajectory:
        """Rest-to-rest Bernstein segments between consecutive waypoints, eqs. (15)-(18).

        Parameters
        ----------
        times : array_like, shape (M,)
            Strictly increasing knot times ``t_0 < t_1 < ... < t_{M-1}`` [s], ``M >= 2``.
        points : array_like, shape (M, 3)
            Waypoints [m]; segment i goes from ``points[i]`` to ``points[i+1]`` on
            ``[times[i], times[i+1]]`` with the 5/5 coefficient rule.
        degree : int
            Odd Bernstein degree (default 9).

        Returns
        -------
        Trajectory
        """
        t = np.asarray(times, dtype=float).reshape(-1)
        P = np.asarray(points, dtype=float)
        if t.shape[0] < 2 or P.shape != (t.shape[0], 3):
            raise ValueError("need M >= 2 times and points of shape (M, 3)")
        if not np.all(np.diff(t) > 0):
            raise ValueError("times must be strictly increasing")
        return cls(BernsteinSegment.point_to_point(t[i], t[i + 1], P[i], P[i + 1], degree)
                   for i in range(t.shape[0] - 1))

    def append_point_to_point(self, t1: float, p1: Sequence[float], t0: float | None = None,
                              degree: int = PAPER_DEGREE) -> Trajectory:
        """Append a 5/5 Bernstein segment from the current end point to ``p1``.

        Parameters
        ----------
        t1 : float
            Arrival time [s].
        p1 : array_like, shape (3,)
            Target point [m].
        t0 : float, optional
            Departure time [s]; defaults to the current end time (no gap).
        degree : int
            Odd degree (default 9).
        """
        if not self._segments:
            raise ValueError("empty trajectory: use from_waypoints or append a segment first")
        t0 = self.t_end if t0 is None else float(t0)
        return self.append(BernsteinSegment.point_to_point(t0, t1, self.end_point, p1, degree))

    def append_lemniscate(self, half_width: float, periods: float | None = 1.0,
                          duration: float | None = None, rate: float = 1.0,
                          t0: float | None = None, center: Sequence[float] | None = None,
                          altitude: float | None = None, ramp: float = 0.0) -> Trajectory:
        """Append a lemniscate segment, eq. (19).

        Parameters
        ----------
        half_width : float
            ``n_a`` [m].
        periods : float, optional
            Number of turns around the curve; duration ``2 pi periods / |w| + T_r``. Ignored if
            ``duration`` is given.
        duration : float, optional
            Segment duration [s] (overrides ``periods``).
        rate : float
            ``w`` [rad/s] (1 in the paper).
        t0 : float, optional
            Start time [s]; defaults to the current end time.
        center : array_like, shape (2,), optional
            ``(x_c, y_c)`` [m]. By default chosen so the curve starts at the current end point,
            ``center = end_point[:2] - (n_a, 0)``. An explicit centre whose start point differs
            from the current end makes a position step in the reference.
        altitude : float, optional
            ``z`` [m]; defaults to the current end point's altitude.
        ramp : float
            Rate blend time ``T_r`` [s], see :class:`LemniscateSegment` (0: as printed).
        """
        if self._segments:
            end = self.end_point
            t0 = self.t_end if t0 is None else float(t0)
        else:
            if center is None or altitude is None or t0 is None:
                raise ValueError("on an empty trajectory give t0, center and altitude")
            end = None
        if center is None:
            center = end[:2] - np.array([half_width, 0.0])
        if altitude is None:
            altitude = float(end[2])
        if duration is None:
            if periods is None:
                raise ValueError("give periods or duration")
            seg = LemniscateSegment.whole_periods(t0, half_width, periods, center, altitude,
                                                  rate, ramp)
        else:
            seg = LemniscateSegment(t0, t0 + float(duration), half_width, center, altitude,
                                    rate, ramp)
        return self.append(seg)

    def _rebuild(self) -> None:
        segs = self._segments
        self._starts = np.array([s.t0 for s in segs])
        self._ends = np.array([s.t1 for s in segs])
        self._start_list = self._starts.tolist()
        self._start_points = np.array([s.start_point for s in segs])
        self._end_points = np.array([s.end_point for s in segs])

    # -- properties ---------------------------------------------------------------------------
    @property
    def segments(self) -> tuple[Segment, ...]:
        """The segments in time order."""
        return tuple(self._segments)

    def _require(self) -> None:
        if not self._segments:
            raise ValueError("the trajectory has no segments")

    @property
    def t_start(self) -> float:
        """Start time of the first segment [s]."""
        self._require()
        return float(self._starts[0])

    @property
    def t_end(self) -> float:
        """End time of the last segment [s]; after it the trajectory holds its last point."""
        self._require()
        return float(self._ends[-1])

    @property
    def duration(self) -> float:
        """``t_end - t_start`` [s], gaps included."""
        return self.t_end - self.t_start

    @property
    def knots(self) -> np.ndarray:
        """Sorted distinct segment boundary times [s], shape (K,)."""
        self._require()
        return np.unique(np.concatenate([self._starts, self._ends]))

    @property
    def start_point(self) -> np.ndarray:
        """Position held before the first segment [m], shape (3,)."""
        self._require()
        return self._start_points[0].copy()

    @property
    def end_point(self) -> np.ndarray:
        """Position held after the last segment [m], shape (3,)."""
        self._require()
        return self._end_points[-1].copy()

    # -- sampling -----------------------------------------------------------------------------
    def evaluate(self, times: float | np.ndarray, order: int = 2,
                 side: str = "right") -> np.ndarray:
        """Position and time derivatives up to ``order`` on a grid (vectorised).

        Parameters
        ----------
        times : float or array_like, shape (N,)
            Times [s], any order; times outside the segments give holds.
        order : int
            Highest derivative (3 is the highest every segment type provides).
        side : {"right", "left"}
            ``"right"`` (the default, what :meth:`sample` uses): at a knot, the piece that starts
            there. ``"left"``: the left limit, the piece that ends there.

        Returns
        -------
        ndarray, shape (order + 1, N, 3)
            ``out[k]`` in [m/s^k].
        """
        self._require()
        if side not in ("right", "left"):
            raise ValueError("side must be 'right' or 'left'")
        t = np.atleast_1d(np.asarray(times, dtype=float))
        if t.ndim != 1:
            raise ValueError("times must be a scalar or 1-D")
        order = int(order)
        out = np.zeros((order + 1, t.shape[0], 3))
        idx = np.searchsorted(self._starts, t, side=side) - 1
        safe = np.maximum(idx, 0)
        if side == "right":
            inside = (idx >= 0) & (t < self._ends[safe])
        else:
            inside = (idx >= 0) & (t <= self._ends[safe])
        # Holds: before the first segment the first start point, otherwise the previous end.
        out[0] = np.where((idx < 0)[:, None], self._start_points[0], self._end_points[safe])
        for k in np.unique(idx[inside]):
            m = inside & (idx == k)
            out[:, m] = self._segments[k].derivatives(t[m], order)
        return out

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference at one time.

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        p, v, a : ndarray, each shape (3,)
            Position [m], velocity [m/s], acceleration [m/s^2].
        """
        self._require()
        t = float(t)
        k = bisect.bisect_right(self._start_list, t) - 1
        if k < 0:
            return self._start_points[0].copy(), np.zeros(3), np.zeros(3)
        seg = self._segments[k]
        if t >= seg.t1:
            return self._end_points[k].copy(), np.zeros(3), np.zeros(3)
        return seg.sample(t)

    def sample_grid(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference on a time grid (vectorised; e.g. the 10 ms outer-loop grid).

        Parameters
        ----------
        times : array_like, shape (N,)
            Times [s].

        Returns
        -------
        P, V, A : ndarray, each shape (N, 3)
            Positions [m], velocities [m/s], accelerations [m/s^2]; row i equals
            ``sample(times[i])``.
        """
        d = self.evaluate(times, 2)
        return d[0], d[1], d[2]

    def positions(self, times: np.ndarray) -> np.ndarray:
        """Positions alone on a time grid, shape (N, 3) [m]: `sample_grid`'s P to the bit (every
        segment computes its position independently of the derivatives) at a third of its cost."""
        return self.evaluate(times, 0)[0]

    def __len__(self) -> int:
        return len(self._segments)

    def __repr__(self) -> str:
        if not self._segments:
            return "Trajectory([])"
        return f"Trajectory({len(self._segments)} segments, {self.t_start} s .. {self.t_end} s)"


# ---------------------------------------------------------------------------------------------
# Cruise legs: accelerate, hold the cruise speed, brake (the vehicle's legs; not in the paper)
# ---------------------------------------------------------------------------------------------
def _speed_along(u: np.ndarray, v_xy: float, v_up: float, v_dn: float) -> float:
    """Largest speed [m/s] along the unit direction u within the horizontal, climb and descent
    limits."""
    s = math.inf
    h = math.hypot(u[0], u[1])
    if h > 1e-12:
        s = min(s, v_xy / h)
    if u[2] > 1e-12:
        s = min(s, v_up / u[2])
    elif u[2] < -1e-12:
        s = min(s, v_dn / -u[2])
    return s


def cruise_segments(t0: float, p0, p1, limits: KinematicLimits, t_min: float = 0.2) -> list[Segment]:
    """A rest-to-rest leg from p0 to p1 [m] flown as PX4 flies one: accelerate to the cruise
    speed, hold it, brake to rest at p1.

    The acceleration is a degree-9 Bernstein segment from rest to the cruise velocity along the
    leg (`plan_from_state`, within the speed, acceleration and jerk limits), the cruise a
    :class:`LinearSegment`, the braking the acceleration mirrored in time (the same duration and
    peaks; vertically the smaller of the upward and downward acceleration limits applies to
    both). The junctions are C3 (zero acceleration, jerk and snap at cruise speed). A leg too
    short to reach the cruise speed accelerates to the highest speed it can still brake from
    (bisection, 0.1 %), with no cruise between. Starts at t0 [s].
    """
    p0, p1 = _as_point(p0, "p0"), _as_point(p1, "p1")
    d = p1 - p0
    D = float(np.linalg.norm(d))
    if D < 1e-9:
        return []
    u = d / D
    a_z = min(limits.a_up, limits.a_dn)
    lim = KinematicLimits(limits.v_xy, limits.v_up, limits.v_dn, limits.a_xy, a_z, a_z, limits.j_xy, limits.j_z)
    rest = (p0, np.zeros(3), np.zeros(3), np.zeros(3))

    def accelerate(speed):
        seg, _ = plan_from_state(t0, rest, lim, velocity=speed * u, t_min=t_min)
        return seg, float(np.dot(seg.end_point - p0, u))

    v_c = _speed_along(u, lim.v_xy, lim.v_up, lim.v_dn)
    acc, d_a = accelerate(v_c)
    if 2.0 * d_a > D:
        lo, hi = 0.0, v_c
        best = None
        while hi - lo > 1e-3 * v_c:
            mid = 0.5 * (lo + hi)
            seg, dist = accelerate(mid)
            if 2.0 * dist <= D:
                lo, best = mid, (seg, dist)
            else:
                hi = mid
        if best is None:
            T = rest_to_rest_duration(p0, p1, limits, t_min)
            return [BernsteinSegment.point_to_point(t0, t0 + T, p0, p1)]
        v_c, (acc, d_a) = lo, best
    T_a = acc.t1 - acc.t0
    t_c = (D - 2.0 * d_a) / v_c
    segments: list[Segment] = [acc]
    t = acc.t1
    if t_c > 1e-6:
        segments.append(LinearSegment(t, t + t_c, acc.end_point, v_c * u))
        t += t_c
    brake_start = p1 - d_a * u
    segments.append(state_segment(t, T_a, (brake_start, v_c * u, np.zeros(3), np.zeros(3)), target=p1))
    return segments


def _cubic_coefficients(state, T: float, n: int = PAPER_DEGREE) -> np.ndarray:
    """The n + 1 Bernstein coefficients of the cubic that starts from ``state = (p, v, a, j)``
    and keeps its jerk for T [s] (exact: a cubic is a degree-n polynomial; `_state_coefficients`'
    forward differences, the fourth and higher zero)."""
    p, v, a, j = (np.asarray(x, dtype=float) for x in state)
    d = (v * T / n, a * T**2 / (n * (n - 1)), j * T**3 / (n * (n - 1) * (n - 2)))
    return np.array([p + sum(math.comb(m, i + 1) * d[i] for i in range(3)) for m in range(n + 1)])


def brake_segments(t0: float, state, limits: KinematicLimits) -> list[BernsteinSegment]:
    """A stop from ``state = (p, v, 0, 0)`` at t0 [s] as PX4's position controller brakes: along
    the velocity, the jerk-limited profile of least time (jerk -J to the deceleration A, A held,
    jerk +J to rest), so it comes to rest after ``s^2 / (2 A) + s A / (2 J)`` [m] (s = |v|; for
    s < A^2 / J the deceleration peaks at sqrt(s J) below A and it rests after s sqrt(s / J)).

    A and J are the largest deceleration and jerk along the velocity within the horizontal
    (a_xy, j_xy) and vertical (the smaller of a_up and a_dn, j_z) limits; the speed limits do
    not bound a stop (a state faster than them slows down from where it is). Each phase is a
    cubic, so three degree-9 Bernstein segments (two when A is not reached), C2 at their joints
    (the jerk steps, as PX4's jerk-limited trajectory's). [] for a state at rest.
    """
    p0, v0 = (np.asarray(x, dtype=float) for x in state[:2])
    s0 = float(np.linalg.norm(v0))
    if s0 < 1e-9:
        return []
    u = v0 / s0
    h, w = math.hypot(u[0], u[1]), abs(u[2])
    a_z = min(limits.a_up, limits.a_dn)
    A = min(limits.a_xy / h if h > 1e-12 else math.inf, a_z / w if w > 1e-12 else math.inf)
    J = min(limits.j_xy / h if h > 1e-12 else math.inf, limits.j_z / w if w > 1e-12 else math.inf)
    if s0 <= A * A / J:   # the deceleration peaks at sqrt(s0 J) < A
        t_jerk, t_hold = math.sqrt(s0 / J), 0.0
    else:
        t_jerk, t_hold = A / J, s0 / A - A / J
    phases = [(t_jerk, -J), (t_hold, 0.0), (t_jerk, J)]
    out: list[BernsteinSegment] = []
    t, p, v, a = float(t0), p0, s0, 0.0          # along u
    for T, jerk in phases:
        if T <= 1e-9:
            continue
        seg_state = (p, v * u, a * u, jerk * u)
        out.append(BernsteinSegment(t, t + T, _cubic_coefficients(seg_state, T)))
        p = p + (v * T + a * T**2 / 2 + jerk * T**3 / 6) * u
        v, a, t = v + a * T + jerk * T**2 / 2, a + jerk * T, t + T
    return out
