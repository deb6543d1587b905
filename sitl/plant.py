"""The nonlinear quadrotor of the paper, eqs. (1)-(3), stepped by forward Euler at Ts.

State (layout `quadwire.signals.STATE_FIELDS`, paper frame, z up):
position [m], velocity [m/s], ZYX Euler angles [rad], Euler angle rates [rad/s].

Faults are additive deviations of the total thrust and the three torques acting on the
plant, switched on at a time (the paper's actuator faults). The rotors enter only through
the gyroscopic term omega_d = Omega_1 + Omega_3 - Omega_2 - Omega_4, computed either from the
wrench acting on the plant (faults included: the paper says the thrust fault reaches the
attitude through omega_d) or from the commands alone. With `rotor_limits` the commanded
wrench is first realised by rotor speeds saturated to [0, omega_max] and per-rotor
efficiencies (the everyday flight mode); without it the command acts as given (the paper's
reproduction mode, whose faults no real rotor could produce).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from quadwire.airframe import PAPER_ANGLE_NOISE_VAR, TABLE2, QuadrotorParams
from quadwire.faults import NO_FAULT, ActuatorFault
from quadwire.mixing import rotor_speeds, wrench_from_rotor_speeds
from quadwire.plant_config import OMEGA_D_SOURCES, VEHICLE_OMEGA_MAX, PlantConfig, start_psi, vehicle_config
from quadwire.signals import SENSOR_FIELDS, STATE_FIELDS, X_PSI
from sitl.environment import ENV_MEMORY, EnvironmentModel, environment_accel
from sitl.noise_blocks import NoiseStream

__all__ = ["Plant", "PlantConfig", "OMEGA_D_SOURCES", "VEHICLE_OMEGA_MAX", "vehicle_plant", "dynamics",
           "bounds_status", "describe_divergence"]

DEFAULT_ANGLE_NOISE_VAR = PAPER_ANGLE_NOISE_VAR
"""Variance of the Gaussian noise on each measured angle [rad^2] (paper, scenario 1)."""

DIVERGENCE_POSITION = 1e4
"""|position| [m] beyond which a flight counts as diverged and stops."""
DIVERGENCE_RATE = 1e4
"""|Euler rate| [rad/s] beyond which a flight counts as diverged and stops."""
IN_BOUNDS, LEFT_BOUNDS, NOT_FINITE = 0, 1, 2
"""`bounds_status` results."""


@numba.njit(cache=True)
def bounds_status(x) -> int:
    """Whether the state x (STATE_FIELDS) is still a flight: IN_BOUNDS, LEFT_BOUNDS
    (|position| > DIVERGENCE_POSITION or |Euler rate| > DIVERGENCE_RATE) or NOT_FINITE.
    The one divergence check of every runner (in-process and both plant shells)."""
    for i in range(12):
        if not np.isfinite(x[i]):
            return NOT_FINITE
    for i in range(3):
        if abs(x[i]) > DIVERGENCE_POSITION or abs(x[9 + i]) > DIVERGENCE_RATE:
            return LEFT_BOUNDS
    return IN_BOUNDS


def describe_divergence(status: int, t: float) -> str:
    """Why and when a flight stopped, for a `bounds_status` other than IN_BOUNDS."""
    why = ("non-finite state" if status == NOT_FINITE else
           f"state left the bounds (|p| > {DIVERGENCE_POSITION:g} m or |rate| > {DIVERGENCE_RATE:g} rad/s)")
    return f"{why} at t = {t:.3f} s"




PLANT_MEMORY = np.dtype([
    ("state", np.float64, (12,)),        # STATE_FIELDS of the current step, core frame
    ("params", np.float64, (9,)),        # `QuadrotorParams.as_array()`: l, J_R, I_x, I_y, I_z, m, g, d, b
    ("Ts", np.float64),                  # step [s]
    ("omega_max", np.float64),           # rotor speed limit [rad/s]
    ("rotor_limits", np.bool_),          # realise the command by saturated rotor speeds (else as given)
    ("omega_d_acting", np.bool_),        # omega_d from the acting wrench (else from the command)
    ("fault", np.float64, (5,)),         # the additive fault: t_on [s], dF [N], dtau_phi, dtau_theta, dtau_psi [N m]
    ("efficiency", np.float64, (4,)),    # per-rotor thrust efficiency [-]
    ("env", ENV_MEMORY),                 # the environment (`sitl.environment`: wind, turbulence, gusts, drag)
    ("omega", np.float64, (4,)),         # rotor speeds of the last step [rad/s]
    ("wrench", np.float64, (4,)),        # wrench that acted in the last step, faults included [N, N m]
    ("xdot", np.float64, (12,)),         # the state derivative of the last step
    ("sigma", np.float64, (3,)),         # noise std of the measured angles, position, velocity
    ("omega_d", np.float64),             # gyroscopic speed sum of the last step [rad/s]
], align=True)
"""`Plant.memory`: every vector of a plant in one record (a one-element array), so that a compiled
caller (the plant shell's fused lockstep cycle, the in-process fused loops) gets the whole plant
as one argument, each part by name."""


@numba.njit(cache=True)
def dynamics(x, wrench, omega_d, p, xdot):
    """Eqs. (1) and (2) (accelerations): xdot = f(x, wrench, omega_d).

    Parameters
    ----------
    x : ndarray (12,)
        State, layout STATE_FIELDS.
    wrench : ndarray (4,)
        Acting (F_t [N], tau_phi, tau_theta, tau_psi [N m]).
    omega_d : float
        Gyroscopic rotor speed sum [rad/s].
    p : ndarray (>= 9,)
        `QuadrotorParams.as_array()` first.
    xdot : ndarray (12,)
        Written with the state derivative.
    """
    l, J_R, I_x, I_y, I_z, m, g = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    phi, theta, psi = x[6], x[7], x[8]
    phi_dot, theta_dot, psi_dot = x[9], x[10], x[11]
    F = wrench[0]
    cphi, sphi = math.cos(phi), math.sin(phi)
    ctheta, stheta = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    xdot[0] = x[3]
    xdot[1] = x[4]
    xdot[2] = x[5]
    xdot[3] = (cphi * stheta * cpsi + sphi * spsi) * F / m
    xdot[4] = (cphi * stheta * spsi - sphi * cpsi) * F / m
    xdot[5] = cphi * ctheta * F / m - g
    xdot[6] = phi_dot
    xdot[7] = theta_dot
    xdot[8] = psi_dot
    xdot[9] = theta_dot * psi_dot * (I_y - I_z) / I_x - J_R / I_x * theta_dot * omega_d + l / I_x * wrench[1]
    xdot[10] = phi_dot * psi_dot * (I_z - I_x) / I_y + J_R / I_y * phi_dot * omega_d + l / I_y * wrench[2]
    xdot[11] = phi_dot * theta_dot * (I_x - I_y) / I_z + l / I_z * wrench[3]


@numba.njit(cache=True)
def _plant_step(memory, command, k):
    """One Euler step of Ts from step k of the plant `memory` (PLANT_MEMORY); returns omega_d."""
    return _plant_step_with(environment_accel, memory[0], command, k)


@numba.njit(cache=True)
def _no_environment(x, k, Ts, mass, env, xdot):
    raise ValueError("still_air_step: the plant's environment is on (wind, drag): step it with _plant_step")


@numba.njit(cache=True)
def still_air_step(memory, command, k):
    """`_plant_step` of a plant whose environment is off (env.on 0: the paper's still air), the
    same step to the bit, without the environment's kernels compiled in (wind, turbulence,
    drag: 1.1 s of CPU of a fresh clone's compilation, for flights that never call them)."""
    return _plant_step_with(_no_environment, memory[0], command, k)


@numba.njit(cache=True, inline="always")
def _plant_step_with(environment, p, command, k):
    """`_plant_step` of the PLANT_MEMORY record p with the environment's acceleration
    (`environment_accel`) as an argument; omega_d also written into p.omega_d."""
    x = p.state
    b, d = p.params[8], p.params[7]
    omega_max = p.omega_max
    # the record's fields as arrays ([:]): the mixing kernels keep the one signature the inner
    # loops' calls compile (a NestedArray is another type to numba: each compiled twice)
    omega = p.omega[:]
    wrench = p.wrench[:]
    omega_d_cmd = rotor_speeds(command[0], command[1], command[2], command[3], b, d, omega_max, omega)
    if p.rotor_limits:
        efficiency = p.efficiency
        for i in range(4):
            omega[i] *= math.sqrt(efficiency[i])
        wrench_from_rotor_speeds(omega, b, d, wrench)
    else:
        for i in range(4):
            wrench[i] = command[i]
    Ts = p.Ts
    fault = p.fault
    if k * Ts >= fault[0]:
        for i in range(4):
            wrench[i] += fault[1 + i]
    if p.omega_d_acting:
        omega_d = rotor_speeds(wrench[0], wrench[1], wrench[2], wrench[3], b, d, omega_max, omega)
    else:
        omega_d = omega_d_cmd
    xdot = p.xdot
    dynamics(x, wrench, omega_d, p.params, xdot)
    env = p.env
    if env.on != 0.0:  # wind and drag (`sitl.environment`); off: the paper's plant
        environment(x, k, Ts, p.params[5], env, xdot)
    for i in range(12):
        x[i] += Ts * xdot[i]
    p.omega_d = omega_d
    return omega_d




@numba.njit(cache=True)
def _measure(x, t, noise, row, sigma, out):
    out[0] = t
    out[1] = x[6] + sigma[0] * noise[row, 0]
    out[2] = x[7] + sigma[0] * noise[row, 1]
    out[3] = x[8] + sigma[0] * noise[row, 2]
    for i in range(3):
        out[4 + i] = x[i] + sigma[1] * noise[row, 3 + i]
        out[7 + i] = x[3 + i] + sigma[2] * noise[row, 6 + i]


class Plant:
    """The simulated quadrotor, stepped at Ts.

    One step is: `measure(sample)` (the noisy sensor sample of step k), then
    `step(command)` (apply the command answering step k, integrate to k+1). Time is k Ts,
    never accumulated, so it is exact at every step.

    Parameters
    ----------
    params : QuadrotorParams
    config : PlantConfig
    fault : ActuatorFault
    seed : int
        Seed of the sensor noise; the same seed gives the same noise, bit for bit.
    initial_state : array_like (12,), optional
        Default: at rest at the origin.
    """

    NOISE_BLOCK = 1024
    """Steps of noise drawn at once (the stream does not depend on it)."""

    def __init__(self, params: QuadrotorParams = TABLE2, config: PlantConfig = PlantConfig(),
                 fault: ActuatorFault = NO_FAULT, seed: int = 0, initial_state=None):
        self.params = params
        self.config = config
        self.memory = np.zeros(1, PLANT_MEMORY)
        """Every vector of the plant (one PLANT_MEMORY record); the attributes below are views of it."""
        m = self._m = self.memory[0]
        self.state = m["state"]
        """State (STATE_FIELDS) of the current step, core frame."""
        if initial_state is not None:
            self.state[:] = np.asarray(initial_state, dtype=float)
        m["params"] = params.as_array()
        m["Ts"], m["omega_max"] = config.Ts, config.omega_max
        m["rotor_limits"], m["omega_d_acting"] = bool(config.rotor_limits), config.omega_d_source == "acting"
        self.environment = EnvironmentModel(config.environment, params.m, config.Ts, seed)
        """The environment (wind, turbulence, gusts, drag) as the kernel reads it."""
        m["fault"], m["efficiency"], m["env"] = fault.as_array(), 1.0, self.environment.memory[0]
        self.environment.memory = self.memory["env"]  # the kernel's copy from now on (a view)
        self._sigma = m["sigma"]
        self._sigma[:] = np.sqrt([config.angle_noise_var, config.position_noise_var, config.velocity_noise_var])
        self._noise_stream = NoiseStream(seed, 9)
        self._noise = np.empty((0, 9))
        self._noise_row = 0
        self.k = 0
        self.omega = m["omega"]
        """Rotor speeds of the last step [rad/s] (of the acting wrench when omega_d_source is 'acting')."""
        self.wrench = m["wrench"]
        """Wrench that acted in the last step (F_t [N], torques [N m]), faults included."""
        self.efficiency = m["efficiency"]
        """Per-rotor thrust efficiency in [0, 1] (motor faults; effective with rotor_limits).
        Set it in place (`plant.efficiency[:] = ...`): the kernel reads this buffer."""
        self.fault = fault

    @property
    def omega_d(self) -> float:
        """Gyroscopic speed sum of the last step [rad/s]."""
        return float(self._m["omega_d"])

    @property
    def air_velocity(self) -> np.ndarray:
        """The air's velocity of the last step, ENU [m/s] (0 in the paper's still air)."""
        return self.environment.air

    @property
    def t(self) -> float:
        """Simulation time of the current step [s]."""
        return self.k * self.config.Ts

    def set_fault(self, fault: ActuatorFault) -> None:
        """Replace the additive actuator fault (takes effect from fault.t_on)."""
        self.fault = fault
        self._m["fault"] = fault.as_array()

    def measure(self, sample_out: np.ndarray) -> None:
        """Write the sensor sample of the current step (layout SENSOR_FIELDS)."""
        noise, row = self.take_noise()
        _measure(self.state, self.t, noise, row, self._sigma, sample_out)

    def take_noise(self) -> tuple[np.ndarray, int]:
        """(block, row): the noise row of the next measurement, now used (for `measure` and
        compiled callers that measure with `_measure` themselves)."""
        if self._noise_row >= len(self._noise):
            self._noise = self._noise_stream.next_block(self.NOISE_BLOCK)  # (shared: only read)
            self._noise_row = 0
        row = self._noise_row
        self._noise_row += 1
        return self._noise, row

    def take_noise_rows(self) -> tuple[np.ndarray, int, int]:
        """(block, first, n): noise rows first .. first+n-1 of block for the next n
        measurements, all now used: for a compiled caller measuring every step, which then
        calls `take_noise` ~1000 times less often. `give_back_noise` returns unused rows."""
        noise, first = self.take_noise()
        n = len(noise) - first
        self._noise_row = len(noise)
        return noise, first, n

    def give_back_noise(self, n: int) -> None:
        """Return the last n rows taken (unused): the next measurement draws the first of them."""
        if not 0 <= n <= self._noise_row:
            raise ValueError(f"cannot give back {n} noise rows ({self._noise_row} taken from this block)")
        self._noise_row -= n

    def step(self, command: np.ndarray) -> None:
        """Apply the command (F_t [N], tau_phi, tau_theta, tau_psi [N m]) and integrate one Ts."""
        _plant_step(self.memory, command, self.k)
        self.k += 1

    def new_sample(self) -> np.ndarray:
        """An array of the sensor-sample layout, for callers to reuse."""
        return np.zeros(len(SENSOR_FIELDS))


def vehicle_plant(seed: int = 0, config: PlantConfig | None = None, **overrides) -> Plant:
    """The plant of the MAVLink vehicle (`gcs_tools.standalone` in one process, `sitl plant` split):
    at rest at the origin facing the configuration's start heading (`PlantConfig.heading_deg`,
    default East: psi = 0), no fault, the configuration `config` (default
    `quadwire.plant_config.vehicle_config(**overrides)`: rotor limits at VEHICLE_OMEGA_MAX, still air)."""
    config = config if config is not None else vehicle_config(**overrides)
    psi = start_psi(config.heading_deg)
    initial = None if psi == 0.0 else np.zeros(len(STATE_FIELDS))
    if initial is not None:
        initial[X_PSI] = psi
    return Plant(config=config, seed=seed, initial_state=initial)
