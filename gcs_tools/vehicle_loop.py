"""The MAVLink vehicle's 1 kHz steps between two 10 ms boundaries in one compiled call (issue 23).

`gcs_tools.standalone.Simulation.run_steps` (the one-process SITL and the embedded scenario
backend) runs `Runner.run_steps` with the vehicle's guarded answer: per step seven to ten Python
calls (`Plant.measure`, `SensorModel.update`, the guard, `Vehicle.step`, `Navigation.apply`,
`FlightController.step`, `Plant.step`, ground contact), ~20 us of interpreter and dispatch
around ~1 us of arithmetic. `run(sim, n)` runs the same kernels in the same order in one
compiled loop, step k:

    _measure -> sensor_step (the raw sensors of step k) -> the estimate's position and
    velocity into the sample (`Navigation.apply`, when it is active) -> the attitude filter on
    the sample and the raw sensors of step k (`attitude_filter_step`, as `AttitudeSource.apply`
    in one process: QP_ATT_SRC 1, not while the gyro is declared failed; on the ground too)
    -> while flying the cascade
    (`cascade_step`: outer loops every outer_every-th step, the inner step), else the idle
    command -> the guard (a command that is not finite is not flown: the last finite one is)
    -> _plant_step -> ground_contact below z = 0 -> with a flight log open, the step's row
    (`autopilot.logs.ulog._add_row`; the block is written in Python when it is due)

so the same flight to the bit (the flight-hash, embedded-digest and wire-recording tests hold
it). Between two boundaries nothing of the vehicle's Python state changes (flying, the
navigation source and its output, the controller, the faults, the attitude filter's choice are
set at boundaries only), so the loop reads them once a call. What the filter does at a boundary
stays there, in Python, on the same memory the loop steps: `gyro_health` (declared failed: the
loop stops filtering from the next call; healthy for the probation: `_restart`), the measured
angles' gains (`Vehicle._fly_measured_angles`: a new inner loop, so a new binding), the
touchdown restart (`on_ground`), a new QP_ATT_TAU (a new filter memory, a new binding). A gyro
whose valid bit is off restarts the filter each step inside the kernel (`_keep_gyro`). The split
shells step the same kernels (`sitl.cycle`, the controller shell's compiled answer), one step a
message.

Measured (a loaded 2-core host, hover, one step at a time against fused): `Plant.measure` 1.1 us,
`SensorModel.update` 1.4, the guard 0.6, `Vehicle.step` 0.8 around `Navigation.apply` 0.4 and
`FlightController.step` 1.6 (the outer loops every tenth), `Plant.step` 0.9, the loop and the
ground 0.3: 6.6 us a step, 66 us a boundary; fused 21 us a boundary (1.4 us a step of kernels,
3 us the call, the rest this module's Python). The 3-minute embedded mission: the steps 104-108
us of CPU a boundary one at a time, 44-49 fused; the boundary 403-415 us against 330-365 (the
rest is `Vehicle.poll`, the sensors' boundary and the ground station: bench/scenarios.py).
With the attitude filter (bench/fused_filter.py, that mission with TUNING_3, which lands at
75.0 s; 3 runs each in turns, the best, the parent tree first in the same run, load ~2): one
step at a time, as before it was fused, 214 us of CPU a boundary in the steps, 3.68 s the
mission (20x real time); fused 67.0 us, 2.45 s (31x). Today's default vehicle fused: 65.4 us,
2.57 s before; 66.3 us, 2.44 s after (the filter's flag off: no change beyond the noise).

`fallback_reason` says when the per-step path is taken instead (explicitly, `Simulation.fallback`):
a sensor failure due later (`SensorModel`'s pending list), an answer, a controller step or a
recorder replaced (tests, `gcs_tools.fault_delay`), an inner loop without a compiled step, no
flight controller built, any subclass of the parts, an attitude filter fed by anything but the
sensor model's raw sensors of each step (the split shells' order, `expect_imu_before`) or an
`AttitudeSource.apply` replaced.

numba's on-disk cache checks only this file: a change of a kernel this loop compiles in needs
a change here or cleared caches (the last: the plant's and the observer loops' record fields passed
to the mixing kernels as arrays, issue 23).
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
from autopilot.estimation.attitude_filter import AttitudeFilter, attitude_filter_step
from autopilot.logs.ulog import FlightRecorder, _add_row
from autopilot.vehicle.attitude import AttitudeSource
from autopilot.vehicle.vehicle import Vehicle
from quadwire.compiled import entry_point
from quadwire.signals import S_X
from sitl.ground import ground_contact
from sitl.plant import Plant, _measure, _plant_step
from sitl.sensors import N_NOISE, SENSOR_MEMORY, SensorModel, sensor_step

__all__ = ["VehicleParts", "fallback_reason", "run"]


class VehicleParts(NamedTuple):
    """What the vehicle's fused loop reads and writes, by name (views of their owners' arrays).

    Attributes
    ----------
    memory, state, sigma, wrench : ndarray
        `Plant.memory` (one PLANT_MEMORY record) and its views (`gcs_tools.flight_loop.FlightParts`;
        the wrench for the log row, as an array like the row's other parts).
    sample : ndarray (10,)
        The sensor sample of the step (SENSOR_FIELDS), `Runner.sample`.
    sensor_mem, raw : ndarray
        `SensorModel.memory` (one SENSOR_MEMORY record) and `SensorModel.raw` (RAW_SENSOR_FIELDS);
        unused without sensors.
    nav_output : ndarray (6,)
        `Navigation.output`: position and velocity (ENU) written into the sample when active.
    outer_mem, table, command, setpoints : ndarray
        The flight controller's (`FlightController.cascade_arrays`).
    held : ndarray (4,)
        The guard's last finite command, flown instead of one that is not finite.
    idle : ndarray (4,)
        The vehicle's command on the ground (motors idle).
    attitude : ndarray
        The attitude filter's memory (`AttitudeFilter.memory`, one FILTER_MEMORY record), stepped
        on the sample and `raw` when it filters (QP_ATT_SRC 1, the gyro not declared failed).
    """

    memory: np.ndarray
    state: np.ndarray
    sigma: np.ndarray
    wrench: np.ndarray
    sample: np.ndarray
    sensor_mem: np.ndarray
    raw: np.ndarray
    nav_output: np.ndarray
    outer_mem: np.ndarray
    table: np.ndarray
    command: np.ndarray
    setpoints: np.ndarray
    held: np.ndarray
    idle: np.ndarray
    attitude: np.ndarray


class LogParts(NamedTuple):
    """The flight log's 1 kHz rows (`autopilot.logs.ulog.FlightRecorder`), when `on`.

    Attributes
    ----------
    on : bool
    block, clock : ndarray
        The recorder's pending rows and their clock (`_add_row`).
    state : ndarray (12,)
        The state of the step before its command acts (`Simulation`'s copy).
    setpoints, omega : ndarray (9,), (4,)
        What the rows log as set-points (`FlightLogger.setpoints`) and demanded rotor speeds.
    """

    on: bool
    block: np.ndarray
    clock: np.ndarray
    state: np.ndarray
    setpoints: np.ndarray
    omega: np.ndarray


_NO_LOG = LogParts(False, np.zeros((1, 1)), np.zeros(4, np.int64), np.zeros(12), np.zeros(9), np.zeros(4))


@numba.njit(cache=True, inline="always")
def _vehicle_block(p, inner_step, inner_args, k_plant, k_control, n, outer_every, flying, sensing, nav_active,
                   filtering, noise, row, sensor_noise, sensor_row, log):
    """n steps from plant step k_plant and controller step k_control (`run`'s order). Returns
    (steps taken, invalid, due): invalid True when the last step's command was not finite (that
    step flew `held`), due True when the flight log's block is to be written (`_add_row`); the
    loop stops after such a step for the caller to act."""
    Ts = p.memory[0].Ts
    for j in range(n):
        kp = k_plant + j
        _measure(p.state, kp * Ts, noise, row + j, p.sigma, p.sample)
        if sensing:
            sensor_step(p.sensor_mem, p.raw, sensor_noise, sensor_row + j, p.state, kp)
        if nav_active:
            for i in range(6):
                p.sample[S_X + i] = p.nav_output[i]
        if filtering:   # `AttitudeSource.apply` (one process): the sample and the raw sensors of step k
            attitude_filter_step(p.attitude, p.sample, p.raw)
        command = p.idle
        if flying:
            _cascade_step_compiled(k_control + j, outer_every, p.sample, p.outer_mem, p.table, p.command,
                                   p.setpoints, inner_step, inner_args)
            command = p.command
        finite = True
        for i in range(4):
            if not np.isfinite(command[i]):
                finite = False
        if finite:
            for i in range(4):
                p.held[i] = command[i]
        else:
            command = p.held
        if log.on:
            for i in range(12):
                log.state[i] = p.state[i]   # the state of step k, before the command acts
        _plant_step(p.memory, command, kp)
        if p.state[2] <= 0.0:
            ground_contact(p.state)
        due = False
        if log.on:
            due = _add_row(log.block, log.clock, kp * Ts, p.sample, log.state, command, p.wrench,
                           log.setpoints, log.omega)
        if not finite or due:
            return j + 1, not finite, due
    return n, False, False


@numba.njit(cache=True)
def _run_lmi(p, inner_args, k_plant, k_control, n, outer_every, flying, sensing, nav_active, filtering,
             noise, row, sensor_noise, sensor_row, log):
    """`_vehicle_block` with the LMI observer-based feedback as the inner step."""
    return _vehicle_block(p, observer_inner_step, inner_args, k_plant, k_control, n, outer_every, flying, sensing,
                          nav_active, filtering, noise, row, sensor_noise, sensor_row, log)


@numba.njit(cache=True)
def _run_ekf(p, inner_args, k_plant, k_control, n, outer_every, flying, sensing, nav_active, filtering,
             noise, row, sensor_noise, sensor_row, log):
    """`_vehicle_block` with the EKF-LQR kernel as the inner step."""
    return _vehicle_block(p, _ekf_inner_step, inner_args, k_plant, k_control, n, outer_every, flying, sensing,
                          nav_active, filtering, noise, row, sensor_noise, sensor_row, log)


@numba.njit(cache=True)
def _run_predictor(p, inner_args, k_plant, k_control, n, outer_every, flying, sensing, nav_active, filtering,
                   noise, row, sensor_noise, sensor_row, log):
    """`_vehicle_block` with the delay-predicting LMI loop (QP_TUNING 2) as the inner step."""
    return _vehicle_block(p, predictor_inner_step, inner_args, k_plant, k_control, n, outer_every, flying, sensing,
                          nav_active, filtering, noise, row, sensor_noise, sensor_row, log)


@numba.njit(cache=True)
def _run_ekf_predictor(p, inner_args, k_plant, k_control, n, outer_every, flying, sensing, nav_active,
                       filtering, noise, row, sensor_noise, sensor_row, log):
    """`_vehicle_block` with the delay-predicting EKF-LQR (QP_TUNING 2) as the inner step."""
    return _vehicle_block(p, ekf_predictor_inner_step, inner_args, k_plant, k_control, n, outer_every, flying,
                          sensing, nav_active, filtering, noise, row, sensor_noise, sensor_row, log)


KERNELS = {observer_inner_step: _run_lmi, _ekf_inner_step: _run_ekf, predictor_inner_step: _run_predictor,
           ekf_predictor_inner_step: _run_ekf_predictor}
"""The fused loop for each compiled inner step."""

FUSED = True
"""False: every `Simulation` steps one step at a time (tests and bench/ compare both paths)."""
_NO_SENSORS = np.zeros(1)
_NO_SENSOR_MEMORY = np.zeros(1, SENSOR_MEMORY)
_NO_SENSOR_NOISE = np.zeros((1, N_NOISE))


def fallback_reason(sim) -> str:
    """Why `sim` (a `gcs_tools.standalone.Simulation`) steps one step at a time now ("" if the
    fused loop applies)."""
    vehicle, plant, sensors = sim.vehicle, sim.plant, sim.sensors
    if not FUSED:
        return "switched off (vehicle_loop.FUSED)"
    recorder = None if sim.logger is None else sim.logger.recorder
    if recorder is not None and (type(recorder) is not FlightRecorder or "step" in vars(recorder)):
        return "the flight log's recorder is not a FlightRecorder"
    if sim.runner.answer is not sim.answer:
        return "the runner's answer was replaced"
    if type(vehicle) is not Vehicle or type(plant) is not Plant:
        return "the vehicle or the plant is a subclass"
    if sensors is not None and (type(sensors) is not SensorModel or sensors._pending):
        return "a sensor failure is due later" if sensors._pending else "the sensors are a subclass"
    attitude = vehicle.attitude
    if type(attitude) is not AttitudeSource or type(attitude.filter) is not AttitudeFilter or "apply" in vars(attitude):
        return "the attitude source or its filter is a subclass"
    if attitude.active and (sensors is None or attitude.imu is not sensors.raw):
        return "the attitude filter's gyro is not the sensor model's of each step"
    fc = vehicle.controller.fc
    if fc is None:
        return "no flight controller is built"
    if type(fc) is not FlightController or "step" in vars(fc):
        return "the flight controller's step was replaced"
    if fc.cascade_arrays()[0] not in KERNELS:
        return f"the inner loop {fc.inner.name!r} has no compiled step"
    return ""


class _Bound:
    """The parts of one `Simulation` and the kernel's entry point for them, rebuilt when an
    array they view is replaced (a new controller, trajectory table, command buffer or sensor
    output). Building the 16-array tuple and resolving the kernel's types cost ~15 us a call,
    more than the ten steps' arithmetic."""

    __slots__ = ("key", "ids", "parts", "inner_args", "entry")

    def __init__(self, key, parts, inner_args, entry):
        self.key, self.parts, self.inner_args, self.entry = key, parts, inner_args, entry
        self.ids = tuple(map(id, key))   # of objects `key` keeps alive: equal ids, the same objects

    def fits(self, key) -> bool:
        return self.ids == tuple(map(id, key))


def _bind(sim, fc, args):
    vehicle, plant, sensors = sim.vehicle, sim.plant, sim.sensors
    inner_step, inner_args, outer_mem, table = args
    sensing = sensors is not None
    parts = VehicleParts(plant.memory, plant.state, plant._sigma, plant.wrench,
                         sim.sample, sensors.memory if sensing else _NO_SENSOR_MEMORY,
                         sensors.raw if sensing else _NO_SENSORS, vehicle.navigation.output, outer_mem, table,
                         fc.command, fc.setpoints, sim.held, vehicle._idle, vehicle.attitude.filter.memory)
    example = (parts, inner_args, 0, 0, 1, 1, False, False, False, False, np.zeros((1, 9)), 0, _NO_SENSOR_NOISE, 0,
               _NO_LOG)
    entry = entry_point(KERNELS[inner_step], *example)
    return _Bound(_key(sim, fc, args), parts, inner_args, entry)


def _key(sim, fc, args) -> tuple:
    sensors = sim.sensors
    return (fc, fc.command, args[0], args[1], args[2], args[3], sim.sample, sim.held,
            sim.vehicle.navigation.output, None if sensors is None else sensors.raw, sim.vehicle.attitude.filter.memory)


def run(sim, n: int) -> tuple[int, bool]:
    """Up to n steps of `sim` in the fused loop (the caller checked `fallback_reason`). Returns
    (steps taken, invalid): invalid True when the last step's command was not finite (that step
    flew `sim.held`; the caller reports it, as the guard does, and goes on)."""
    vehicle, plant, sensors = sim.vehicle, sim.plant, sim.sensors
    status, fc = vehicle.status, vehicle.controller.fc
    args = fc.cascade_arrays()
    bound = sim.fused
    key = _key(sim, fc, args)
    if bound is None or not bound.fits(key):
        bound = sim.fused = _bind(sim, fc, args)
    parts, inner_args, kernel = bound.parts, bound.inner_args, bound.entry
    status.sample = sim.sample
    flying, nav_active, sensing = bool(status.flying), bool(vehicle.navigation.active), sensors is not None
    attitude = vehicle.attitude
    filtering = bool(attitude.active and not attitude.gyro_failed)   # `AttitudeSource.apply`'s choice
    outer_every = int(fc.outer_every)
    recorder = None if sim.logger is None else sim.logger.recorder
    log = _NO_LOG if recorder is None else LogParts(True, recorder._block, recorder._clock, sim._x,
                                                    sim.logger.setpoints, recorder._no_omega)
    done = 0
    while done < n:
        noise, row, available = plant.take_noise_rows()
        m = min(available, n - done)
        sensor_noise, sensor_row = _NO_SENSOR_NOISE, 0
        if sensing:
            if sensors._row == sensors.NOISE_BLOCK:
                sensors._noise = sensors.rng.standard_normal((sensors.NOISE_BLOCK, N_NOISE))
                sensors._row = 0
            sensor_noise, sensor_row = sensors._noise, sensors._row
            m = min(m, sensors.NOISE_BLOCK - sensor_row)
        steps, invalid, due = kernel(parts, inner_args, int(plant.k), int(fc.k), m, outer_every, flying, sensing,
                                     nav_active, filtering, noise, row, sensor_noise, sensor_row, log)
        plant.give_back_noise(available - steps)
        plant.k += steps
        if flying:
            fc.k += steps
        if sensing:
            sensors._row += steps
        done += steps
        if due:
            recorder.write_block()
        if invalid:
            return done, True
    return done, False
