"""The air around the plant: mean wind, Dryden turbulence, discrete gusts, and the body drag
through which they act on the vehicle. Stepped with the plant at 1 kHz, compiled (numba).

Frames: the core's inertial frame, x East, y North, z Up (ENU, `autopilot.frames`); wind
directions as ArduPilot's SITL gives them (``SIM_WIND_DIR``: where the wind comes FROM, degrees
clockwise from North; ``SIM_WIND_DIR_Z``: degrees above the horizon, 90 a pure updraft).

Model (one step k of Ts; the vehicle's velocity v, the air's w_k, both ENU [m/s]):

    w_k     = w_mean + R_wind t_k + sum_i g_i(k Ts)                          (E1)
    a_drag  = -(k_lin (v - w_k) + k_quad |v - w_k| (v - w_k)) / m            (E2)

added to eq. (2)'s accelerations. (E2) is isotropic drag in the air-relative velocity: a linear
term, the rotor drag of Faessler, Franchi & Scaramuzza (IEEE RA-L 2018, identified in flight:
d_x 0.26, d_y 0.28 1/s; `quadwire.plant_config.DRAG_PER_KG` = 0.27 1/s times the mass, 0.135
N/(m/s) for Table 2), and a quadratic body drag 0.5 rho C_D A (`DRAG_CDA` = 0.01 m^2, an estimate
for Table 2's airframe: 0.0061 N/(m/s)^2). Steady tilt in a wind V: atan((k_lin V + k_quad V^2) /
(m g)), 9.6 deg at 5 m/s, 21.8 deg at 10 m/s. PX4 SIH's ``D = -KDV V`` (1 N/(m/s) per kg, a
simulator setting: 27 deg at 5 m/s) is ``drag_model: sih``.

Turbulence t_k = (u, v, w) in wind axes (u along the horizontal mean wind, v to its left,
w up; R_wind turns them into ENU) is the Dryden model of MIL-F-8785C (MIL-HDBK-1797 App. A) at
low altitude h (in feet, h < 1000 ft), intensities from W20, the wind speed at 20 ft (6 m):

    sigma_w = 0.1 W20,   sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4          (D1)
    L_w = h,             L_u = L_v = h / (0.177 + 0.000823 h)^1.2                        (D2)
    R_u(xi) = sigma_u^2 exp(-xi / L_u)                                                   (D3)
    R_v(xi) = sigma_v^2 (1 - xi / (2 L_v)) exp(-xi / L_v), R_w likewise with L_w         (D4)

the spatial correlations (D3, D4) turned into time by the frozen-field hypothesis, xi = V tau,
with V the mean wind speed (the hovering vehicle's airspeed; at least `V_MIN`). Each component
is its shaping filter's output, H_u(s) ~ 1/(1 + T s), H_v(s) ~ (1 + sqrt(3) T s)/(1 + T s)^2
with T = L / V, discretised exactly (zero-order hold of the state-transition matrix and the
exact covariance of the integrated white noise, Van Loan 1978), so the sampled process has
the correlations (D3, D4) at every lag, not only as Ts -> 0. The filters are fixed over a
flight: h is `Environment.turbulence_alt` (not the vehicle's altitude), V the mean wind speed.
At the default h = 5 m (16.4 ft, the shipped hovers' altitude) "moderate" (W20 = 30 kt, 15.4
m/s; MIL-HDBK-1797's low-altitude intensities) gives sigma_u = sigma_v = 3.0 m/s, sigma_w =
1.54 m/s, L_u = L_v = 36.6 m, L_w = 5 m: in a 5 m/s mean wind, a 60 % turbulence intensity and
correlation times L/V of 7.3 s (u, v) and 1 s (w).

The white noise is the plant's own seeded stream: a counter-based generator (SplitMix64 of the
seed and the step, Marsaglia's polar method), so step k's noise is a function of (seed, k) alone: the same in
the in-process and the split runs, whatever the order of the calls, bit for bit.

Gusts g_i: the "1-cosine" discrete gust (`quadwire.plant_config.Gust`).

Memory: the environment lives in one ENV_MEMORY record (`EnvironmentModel.memory`), part of
`sitl.plant.Plant.memory`, so the plant's compiled step reads and advances it in place, by name.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from scipy.linalg import expm, solve_discrete_lyapunov

from quadwire.plant_config import MAX_GUSTS, Environment

__all__ = ["EnvironmentModel", "air_velocity", "dryden_parameters", "environment_accel", "ENV_MEMORY",
           "V_MIN", "FT"]

FT = 0.3048
"""One foot [m] (MIL-F-8785C states h and L in feet)."""
V_MIN = 1.0
"""Smallest airspeed that turns the Dryden spatial correlations into time [m/s]."""

GUST = np.dtype([
    ("t_on", np.float64),           # onset [s]
    ("duration", np.float64),       # [s]
    ("peak", np.float64, (3,)),     # peak air velocity ENU [m/s]
])
"""One "1-cosine" gust of ENV_MEMORY."""
FILTER2 = np.dtype([
    ("phi", np.float64, (2, 2)),    # x <- Phi x + L n
    ("chol", np.float64, (3,)),     # L lower triangular: L_00, L_10, L_11
    ("c", np.float64, (2,)),        # y = C x
])
"""A second-order Dryden shaping filter's coefficients (v, w)."""
ENV_MEMORY = np.dtype([
    ("on", np.float64),             # 1.0: the environment acts (0: the paper's plant, nothing computed)
    ("wind", np.float64, (3,)),     # mean wind, ENU [m/s]
    ("k_lin", np.float64),          # drag coefficients [N/(m/s)]
    ("k_quad", np.float64),         #   [N/(m/s)^2]
    ("turb", np.float64),           # 1.0: turbulence on
    ("seed", np.float64),           # the noise stream's seed (an integer < 2^53, as a float)
    ("axes", np.float64, (4,)),     # wind axes -> ENU: unit vectors of u and v (horizontal: E, N each)
    ("a_u", np.float64),            # u: x <- a x + b n
    ("b_u", np.float64),
    ("filt_v", FILTER2),            # v's shaping filter
    ("filt_w", FILTER2),            # w's
    ("x_u", np.float64),            # filter states
    ("x_v", np.float64, (2,)),
    ("x_w", np.float64, (2,)),
    ("air", np.float64, (3,)),      # the air's velocity of the current step, ENU [m/s]: output
    ("n_gusts", np.float64),        # gusts in use
    ("gusts", GUST, (MAX_GUSTS,)),
])
"""The environment's kernel memory, one record read by name (`e.wind`); float64 throughout, in the
order of the flat vector it replaced (ENV_*), so the plant's memory keeps its bytes."""


def dryden_parameters(w20: float, h: float) -> tuple[float, float, float, float]:
    """Low-altitude Dryden intensities and length scales, eqs. (D1, D2).

    Parameters
    ----------
    w20 : float
        Wind speed at 20 ft (6.1 m) [m/s].
    h : float
        Altitude [m] (clamped to [10 ft, 1000 ft], the model's low-altitude range).

    Returns
    -------
    sigma_uv, sigma_w : float
        Standard deviations [m/s] of the horizontal and the vertical components.
    L_uv, L_w : float
        Length scales [m].
    """
    h_ft = min(max(h / FT, 10.0), 1000.0)
    base = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * w20
    return sigma_w / base ** 0.4, sigma_w, h_ft / base ** 1.2 * FT, h_ft * FT


def _second_order(sigma: float, T: float, Ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretisation of sigma-scaled (1 + sqrt(3) T s)/(1 + T s)^2 driven by white noise.

    Returns (Phi, L, C): x_{k+1} = Phi x_k + L n_k (n_k ~ N(0, I2)), y_k = C x_k, stationary
    var(y) = sigma^2 and corr(y_k, y_{k+j}) = (1 - j Ts / (2 T)) exp(-j Ts / T), eq. (D4).
    """
    p = 1.0 / T
    A = np.array([[0.0, 1.0], [-p * p, -2.0 * p]])
    B = np.array([[0.0], [1.0]])
    C = np.array([p * p, math.sqrt(3.0) * p])
    # Van Loan: expm([[-A, B B'], [0, A']] Ts) gives Phi = e^{A Ts} and Q = int e^{A t} B B' e^{A' t} dt.
    M = np.zeros((4, 4))
    M[:2, :2] = -A
    M[:2, 2:] = B @ B.T
    M[2:, 2:] = A.T
    E = expm(M * Ts)
    Phi = E[2:, 2:].T
    Q = Phi @ E[:2, 2:]
    Q = 0.5 * (Q + Q.T)
    P = solve_discrete_lyapunov(Phi, Q)
    gain = sigma / math.sqrt(C @ P @ C)
    return Phi, np.linalg.cholesky(Q), gain * C


class EnvironmentModel:
    """An `Environment` configuration as the kernel's record (`memory`: one ENV_MEMORY record).

    Parameters
    ----------
    env : Environment
    mass : float
        Vehicle mass [kg] (the default drag scales with it).
    Ts : float
        Plant step [s].
    seed : int
        The plant's seed; the turbulence stream is derived from it.
    """

    def __init__(self, env: Environment, mass: float, Ts: float, seed: int):
        self.env = env
        self.memory = np.zeros(1, ENV_MEMORY)
        """The kernel's record (the plant's copy once a `sitl.plant.Plant` holds it)."""
        if not env.active(mass):
            return  # the paper's plant: on 0, nothing else read
        e = self.memory[0]
        e["on"] = 1.0
        e["wind"] = _direction_enu(env.wind_speed, env.wind_dir_deg, env.wind_dir_z_deg)
        e["k_lin"], e["k_quad"] = env.drag(mass)
        frm = math.radians(env.wind_dir_deg)
        to_e, to_n = -math.sin(frm), -math.cos(frm)  # where the wind blows to (u axis)
        e["axes"] = (to_e, to_n, -to_n, to_e)  # u, then v = u turned left (z up)
        e["seed"] = float((int(seed) * 0x9E3779B1 + 0x5749_4E44) % (1 << 52))
        if env.turbulence > 0:
            e["turb"] = 1.0
            s_uv, s_w, L_uv, L_w = dryden_parameters(env.turbulence, env.turbulence_alt)
            V = max(env.wind_speed, V_MIN)
            a = math.exp(-Ts * V / L_uv)
            e["a_u"], e["b_u"] = a, s_uv * math.sqrt(1.0 - a * a)
            for name, sigma, L in (("filt_v", s_uv, L_uv), ("filt_w", s_w, L_w)):
                Phi, chol, C = _second_order(sigma, L / V, Ts)
                f = e[name]
                f["phi"] = Phi
                f["chol"] = chol[0, 0], chol[1, 0], chol[1, 1]
                f["c"] = C
            self.sigma = (s_uv, s_uv, s_w)
            self.length = (L_uv, L_uv, L_w)
            self.airspeed = V
            self._start_stationary(seed)
        e["n_gusts"] = len(env.gusts)
        for i, g in enumerate(env.gusts):
            gust = e["gusts"][i]
            gust["t_on"], gust["duration"] = g.t_on, g.duration
            gust["peak"] = _direction_enu(g.speed, g.dir_deg, 0.0) + np.array([0.0, 0.0, g.up])
        _air_of_step(self.memory, 0, Ts)  # the air of step 0, for readers before the first step

    @property
    def on(self) -> bool:
        """The environment acts (False: the paper's still air, nothing computed)."""
        return bool(self.memory[0]["on"] != 0.0)

    @property
    def air(self) -> np.ndarray:
        """The air's velocity of the current step, ENU [m/s] (a view of the kernel's record)."""
        return self.memory[0]["air"]

    def _start_stationary(self, seed: int) -> None:
        """Draw the filters' initial states from their stationary distribution (seeded), so
        the turbulence has its full intensity from t = 0, not after a transient."""
        e = self.memory[0]
        rng = np.random.Generator(np.random.PCG64([int(seed), 0x5749_4E44]))
        e["x_u"] = e["b_u"] / math.sqrt(1.0 - e["a_u"] ** 2) * rng.standard_normal()
        for filt, x in (("filt_v", "x_v"), ("filt_w", "x_w")):
            f = e[filt]
            L = f["chol"]
            chol = np.array([[L[0], 0.0], [L[1], L[2]]])
            P = solve_discrete_lyapunov(np.array(f["phi"]), chol @ chol.T)
            e[x] = np.linalg.cholesky(P) @ rng.standard_normal(2)


def _direction_enu(speed: float, from_deg: float, up_deg: float) -> np.ndarray:
    """ENU velocity [m/s] of air moving at `speed` from `from_deg` (clockwise from North),
    `up_deg` above the horizon (ArduPilot SIM_WIND_DIR, SIM_WIND_DIR_Z)."""
    frm, up = math.radians(from_deg), math.radians(up_deg)
    h = speed * math.cos(up)
    return np.array([-h * math.sin(frm), -h * math.cos(frm), speed * math.sin(up)])


_U64 = np.uint64


@numba.njit(cache=True)
def _splitmix(x):
    """SplitMix64 (Steele, Lea, Flood 2014) of a uint64: a counter-based uniform stream."""
    x = x + _U64(0x9E3779B97F4A7C15)
    z = x
    z = (z ^ (z >> _U64(30))) * _U64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> _U64(27))) * _U64(0x94D049BB133111EB)
    return z ^ (z >> _U64(31))


@numba.njit(cache=True)
def _uniform(h):
    """A SplitMix64 output as a float in [-1, 1) (53 bits; the signed conversion is one instruction)."""
    return float(np.int64(h >> _U64(11))) * (2.0 / 9007199254740992.0) - 1.0


@numba.njit(cache=True)
def _normal_pair(seed, k, i):
    """Standard normal numbers 2i and 2i+1 of step k of the stream `seed`: Marsaglia's polar
    method (1964) on SplitMix64 uniforms, both outputs independent. No trigonometry: ~3x cheaper
    than Box-Muller here; the rejection loop (21 % of pairs) is a function of (seed, k, i) too."""
    h = _splitmix(_U64(seed) * _U64(0x100000001B3) + _U64(k) * _U64(4) + _U64(i))
    while True:
        h = _splitmix(h)
        u = _uniform(h)
        h = _splitmix(h)
        v = _uniform(h)
        s = u * u + v * v
        if 0.0 < s < 1.0:
            break
    f = math.sqrt(-2.0 * math.log(s) / s)
    return u * f, v * f


@numba.njit(cache=True)
def air_velocity(e, k, Ts):
    """The air's velocity of step k, eq. (E1), into e.air (ENU [m/s]) of the ENV_MEMORY record e."""
    air = e.air
    wind = e.wind
    for i in range(3):
        air[i] = wind[i]
    if e.turb != 0.0:
        u = e.x_u
        c_v, x_v, axes = e.filt_v.c, e.x_v, e.axes
        lat = c_v[0] * x_v[0] + c_v[1] * x_v[1]
        air[0] += u * axes[0] + lat * axes[2]
        air[1] += u * axes[1] + lat * axes[3]
        c_w, x_w = e.filt_w.c, e.x_w
        air[2] += c_w[0] * x_w[0] + c_w[1] * x_w[1]
    t = k * Ts
    for g in range(int(e.n_gusts)):
        gust = e.gusts[g]
        s = t - gust.t_on
        if 0.0 <= s <= gust.duration:
            shape = 0.5 * (1.0 - math.cos(2.0 * math.pi * s / gust.duration))
            peak = gust.peak
            for i in range(3):
                air[i] += shape * peak[i]
    return air


@numba.njit(cache=True)
def _air_of_step(memory, k, Ts):
    """`air_velocity` of the one-record ENV_MEMORY array `memory` (for Python callers)."""
    air_velocity(memory[0], k, Ts)


@numba.njit(cache=True)
def _advance_filter(f, x, n1, n2):
    """x <- Phi x + L n of the second-order filter f (a FILTER2 record)."""
    phi, chol = f.phi, f.chol
    x0, x1 = x[0], x[1]
    x[0] = phi[0, 0] * x0 + phi[0, 1] * x1 + chol[0] * n1
    x[1] = phi[1, 0] * x0 + phi[1, 1] * x1 + chol[1] * n1 + chol[2] * n2


@numba.njit(cache=True)
def _advance_turbulence(e, k):
    """The shaping filters from step k to k+1 (exact discretisation, noise of step k: five of
    the six normal numbers of three polar-method pairs)."""
    # np.int64(...): a literal argument would compile one specialization per value (numba
    # specializes a call on a literal), three of `_normal_pair`
    seed = int(e.seed)
    a, b = _normal_pair(seed, k, np.int64(0))
    c, d = _normal_pair(seed, k, np.int64(1))
    e_, _f = _normal_pair(seed, k, np.int64(2))
    e.x_u = e.a_u * e.x_u + e.b_u * a
    _advance_filter(e.filt_v, e.x_v, b, c)
    _advance_filter(e.filt_w, e.x_w, d, e_)


@numba.njit(cache=True)
def environment_accel(x, k, Ts, mass, e, xdot):
    """Add the drag acceleration of step k, eq. (E2), to xdot[3:6] and advance the turbulence.

    Parameters
    ----------
    x : ndarray (12,)
        Plant state (STATE_FIELDS, ENU).
    k : int
        The step.
    Ts, mass : float
        Step [s], vehicle mass [kg].
    e : ENV_MEMORY record
        The environment (e.on must be 1).
    xdot : ndarray (12,)
        The state derivative of eqs. (1, 2), changed in place.
    """
    air = air_velocity(e, k, Ts)
    rx, ry, rz = x[3] - air[0], x[4] - air[1], x[5] - air[2]
    c = e.k_lin + e.k_quad * math.sqrt(rx * rx + ry * ry + rz * rz)
    xdot[3] -= c * rx / mass
    xdot[4] -= c * ry / mass
    xdot[5] -= c * rz / mass
    if e.turb != 0.0:
        _advance_turbulence(e, k)


@numba.njit(cache=True)
def sample_air(memory, k0, n, Ts, out):
    """The air's velocity of steps k0 .. k0+n-1 into out (n, 3) [m/s, ENU], advancing the
    turbulence of the one-record ENV_MEMORY array `memory` as the plant's steps do (for tests,
    plots and studies of the model alone)."""
    e = memory[0]
    for j in range(n):
        air = air_velocity(e, k0 + j, Ts)
        for i in range(3):
            out[j, i] = air[i]
        if e.turb != 0.0:
            _advance_turbulence(e, k0 + j)
    return out
