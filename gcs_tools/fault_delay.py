"""Flights that measure fault rejection and the delay margin of the MAVLink vehicle (issue 22).

The one-process SITL (`gcs_tools.standalone.make_simulation`) driven as a ground station would:
arm, take off, hold; then the paper's full additive fault (-6 N, -10 N m pitch, -13 N m yaw) is
switched on (`hover_fault`), or the command reaches the plant late (`hover_delay`). The
surveillance flight with the fault (`surveillance_fault`) flies the paper's scenario trajectory
with the vehicle's tuning in process. Used by bench/fault_delay.py and the tests.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as M

from autopilot import parameters as P
from autopilot.control.gains import PAPER_GAINS
from autopilot.parameters import ParameterRegistry
from gcs_tools.standalone import make_simulation
from quadwire.faults import ActuatorFault

TUNING_1 = {P.QP_TUNING: 1, P.QP_ATT_SRC: 0, P.MPC_Z_P: PAPER_GAINS["ekf_lqr_surveillance"].k_p2}
"""The vehicle tuning of issues 10-21 (the default vehicle until issue 22): QP_TUNING 1's
delay-tolerant inner loops (25 ms) on the measured angles, the paper's EKF-LQR surveillance
gains for both controllers, MPC_Z_P as MPC_XY_P (3.6 1/s). Tests that pin its figures name it."""

TUNING_2 = {P.QP_TUNING: 2, P.MPC_Z_P: 5.0, P.QP_ATT_SRC: 0}
"""The vehicle tuning of issue 22 (docs/delay_design.md sec. 6): the delay-line inner loops of
QP_TUNING 2 on the measured angles and a vertical position gain MPC_Z_P of 5 1/s (QP_TUNING 1's
3.6), which holds the -6 N thrust loss within 0.85 m instead of 1.07 m."""

TUNING_3 = {P.QP_TUNING: 3, P.MPC_Z_P: 5.0, P.QP_ATT_SRC: 1}
"""Issue 22's vehicle tuning on the filtered angles (docs/fault_tilt.md): QP_TUNING 3's faster
fault estimates flown on the complementary attitude filter (QP_ATT_SRC 1, QP_ATT_TAU default),
MPC_Z_P 5 as TUNING_2."""

PAPER_FULL_FAULT = dict(d_thrust=-6.0, d_tau_phi=0.0, d_tau_theta=-10.0, d_tau_psi=-13.0)
"""The paper's scenario-1 fault [N, N m]."""


class _Station:
    """Packs commands as a GCS would and steps the simulation in 10 ms chunks."""

    def __init__(self, sim):
        self.sim = sim
        self.tx = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.rx = M.MAVLink(None, srcSystem=1, srcComponent=1)
        self._hb = -1e9

    def send(self, msg):
        buf = msg.pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) % 256
        return self.sim.handle(self.rx.parse_buffer(buf)[0], self.sim.t)

    def command(self, cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        return self.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    def run(self, seconds: float) -> None:
        for _ in range(int(round(seconds / 0.01))):
            self.sim.run_steps(10)
            if self.sim.t - self._hb >= 1.0:
                self._hb = self.sim.t
                self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
            self.sim.poll(self.sim.t)


def hovering(params: dict | None = None, altitude: float = 10.0, rotor_limits: bool = True, seed: int = 0,
             plant: dict | None = None, inner=None):
    """(station, simulation) with the vehicle holding `altitude` [m] above home after a take-off.

    `plant`: further plant configuration (`quadwire.plant_config.PlantConfig` fields, e.g.
    ``angle_noise_var``); `inner`: an inner loop factory ``(kind, prefilter, tuning) -> InnerLoop``
    in place of the vehicle's (gains not shipped, for measurements: docs/fault_tilt.md)."""
    sim = make_simulation(ParameterRegistry(overrides=params or {}), rotor_limits=rotor_limits, seed=seed,
                          **(plant or {}))
    if inner is not None:
        sim.vehicle.controller.inner_loop_factory = inner
        sim.vehicle.controller.fc = None
    st = _Station(sim)
    st.run(0.5)
    st.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    st.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + altitude)
    for _ in range(300):
        st.run(0.1)
        if sim.vehicle.landed_state == M.MAV_LANDED_STATE_IN_AIR and abs(sim.plant.state[2] - altitude) < 0.05:
            break
    st.run(2.0)
    return st, sim


GAIN_SET_B = (205.8, 2.738, 0.1665, 1.215, 1.427)
"""Gain set B of docs/delay_design.md sec. 6 (roll/pitch k_angle, k_rate, h_angle, h_rate,
h_fault): `search_line_gains` over the pi rate box, torque noise <= 0.6 N m, k_angle <= 250."""


def lmi_gains(rp) -> callable:
    """An inner loop factory (`hovering`'s `inner`) flying QP_TUNING 2's delay-line LMI loop with
    the roll/pitch gains `rp` (AxisGains or 5 numbers) in place of its own (yaw, D_m as QP_TUNING 2;
    not certified: for measurements); the EKF-LQR as the vehicle builds it."""
    from dataclasses import replace

    from autopilot.control.delay_design import AxisGains, predictor_delay_design
    from autopilot.vehicle.controller_assembly import default_inner_loop_factory
    design = replace(predictor_delay_design(), rp=rp if isinstance(rp, AxisGains) else AxisGains(*rp))

    def make(kind, prefilter, tuning):
        return design.inner_loop(prefilter) if kind == "lmi" else default_inner_loop_factory(kind, prefilter, tuning)
    return make


def noise_of(std_deg: float) -> dict:
    """The plant configuration with white angle noise of `std_deg` [deg] std, scaled from the paper's
    variance (0.34 deg: `PAPER_ANGLE_NOISE_VAR` to the bit)."""
    from quadwire.airframe import PAPER_ANGLE_NOISE_VAR
    return {"angle_noise_var": PAPER_ANGLE_NOISE_VAR * (std_deg / 0.34) ** 2}


def tilt_deg(state) -> float:
    """Angle between the body z axis and the vertical [deg]."""
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(state[6]) * math.cos(state[7])))))


@dataclass
class FlightFigures:
    """Peak tilt [deg], largest distance from the hold point or reference [m], whether a
    failsafe acted (failure detector, termination, or a mode the flight did not ask for)."""

    peak_tilt_deg: float
    position_error_m: float
    failsafe: bool
    messages: tuple = ()


def hover_fault(ctrl: int, params: dict | None = None, seconds: float = 10.0, scale: float = 1.0,
                rotor_limits: bool = False, seed: int = 0, plant: dict | None = None, inner=None) -> FlightFigures:
    """The paper's full fault (times `scale`) switched on in a 10 m hold; rotors unlimited by
    default (the paper's plant: the fault cannot be rejected by rotors of Table 2); `plant`,
    `inner` as `hovering`."""
    p = {P.QP_CTRL: ctrl, **(params or {})}
    st, sim = hovering(p, rotor_limits=rotor_limits, seed=seed, plant=plant, inner=inner)
    hold = sim.plant.state[0:3].copy()
    mode = sim.vehicle.commander.heartbeat().custom_mode
    fault = {k: scale * v for k, v in PAPER_FULL_FAULT.items()}
    sim.plant.set_fault(ActuatorFault(t_on=sim.t, **fault))
    tilt, err = 0.0, 0.0
    for _ in range(int(round(seconds / 0.01))):
        st.run(0.01)
        s = sim.plant.state
        tilt = max(tilt, tilt_deg(s))
        err = max(err, float(np.linalg.norm(s[0:3] - hold)))
    c = sim.vehicle.commander
    failsafe = bool(c.failure_detector.triggered or c.terminated or c.heartbeat().custom_mode != mode)
    return FlightFigures(tilt, err, failsafe)


def _delayed(answer, steps: int):
    line = collections.deque()

    def answer_late(sample):
        line.append(answer(sample).copy())
        return line.popleft() if len(line) > steps else line[0]
    return answer_late


def hover_delay(ctrl: int, delay_steps: int, params: dict | None = None, seconds: float = 20.0,
                seed: int = 0, plant: dict | None = None, inner=None) -> float:
    """Peak tilt [deg] of a 10 m hold with the command reaching the plant `delay_steps` ms late
    (default vehicle: rotor limits on); stops at 90 deg; `plant`, `inner` as `hovering`."""
    st, sim = hovering({P.QP_CTRL: ctrl, **(params or {})}, seed=seed, plant=plant, inner=inner)
    sim.runner.answer = _delayed(sim.vehicle.step, delay_steps)
    tilt = 0.0
    for _ in range(int(round(seconds / 0.01))):
        st.run(0.01)
        tilt = max(tilt, tilt_deg(sim.plant.state))
        if tilt > 90.0:
            break
    return tilt


def tuning_gains(controller: str, tuning: int, params: dict | None = None):
    """The outer gains QP_TUNING `tuning` flies `controller` ("lmi", "ekf_lqr") with (`params`:
    further parameter values, e.g. MPC_Z_P)."""
    from autopilot.vehicle.controller_assembly import controller_key
    params = ParameterRegistry(overrides={**(params or {}), P.QP_CTRL: 0 if controller == "lmi" else 1,
                                          P.QP_TUNING: tuning})
    return controller_key(params)[2]


def surveillance_fault(controller: str, tuning: int | None = None, seed: int = 0, params: dict | None = None,
                       plant: dict | None = None, inner=None, attitude_tau: float | None = None) -> FlightFigures:
    """The paper's surveillance flight with its full fault at 22 s, flown with the vehicle's
    inner loop and outer gains of `tuning` (QP_TUNING, default the vehicle's; `params`: further
    parameter values, e.g. MPC_Z_P, the others the vehicle's defaults, as `hover_fault` flies
    them), rotors unlimited (the paper's plant);
    position error = largest distance from the reference after the fault. `plant`: further
    plant configuration (e.g. ``angle_noise_var``); `inner`: an inner loop factory as `hovering`'s;
    `attitude_tau` [s]: the inner loop flies the complementary filter's angles (QP_ATT_SRC 1 with
    QP_ATT_TAU = attitude_tau, on the plant's raw sensors, one step at a time); by default the
    filter when QP_ATT_SRC (of `params`, else its default) is 1."""
    from autopilot.control.flight_controller import FlightController
    from autopilot.vehicle.controller_assembly import default_inner_loop_factory
    from gcs_tools.metrics import position_reference
    from gcs_tools.paper_flights import load_scenario
    from gcs_tools.simulate import simulate
    sc = load_scenario("surveillance")
    chosen = ParameterRegistry(overrides=params or {})
    tuning = chosen[P.QP_TUNING] if tuning is None else tuning
    if attitude_tau is None and chosen[P.QP_ATT_SRC] == 1:
        attitude_tau = chosen[P.QP_ATT_TAU]
    loop = (inner or default_inner_loop_factory)(controller, True, tuning)
    fc = FlightController(loop, tuning_gains(controller, tuning, params), sc.trajectory())
    flown = sc.plant(seed=seed, **(plant or {}))
    log = simulate(flown, fc, sc.n_steps()) if attitude_tau is None else _filtered_flight(flown, fc, sc.n_steps(),
                                                                                        seed, attitude_tau)
    ref = position_reference(log, sc.trajectory())
    after = log.t >= sc.fault.t_on
    err = float(np.linalg.norm(log.state[after, 0:3] - ref[after], axis=1).max())
    tilt = float(max(tilt_deg(s) for s in log.state[::5]))
    return FlightFigures(tilt, err, bool(log.diverged))


def _filtered_flight(plant, fc, n_steps: int, seed: int, tau: float):
    """`simulate`'s flight with the angles of every sample filtered (`AttitudeFilter`, the
    vehicle's QP_ATT_SRC 1) on the plant's raw sensors (`sitl.sensors.vehicle_sensors`):
    (t, state, diverged) as a namespace."""
    from types import SimpleNamespace

    from autopilot.estimation.attitude_filter import AttitudeFilter
    from gcs_tools.simulate import Runner
    from sitl.plant import bounds_status
    from sitl.sensors import vehicle_sensors
    sensors = vehicle_sensors(plant, seed)
    filt = AttitudeFilter(tau, plant.config.Ts)

    def answer(sample):
        filt.step(sample, sensors.raw)
        return fc.step(sample)
    states = np.empty((n_steps, 12))

    def record(k, _command):
        states[k] = plant.state
        return bounds_status(plant.state)
    n, status = Runner(plant, answer, sensors=sensors).run_steps(n_steps, record)
    return SimpleNamespace(t=plant.config.Ts * np.arange(n), state=states[:n], diverged=bool(status))
