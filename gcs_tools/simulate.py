"""The in-process runner: plant and flight controller stepped together at 1 kHz, no transport.

`Runner` is the one loop that hosts a plant and a controller in one process: each step
`plant.measure` -> `answer(sample)` -> (recording) -> `plant.step` (-> ground contact);
`gcs_tools.standalone.Simulation` flies the MAVLink vehicle with it (the one-process SITL).
`simulate` flies a `FlightController` and records a `FlightLog` (tuning, sweeps, the paper
reproduction, `gcs fly` and most tests) in the fused compiled loop of `gcs_tools.flight_loop`
(the same kernels in the same order, many steps a call), or with `Runner` where that loop does
not apply (`FlightLog.runner` says which and why). Deterministic for a given seed: the plant's
noise is its only randomness; the split processes step the same objects through Zenoh and give
the same arrays.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from autopilot.control.flight_controller import FlightController
from gcs_tools import flight_loop
from gcs_tools.flight_loop import record_row
from quadwire.log_row import (
    FLIGHT_WIDTH,
    ROW_COMMAND,
    ROW_OMEGA_D,
    ROW_SAMPLE,
    ROW_SETPOINTS,
    ROW_STATE,
    ROW_WRENCH,
)
from sitl.ground import ground_contact
from sitl.plant import Plant, describe_divergence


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
    runner : str
        "fused" (`gcs_tools.flight_loop`) or "per-step (why)" (`Runner`), see `simulate`.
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
    runner: str = ""

    @property
    def n(self) -> int:
        return len(self.t)


class Runner:
    """The in-process loop: a plant and whatever answers its samples, stepped together at Ts
    (no transport, no clock).

    One step k of `run_steps`: ``plant.measure(sample)``, ``command = answer(sample)``,
    ``record(k, command)`` if a recorder is given (it sees the state of step k before the
    command acts), ``plant.step(command)``, and with `ground` the flat ground of
    `sitl.ground.ground_contact` when the vehicle went below z = 0.

    Parameters
    ----------
    plant : Plant
    answer : callable
        ``answer(sample) -> command``: `FlightController.step`, `autopilot.vehicle.vehicle.Vehicle.step`.
    ground : bool
        Apply ground contact after each plant step (flights that take off and land).
    sensors : sitl.sensors.SensorModel, optional
        The plant's raw sensors, updated right after each step's measurement (as the split
        plant does before publishing them); None: none (the paper's flights).
    """

    def __init__(self, plant: Plant, answer: Callable[[np.ndarray], np.ndarray], ground: bool = False,
                 sensors=None):
        self.plant = plant
        self.answer = answer
        self.ground = ground
        self.sensors = sensors
        self.sample = plant.new_sample()
        """The sensor sample of the current step (SENSOR_FIELDS), reused every step."""

    def run_steps(self, n: int, record: Callable[[int, np.ndarray], int] | None = None,
                  after: Callable[[int, np.ndarray], None] | None = None) -> tuple[int, int]:
        """Up to n steps of Ts.

        Parameters
        ----------
        n : int
        record : callable, optional
            ``record(k, command) -> status`` for the k-th step of this call (k = 0 first); a
            non-zero status (`sitl.plant.bounds_status`) stops the run after that step's
            plant step.
        after : callable, optional
            ``after(k, command)`` once the plant has stepped (and touched the ground): the
            wrench that acted in step k is known (a flight log's row).

        Returns
        -------
        (steps, status) : (int, int)
            Steps taken and the status that stopped the run (0 if all n were taken).
        """
        plant, answer, sample, state, ground = self.plant, self.answer, self.sample, self.plant.state, self.ground
        measure, step = plant.measure, plant.step
        sense = self.sensors.update if self.sensors is not None else None
        status = 0
        for k in range(n):
            measure(sample)
            if sense is not None:
                sense(state, plant.k)
            command = answer(sample)
            if record is not None:
                status = record(k, command)
            step(command)
            if ground and state[2] <= 0.0:
                ground_contact(state)
            if after is not None:
                after(k, command)
            if status:
                return k + 1, status
        return n, 0


def simulate(plant: Plant, controller: FlightController, n_steps: int, fused: bool = True) -> FlightLog:
    """Step plant and controller together for n_steps of Ts.

    Each step: the plant measures (step k), the controller answers, the plant applies the
    answer and integrates to k+1; the log row k holds the state before the command acts.
    A flight that diverges stops early with `diverged` set; its log holds the steps up to
    and including the one that left the bounds.

    The steps run in the fused compiled loop (`gcs_tools.flight_loop`) when the plant and the
    controller allow it (`flight_loop.fallback_reason`), else (or with fused=False) one step
    at a time with `Runner`; both give the same log to the bit. `FlightLog.runner` says which.
    """
    outer_every = controller.outer_every
    rows = np.empty((n_steps, FLIGHT_WIDTH))
    log_estimate = np.empty(((n_steps + outer_every - 1) // outer_every, 9))
    reason = flight_loop.fallback_reason(plant, controller) if fused else "fused=False"
    if not reason:
        n, status = flight_loop.fly(plant, controller, rows, log_estimate, plant.new_sample(), n_steps)
    else:
        n, status = _run_per_step(plant, controller, n_steps, rows, log_estimate)
    if n:
        rows[n - 1, ROW_WRENCH:ROW_WRENCH + 4] = plant.wrench
        rows[n - 1, ROW_OMEGA_D] = plant.omega_d
    t = plant.config.Ts * np.arange(n)
    rows = rows[:n]
    log = FlightLog(t, rows[:, ROW_STATE:ROW_STATE + 12], rows[:, ROW_SAMPLE:ROW_SAMPLE + 10],
                    rows[:, ROW_COMMAND:ROW_COMMAND + 4], rows[:, ROW_SETPOINTS:ROW_SETPOINTS + 9],
                    rows[:, ROW_WRENCH:ROW_WRENCH + 4], rows[:, ROW_OMEGA_D],
                    log_estimate[: (n + outer_every - 1) // outer_every],
                    runner="fused" if not reason else f"per-step ({reason})")
    if status:
        log.diverged = True
        log.divergence = describe_divergence(status, t[-1])
    return log


def _run_per_step(plant: Plant, controller: FlightController, n_steps: int, rows: np.ndarray,
                  log_estimate: np.ndarray) -> tuple[int, int]:
    """`simulate`'s steps one at a time (`Runner.run_steps`), recording with the fused loop's
    `flight_loop.record_row`: any plant and controller."""
    outer_every = controller.outer_every
    runner = Runner(plant, controller.step)
    memory, sample, setpoints, inner = plant.memory, runner.sample, controller.setpoints, controller.inner
    if not np.shares_memory(plant.wrench, memory):
        raise ValueError("the plant's wrench is not a view of Plant.memory")

    def record(k, command):
        # the estimate once per outer step; then step k before the plant moves it to k+1
        if k % outer_every == 0:
            log_estimate[k // outer_every] = inner.estimate
        return record_row(k, memory, sample, command, setpoints, rows)

    return runner.run_steps(n_steps, record)
