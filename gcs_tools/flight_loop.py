"""The fused in-process flight loop: n steps of plant, sensors, cascade and log row in one
compiled call (issue 23).

`Runner.run_steps` makes five to eight Python calls a step (measure, the cascade, the recorder,
the plant step), and at ~1 us of interpreter and dispatch each they cost ten times the
arithmetic. `fly(parts, n)` runs the same kernels in the same order inside one compiled loop:

    _measure -> cascade_step (outer_step every outer_every-th step; the inner step) ->
    the estimate every outer step -> _record -> _plant_step

the same functions `Plant.measure`, `FlightController.step`, `simulate`'s recorder and
`Plant.step` call, so the same flight to the bit (tests/gcs_tools/test_flight_hashes.py holds
the digests taken on the per-step runner). The Python side (`fly`) hands it the plant's noise
one block at a time (`Plant.take_noise_rows`, 1024 steps) and afterwards advances the plant's
and the controller's step counters and returns the unused noise rows.

The loop's state is named: `FlightParts`, a NamedTuple of the arrays. Measured (numba 0.68, a
loaded 2-core machine): a field read inside the loop costs what a positional array's does (0.95 ns
an iteration either way), the call 2.5 us against 1.2 us for 14 positional arrays, paid once per
1024-step block (2.5 ns a step, under 0.5 % of a step); it stays cacheable (cache=True), which a
jitclass is not, and a structref would be a boxed object to build per call for no gain. The
outer loops' state is a named record (`autopilot.control.outer_loop.OUTER_STATE`, a numpy
record dtype: a field compiles to the flat array's constant-offset load, and stays cacheable);
so is the plant's memory (`sitl.plant.PLANT_MEMORY`), shared with the split shells' compiled
cycles.

Four inner loops have a compiled step and take this path: the LMI observer-based feedback
(`observer_inner_step`), the EKF-LQR with its numba kernel (`_ekf_inner_step`) and the vehicle's
delay-predicting LMI and EKF-LQR loops (`predictor_inner_step`, `ekf_predictor_inner_step`). Any other
(the EKF's filterpy reference backend, an `InnerLoop` written in Python) and any subclass of
`Plant` or `FlightController` fall back to `Runner.run_steps` explicitly (`fused_parts` returns
None and says why in `FALLBACK_REASON`). The paper's two (LMI, EKF-LQR) also have a loop in
still air (`STILL_AIR_KERNELS`, `sitl.plant.still_air_step`), taken when the plant's environment
is off: the same flight, with the wind's kernels not compiled in (a fresh clone's `gcs paper`).

numba's on-disk cache checks only this file: a change of a kernel this loop compiles in (the
plant's, the cascade's, the inner loops') needs a change here or cleared caches (the last: the
plant's and the LMI loop's record fields passed to the mixing kernels as arrays, issue 23).
"""
from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from autopilot.control.ekf_lqr import _ekf_inner_step
from autopilot.control.ekf_predictor import ekf_predictor_inner_step
from autopilot.control.flight_controller import FlightController, _cascade_step_compiled
from autopilot.control.inner_loop import observer_inner_step
from autopilot.control.predictor_loop import predictor_inner_step
from quadwire.log_row import ROW_COMMAND, ROW_OMEGA_D, ROW_SAMPLE, ROW_SETPOINTS, ROW_STATE, ROW_WRENCH
from sitl.plant import Plant, _measure, _plant_step, bounds_status, still_air_step


class FlightParts(NamedTuple):
    """Everything the fused loop reads and writes, by name (all views of their owners' arrays).

    Attributes
    ----------
    memory : ndarray (1,) of PLANT_MEMORY
        `Plant.memory`: the plant's state, constants, inputs (fault, rotor efficiencies,
        environment), outputs (rotor speeds, wrench, derivative), noise sigmas, by name.
    state, sigma : ndarray
        Its views: the state (STATE_FIELDS) and the noise sigmas, for `_measure`.
    sample : ndarray (10,)
        The sensor sample of the step (SENSOR_FIELDS).
    outer_mem, table : ndarray
        `outer_step`'s state (one OUTER_STATE record) and reference table.
    command, setpoints : ndarray (4,), (9,)
        The controller's command and set-points.
    rows : ndarray (n, FLIGHT_WIDTH)
        The flight log's rows (`quadwire.log_row`).
    estimates : ndarray (n // outer_every, 9)
        The inner loop's estimate at each outer step.
    estimate : ndarray (9,)
        The inner loop's live estimate (`InnerLoop.estimate_buffer`).
    """

    memory: np.ndarray
    state: np.ndarray
    sigma: np.ndarray
    sample: np.ndarray
    outer_mem: np.ndarray
    table: np.ndarray
    command: np.ndarray
    setpoints: np.ndarray
    rows: np.ndarray
    estimates: np.ndarray
    estimate: np.ndarray


@numba.njit(cache=True, inline="always")
def record_row(k, memory, sample, command, setpoints, rows):
    """Copy step k into row k (columns ROW_*): the plant's state (of `Plant.memory`), the sample,
    the command and the set-points; and into row k - 1 the wrench and omega_d that acted in step
    k - 1 (known only once the plant has stepped). Return the state's `bounds_status`."""
    plant = memory[0]
    if k > 0:
        for i in range(4):
            rows[k - 1, ROW_WRENCH + i] = plant.wrench[i]
        rows[k - 1, ROW_OMEGA_D] = plant.omega_d
    state = plant.state
    for i in range(12):
        rows[k, ROW_STATE + i] = state[i]
    for i in range(10):
        rows[k, ROW_SAMPLE + i] = sample[i]
    for i in range(4):
        rows[k, ROW_COMMAND + i] = command[i]
    for i in range(9):
        rows[k, ROW_SETPOINTS + i] = setpoints[i]
    return bounds_status(state)


@numba.njit(cache=True, inline="always")
def _fly_block(p, inner_step, inner_args, plant_step, k_plant, k_control, k_log, n, outer_every, noise, row):
    """n steps from plant step k_plant, controller step k_control and log row k_log, with the
    noise rows row .. row + n - 1 of `noise`. Returns (steps taken, bounds status): a status
    other than 0 stops the loop after the plant step of the step that left the bounds, as
    `Runner.run_steps` with `simulate`'s recorder does."""
    Ts = p.memory[0].Ts
    for j in range(n):
        kp = k_plant + j
        _measure(p.state, kp * Ts, noise, row + j, p.sigma, p.sample)
        _cascade_step_compiled(k_control + j, outer_every, p.sample, p.outer_mem, p.table, p.command,
                               p.setpoints, inner_step, inner_args)
        k = k_log + j
        if k % outer_every == 0:
            e = p.estimates[k // outer_every]
            for i in range(9):
                e[i] = p.estimate[i]
        status = record_row(k, p.memory, p.sample, p.command, p.setpoints, p.rows)
        plant_step(p.memory, p.command, kp)
        if status:
            return j + 1, status
    return n, 0


@numba.njit(cache=True)
def _fly_lmi(p, inner_args, k_plant, k_control, k_log, n, outer_every, noise, row):
    """`_fly_block` with the LMI observer-based feedback as the inner step."""
    return _fly_block(p, observer_inner_step, inner_args, _plant_step, k_plant, k_control, k_log, n, outer_every,
                      noise, row)


@numba.njit(cache=True)
def _fly_ekf(p, inner_args, k_plant, k_control, k_log, n, outer_every, noise, row):
    """`_fly_block` with the EKF-LQR kernel as the inner step."""
    return _fly_block(p, _ekf_inner_step, inner_args, _plant_step, k_plant, k_control, k_log, n, outer_every,
                      noise, row)


@numba.njit(cache=True)
def _fly_predictor(p, inner_args, k_plant, k_control, k_log, n, outer_every, noise, row):
    """`_fly_block` with the vehicle's delay-predicting LMI loop as the inner step."""
    return _fly_block(p, predictor_inner_step, inner_args, _plant_step, k_plant, k_control, k_log, n, outer_every,
                      noise, row)


@numba.njit(cache=True)
def _fly_ekf_predictor(p, inner_args, k_plant, k_control, k_log, n, outer_every, noise, row):
    """`_fly_block` with the vehicle's delay-predicting EKF-LQR as the inner step."""
    return _fly_block(p, ekf_predictor_inner_step, inner_args, _plant_step, k_plant, k_control, k_log, n,
                      outer_every, noise, row)


@numba.njit(cache=True)
def _fly_lmi_still_air(p, inner_args, k_plant, k_control, k_log, n, outer_every, noise, row):
    """`_fly_lmi` in still air (`sitl.plant.still_air_step`): the paper's flights."""
    return _fly_block(p, observer_inner_step, inner_args, still_air_step, k_plant, k_control, k_log, n,
                      outer_every, noise, row)


@numba.njit(cache=True)
def _fly_ekf_still_air(p, inner_args, k_plant, k_control, k_log, n, outer_every, noise, row):
    """`_fly_ekf` in still air (`sitl.plant.still_air_step`): the paper's flights."""
    return _fly_block(p, _ekf_inner_step, inner_args, still_air_step, k_plant, k_control, k_log, n, outer_every,
                      noise, row)


KERNELS = {observer_inner_step: _fly_lmi, _ekf_inner_step: _fly_ekf, predictor_inner_step: _fly_predictor,
           ekf_predictor_inner_step: _fly_ekf_predictor}
"""The fused loop for each compiled inner step."""
STILL_AIR_KERNELS = {observer_inner_step: _fly_lmi_still_air, _ekf_inner_step: _fly_ekf_still_air}
"""The fused loop in still air (the plant's environment off), where there is one: the paper's
inner loops. Bit-identical to `KERNELS`' loop; it only compiles less (not the wind's kernels)."""


def fallback_reason(plant, controller) -> str:
    """Why this plant and controller cannot take the fused loop ("" if they can)."""
    if type(plant) is not Plant:
        return f"the plant is a {type(plant).__name__}, not a Plant (its measure/step may differ)"
    if type(controller) is not FlightController:
        return f"the controller is a {type(controller).__name__}, not a FlightController"
    inner_step = controller.cascade_arrays()[0]
    if inner_step not in KERNELS:
        return f"the inner loop {controller.inner.name!r} has no compiled step"
    if controller.inner.estimate_buffer() is None:
        return f"the inner loop {controller.inner.name!r} has no estimate buffer"
    return ""


def fly(plant: Plant, controller: FlightController, rows: np.ndarray, estimates: np.ndarray,
        sample: np.ndarray, n: int) -> tuple[int, int]:
    """Up to n steps of the fused loop into `rows` and `estimates` (see `FlightParts`).

    The plant and the controller must pass `fallback_reason`. Returns (steps, status) as
    `Runner.run_steps`; the plant's and the controller's step counters advance by steps.
    """
    inner_step, inner_args, outer_mem, table = controller.cascade_arrays()
    kernel = KERNELS[inner_step]
    if not plant.environment.on:
        kernel = STILL_AIR_KERNELS.get(inner_step, kernel)
    mem = plant.memory
    parts = FlightParts(mem, plant.state, plant._sigma, sample,
                        outer_mem, table, controller.command, controller.setpoints, rows, estimates,
                        controller.inner.estimate_buffer())
    if not np.shares_memory(plant.wrench, mem):
        raise ValueError("the plant's wrench is not where the fused loop reads it in Plant.memory")
    done, status = 0, 0
    while done < n and not status:
        noise, row, available = plant.take_noise_rows()
        m = min(available, n - done)
        steps, status = kernel(parts, inner_args, plant.k, controller.k, done, m, controller.outer_every, noise, row)
        plant.give_back_noise(available - steps)
        plant.k += steps
        controller.k += steps
        done += steps
    return done, status
