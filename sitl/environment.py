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

Memory: the environment lives in one float64 vector (layout ENV_*, `EnvironmentModel.vector`),
part of `sitl.plant.Plant.memory`, so the plant's compiled step reads and advances it in place.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from scipy.linalg import expm, solve_discrete_lyapunov

from quadwire.plant_config import MAX_GUSTS, Environment

__all__ = ["EnvironmentModel", "air_velocity", "dryden_parameters", "environment_accel", "ENV_SIZE",
           "V_MIN", "FT"]

FT = 0.3048
"""One foot [m] (MIL-F-8785C states h and L in feet)."""
V_MIN = 1.0
"""Smallest airspeed that turns the Dryden spatial correlations into time [m/s]."""

# Layout of the environment vector.
ENV_ON = 0                      # 1.0: the environment acts (0: the paper's plant, nothing computed)
ENV_WIND = 1                    # mean wind, ENU [m/s] (3)
ENV_KLIN, ENV_KQUAD = 4, 5      # drag coefficients [N/(m/s)], [N/(m/s)^2]
ENV_TURB = 6                    # 1.0: turbulence on
ENV_SEED = 7                    # the noise stream's seed (an integer < 2^53, as a float)
ENV_AXES = 8                    # wind axes -> ENU: unit vectors of u and v (horizontal, 2 each)
ENV_AU, ENV_BU = 12, 13         # u: x <- a x + b n
ENV_PHI_V, ENV_CHOL_V, ENV_C_V = 14, 18, 21   # v: x <- Phi x + L n (Phi 2x2 row-major, L lower 3), y = C x
ENV_PHI_W, ENV_CHOL_W, ENV_C_W = 23, 27, 30   # w: likewise
ENV_X_U, ENV_X_V, ENV_X_W = 32, 33, 35        # filter states (1, 2, 2)
ENV_AIR = 37                    # the air's velocity of the current step, ENU [m/s] (3): output
ENV_N_GUSTS = 40
ENV_GUSTS = 41                  # per gust: t_on, duration, peak E, N, U [s, s, m/s x3]
GUST_WIDTH = 5
ENV_SIZE = ENV_GUSTS + GUST_WIDTH * MAX_GUSTS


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
    """An `Environment` configuration as the kernel's vector.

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
        v = np.zeros(ENV_SIZE)
        self.vector = v
        if not env.active(mass):
            return  # the paper's plant: ENV_ON 0, nothing else read
        v[ENV_ON] = 1.0
        v[ENV_WIND:ENV_WIND + 3] = _direction_enu(env.wind_speed, env.wind_dir_deg, env.wind_dir_z_deg)
        v[ENV_KLIN], v[ENV_KQUAD] = env.drag(mass)
        frm = math.radians(env.wind_dir_deg)
        to_e, to_n = -math.sin(frm), -math.cos(frm)  # where the wind blows to (u axis)
        v[ENV_AXES:ENV_AXES + 4] = (to_e, to_n, -to_n, to_e)  # u, then v = u turned left (z up)
        v[ENV_SEED] = float((int(seed) * 0x9E3779B1 + 0x5749_4E44) % (1 << 52))
        if env.turbulence > 0:
            v[ENV_TURB] = 1.0
            s_uv, s_w, L_uv, L_w = dryden_parameters(env.turbulence, env.turbulence_alt)
            V = max(env.wind_speed, V_MIN)
            a = math.exp(-Ts * V / L_uv)
            v[ENV_AU], v[ENV_BU] = a, s_uv * math.sqrt(1.0 - a * a)
            for at, sigma, L in ((ENV_PHI_V, s_uv, L_uv), (ENV_PHI_W, s_w, L_w)):
                Phi, chol, C = _second_order(sigma, L / V, Ts)
                v[at:at + 4] = Phi.ravel()
                v[at + 4:at + 7] = (chol[0, 0], chol[1, 0], chol[1, 1])
                v[at + 7:at + 9] = C
            self.sigma = (s_uv, s_uv, s_w)
            self.length = (L_uv, L_uv, L_w)
            self.airspeed = V
            self._start_stationary(seed)
        v[ENV_N_GUSTS] = len(env.gusts)
        for i, g in enumerate(env.gusts):
            at = ENV_GUSTS + GUST_WIDTH * i
            v[at:at + 2] = g.t_on, g.duration
            v[at + 2:at + 5] = _direction_enu(g.speed, g.dir_deg, 0.0) + np.array([0.0, 0.0, g.up])
        air_velocity(v, 0, Ts)  # the air of step 0, for readers before the first step

    def _start_stationary(self, seed: int) -> None:
        """Draw the filters' initial states from their stationary distribution (seeded), so
        the turbulence has its full intensity from t = 0, not after a transient."""
        v = self.vector
        rng = np.random.Generator(np.random.PCG64([int(seed), 0x5749_4E44]))
        v[ENV_X_U] = v[ENV_BU] / math.sqrt(1.0 - v[ENV_AU] ** 2) * rng.standard_normal()
        for at, x in ((ENV_PHI_V, ENV_X_V), (ENV_PHI_W, ENV_X_W)):
            Phi = v[at:at + 4].reshape(2, 2)
            chol = np.array([[v[at + 4], 0.0], [v[at + 5], v[at + 6]]])
            P = solve_discrete_lyapunov(Phi, chol @ chol.T)
            v[x:x + 2] = np.linalg.cholesky(P) @ rng.standard_normal(2)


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
def air_velocity(env, k, Ts):
    """The air's velocity of step k, eq. (E1), into env[ENV_AIR:ENV_AIR+3] (ENU [m/s])."""
    air = env[ENV_AIR:ENV_AIR + 3]
    for i in range(3):
        air[i] = env[ENV_WIND + i]
    if env[ENV_TURB] != 0.0:
        u = env[ENV_X_U]
        lat = env[ENV_C_V] * env[ENV_X_V] + env[ENV_C_V + 1] * env[ENV_X_V + 1]
        air[0] += u * env[ENV_AXES] + lat * env[ENV_AXES + 2]
        air[1] += u * env[ENV_AXES + 1] + lat * env[ENV_AXES + 3]
        air[2] += env[ENV_C_W] * env[ENV_X_W] + env[ENV_C_W + 1] * env[ENV_X_W + 1]
    t = k * Ts
    for g in range(int(env[ENV_N_GUSTS])):
        at = ENV_GUSTS + GUST_WIDTH * g
        s = t - env[at]
        if 0.0 <= s <= env[at + 1]:
            shape = 0.5 * (1.0 - math.cos(2.0 * math.pi * s / env[at + 1]))
            for i in range(3):
                air[i] += shape * env[at + 2 + i]
    return air


@numba.njit(cache=True)
def _advance_filter(env, at, x, n1, n2):
    """x <- Phi x + L n of the second-order filter whose coefficients start at `at`."""
    x0, x1 = env[x], env[x + 1]
    env[x] = env[at] * x0 + env[at + 1] * x1 + env[at + 4] * n1
    env[x + 1] = env[at + 2] * x0 + env[at + 3] * x1 + env[at + 5] * n1 + env[at + 6] * n2


@numba.njit(cache=True)
def _advance_turbulence(env, k):
    """The shaping filters from step k to k+1 (exact discretisation, noise of step k: five of
    the six normal numbers of three polar-method pairs)."""
    # np.int64(...): a literal argument would compile one specialization per value (numba
    # specializes a call on a literal), three of `_normal_pair` and two of `_advance_filter`
    seed = int(env[ENV_SEED])
    a, b = _normal_pair(seed, k, np.int64(0))
    c, d = _normal_pair(seed, k, np.int64(1))
    e, _f = _normal_pair(seed, k, np.int64(2))
    env[ENV_X_U] = env[ENV_AU] * env[ENV_X_U] + env[ENV_BU] * a
    _advance_filter(env, np.int64(ENV_PHI_V), np.int64(ENV_X_V), b, c)
    _advance_filter(env, np.int64(ENV_PHI_W), np.int64(ENV_X_W), d, e)


@numba.njit(cache=True)
def environment_accel(x, k, Ts, mass, env, xdot):
    """Add the drag acceleration of step k, eq. (E2), to xdot[3:6] and advance the turbulence.

    Parameters
    ----------
    x : ndarray (12,)
        Plant state (STATE_FIELDS, ENU).
    k : int
        The step.
    Ts, mass : float
        Step [s], vehicle mass [kg].
    env : ndarray (ENV_SIZE,)
        The environment vector (ENV_ON must be 1).
    xdot : ndarray (12,)
        The state derivative of eqs. (1, 2), changed in place.
    """
    air = air_velocity(env, k, Ts)
    rx, ry, rz = x[3] - air[0], x[4] - air[1], x[5] - air[2]
    c = env[ENV_KLIN] + env[ENV_KQUAD] * math.sqrt(rx * rx + ry * ry + rz * rz)
    xdot[3] -= c * rx / mass
    xdot[4] -= c * ry / mass
    xdot[5] -= c * rz / mass
    if env[ENV_TURB] != 0.0:
        _advance_turbulence(env, k)


@numba.njit(cache=True)
def sample_air(env, k0, n, Ts, out):
    """The air's velocity of steps k0 .. k0+n-1 into out (n, 3) [m/s, ENU], advancing the
    turbulence as the plant's steps do (for tests, plots and studies of the model alone)."""
    for j in range(n):
        air = air_velocity(env, k0 + j, Ts)
        for i in range(3):
            out[j, i] = air[i]
        if env[ENV_TURB] != 0.0:
            _advance_turbulence(env, k0 + j)
    return out
