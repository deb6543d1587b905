"""In-process runner: plant and flight controller stepped together at 1 kHz, no transport.

Deterministic for a given seed: the plant's noise is its only randomness. This is what
tuning, sweeps, the paper reproduction and most tests use; the split processes step the same
objects through Zenoh and give the same arrays.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from autopilot.flight_controller import SETPOINT_FIELDS, FlightController
from quadwire.signals import COMMAND_FIELDS, SENSOR_FIELDS, STATE_FIELDS
from sitl.plant import Plant, bounds_status, describe_divergence


@dataclass
class FlightLog:
    """Arrays of one flight, one row per 1 ms step (estimates one row per outer step).

    Attributes
    ----------
    t : ndarray (N,)
        Simulation time of the step [s].
    state : ndarray (N, 12)
        Plant ground truth at the step, before the command acts (STATE_FIELDS).
    sample : ndarray (N, 10)
        Sensor sample the controller saw (SENSOR_FIELDS).
    command : ndarray (N, 4)
        Command that answered it (COMMAND_FIELDS).
    setpoints : ndarray (N, 9)
        Controller set-points (SETPOINT_FIELDS).
    wrench : ndarray (N, 4)
        Wrench that acted on the plant in the step, faults included.
    omega_d : ndarray (N,)
        Gyroscopic rotor speed sum in the step [rad/s].
    estimate : ndarray (N // outer_every, 9)
        Inner-loop estimate z^ = [x^; d^] at each outer step.
    diverged : bool
        True if the flight left the bounds (or went non-finite) and was stopped.
    divergence : str
        Why and when, empty if it did not diverge.
    """

    t: np.ndarray
    state: np.ndarray
    sample: np.ndarray
    command: np.ndarray
    setpoints: np.ndarray
    wrench: np.ndarray
    omega_d: np.ndarray
    estimate: np.ndarray
    diverged: bool = False
    divergence: str = ""

    @property
    def n(self) -> int:
        return len(self.t)


@numba.njit(cache=True)
def _record(k, state, sample, command, setpoints, wrench, omega_d,
            log_state, log_sample, log_command, log_setpoints, log_wrench, log_omega_d):
    """Copy step k into the logs, and the wrench and omega_d that acted in step k - 1
    (known only once the plant has stepped). Return the state's `bounds_status`."""
    if k > 0:
        for i in range(4):
            log_wrench[k - 1, i] = wrench[i]
        log_omega_d[k - 1] = omega_d
    for i in range(12):
        log_state[k, i] = state[i]
    for i in range(10):
        log_sample[k, i] = sample[i]
    for i in range(4):
        log_command[k, i] = command[i]
    for i in range(9):
        log_setpoints[k, i] = setpoints[i]
    return bounds_status(state)


def simulate(plant: Plant, controller: FlightController, n_steps: int) -> FlightLog:
    """Step plant and controller together for n_steps of Ts.

    Each step: the plant measures (step k), the controller answers, the plant applies the
    answer and integrates to k+1; the log row k holds the state before the command acts.
    A flight that diverges stops early with `diverged` set; its log holds the steps up to
    and including the one that left the bounds.
    """
    outer_every = controller.outer_every
    log_state = np.empty((n_steps, len(STATE_FIELDS)))
    log_sample = np.empty((n_steps, len(SENSOR_FIELDS)))
    log_command = np.empty((n_steps, len(COMMAND_FIELDS)))
    log_setpoints = np.empty((n_steps, len(SETPOINT_FIELDS)))
    log_wrench = np.empty((n_steps, 4))
    log_omega_d = np.empty(n_steps)
    log_estimate = np.empty(((n_steps + outer_every - 1) // outer_every, 9))
    sample = plant.new_sample()
    state = plant.state
    setpoints = controller.setpoints
    inner = controller.inner
    status = 0
    k = 0
    for k in range(n_steps):
        plant.measure(sample)
        command = controller.step(sample)
        if k % outer_every == 0:
            log_estimate[k // outer_every] = inner.estimate
        # Log the state of step k before the plant moves it to k+1.
        status = _record(k, state, sample, command, setpoints, plant.wrench, plant.omega_d,
                         log_state, log_sample, log_command, log_setpoints, log_wrench, log_omega_d)
        plant.step(command)
        if status:
            break
    n = k + 1 if n_steps else 0
    if n:
        log_wrench[n - 1] = plant.wrench
        log_omega_d[n - 1] = plant.omega_d
    t = plant.config.Ts * np.arange(n)
    log = FlightLog(t, log_state[:n], log_sample[:n], log_command[:n], log_setpoints[:n],
                    log_wrench[:n], log_omega_d[:n], log_estimate[: (n + outer_every - 1) // outer_every])
    if status:
        log.diverged = True
        log.divergence = describe_divergence(status, t[-1])
    return log
