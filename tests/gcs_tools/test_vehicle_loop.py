"""The vehicle's fused 1 kHz loop (`gcs_tools.vehicle_loop`, issue 23) flies what the per-step
runner flies, to the bit: plant, sensors, controller, estimate and every message sent, in the
socket-free simulation and the embedded scenario backend; its guard holds a non-finite command
as the per-step guard does; and it says when it is not taken."""

import hashlib
import math

import numpy as np
import pytest
from mavlink_helpers import Driver, M, hover

from autopilot.parameters import ParameterRegistry
from gcs_tools import vehicle_loop
from gcs_tools.fault_delay import TUNING_3
from gcs_tools.scenario_tests.embedded import EmbeddedBackend
from gcs_tools.scenario_tests.engine import run_scenario
from gcs_tools.scenario_tests.schema import parse_text
from quadwire.wire import SensorFailure, SensorUnit


@pytest.fixture
def per_step():
    """`vehicle_loop.FUSED` off for the test's flights made inside `with per_step():`."""
    class Switch:
        def __enter__(self):
            vehicle_loop.FUSED = False

        def __exit__(self, *_exc):
            vehicle_loop.FUSED = True
    yield Switch()
    vehicle_loop.FUSED = True


def _digest(d: Driver) -> str:
    sim, fc = d.sim, d.vehicle.controller.fc
    h = hashlib.sha256()
    for a in (sim.plant.memory, sim.sensors.memory, sim.sensors.raw, sim.sample, fc._outer_mem, fc.command,
              fc.setpoints, np.asarray(fc.inner.estimate), d.vehicle.navigation.output):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(f"{sim.plant.k} {fc.k} {sim.invalid_commands}".encode())
    h.update(repr([m.to_dict() for m in d.out]).encode())
    return h.hexdigest()


def _mission(params: dict) -> tuple[str, str, str]:
    d = Driver(params)
    hover(d)
    lat, lon, _ = d.vehicle.origin.to_global(3.0, 2.0, 0.0)
    assert d.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, lon, 492.0)[0].result == M.MAV_RESULT_ACCEPTED
    d.run(1.5)
    d.command(M.MAV_CMD_NAV_LAND)
    d.run(1.0)
    fc = d.vehicle.controller.fc
    return _digest(d), d.sim.fallback, vehicle_loop.KERNELS[fc.cascade_arrays()[0]].__name__


FILTERED = {**TUNING_3, "QP_TUNING": 1}
"""The default vehicle's inner loops (QP_TUNING 1) on the attitude filter (QP_ATT_SRC 1, MPC_Z_P 5:
TUNING_3's, whose own loops are the delay predictors')."""


# slow (the two TUNING_3 cases): TUNING_3 is the default vehicle since session 20
# (tests/autopilot/test_parameters.py holds it), so they fly the lmi and ekf_lqr cases' flights again.
@pytest.mark.parametrize("params", [{"QP_CTRL": 0}, {"QP_CTRL": 1}, {"QP_CTRL": 0, "QP_NAV_SRC": 0},
                                    {"QP_CTRL": 0, "QP_TUNING": 2}, {"QP_CTRL": 1, "QP_TUNING": 2},
                                    pytest.param({**TUNING_3, "QP_CTRL": 0}, marks=pytest.mark.slow),
                                    pytest.param({**TUNING_3, "QP_CTRL": 1}, marks=pytest.mark.slow),
                                    {**FILTERED, "QP_CTRL": 0}, {**FILTERED, "QP_CTRL": 1}],
                         ids=["lmi", "ekf_lqr", "lmi-truth", "predictor", "ekf_predictor", "lmi-tuning3",
                              "ekf_lqr-tuning3", "lmi-filtered", "ekf_lqr-filtered"])
def test_the_fused_loop_flies_the_per_step_flight_to_the_bit(per_step, params):
    fused, why, kernel = _mission(params)
    tuning = params.get("QP_TUNING", ParameterRegistry().get_int("QP_TUNING"))   # 2 and 3: the predictors
    assert why == "" and kernel == ("_run_lmi", "_run_ekf", "_run_predictor",
                                    "_run_ekf_predictor")[params["QP_CTRL"] + 2 * (tuning in (2, 3))]
    with per_step:
        stepped, why_not, _ = _mission(params)
    assert why_not == "switched off (vehicle_loop.FUSED)"
    assert fused == stepped


def _gyro_episode(ftype: int) -> tuple[str, list, list, list]:
    """TUNING_3's EKF-LQR hovering, its gyro failed (`ftype`) for 1 s then restored, QP_ATT_TAU
    changed 1 s later: the digest, the fallback reasons met, the boundaries the measured angles'
    gains were switched (`fly_measured_angles`) and the vehicle's texts."""
    d = Driver({**TUNING_3, "QP_CTRL": 1, "SYS_FAILURE_EN": 1})
    hover(d)
    t0, reasons, switched, n = d.t, set(), [], len(d.out)
    for k in range(400):
        if k == 5:
            d.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GYRO, ftype, 0)
        if k == 105:
            d.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_TYPE_OK, 0)
        if k == 300:
            d.vehicle.params.set("QP_ATT_TAU", 0.3)   # a new filter (its memory replaced)
        before = d.vehicle.controller.measured_angles
        d.run(0.01)
        reasons.add(d.sim.fallback)
        if d.vehicle.controller.measured_angles != before:
            switched.append(round(d.t - t0, 2))
    texts = [m.text for m in d.out[n:] if m.get_type() == "STATUSTEXT"]
    return _digest(d), sorted(reasons), switched, texts


@pytest.mark.parametrize("ftype", [M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK], ids=["off", "stuck"])
def test_a_gyro_failed_and_restored_under_the_filter_flies_the_per_step_flight_to_the_bit(per_step, ftype):
    """The filter's cases in the fused loop: a gyro whose valid bit is off (OFF: the filter
    restarts each step on the measured angles), one declared failed at a boundary (`gyro_health`:
    the measured angles pass, the EKF-LQR switched to QP_TUNING 1's gains), its probation's restart
    and the switch back, a new QP_ATT_TAU: the per-step flight to the bit."""
    fused = _gyro_episode(ftype)
    with per_step:
        stepped = _gyro_episode(ftype)
    assert fused[1] in ([""], ["", "a sensor failure is due later"]), fused[1]
    assert stepped[1] == ["switched off (vehicle_loop.FUSED)"]
    assert len(fused[2]) == 2 and fused[2][1] - fused[2][0] > 1.0, fused[2]   # failed, back after the probation
    assert any("gyro failed" in t for t in fused[3]), fused[3]
    assert fused == stepped[:1] + (fused[1],) + stepped[2:]


def _nan_episode() -> tuple[str, int, bool]:
    d = Driver({"QP_CTRL": 0})
    hover(d)
    fc = d.vehicle.controller.fc
    mass = fc._o["m"]
    fc._o["m"] = math.nan   # the compiled cascade answers NaN thrust from the next outer step
    d.run(0.05)
    fc._o["m"] = mass
    finite = bool(np.all(np.isfinite(d.sim.plant.state)))
    d.run(0.5)
    return _digest(d), d.sim.invalid_commands, finite


def test_the_fused_guard_holds_a_non_finite_command_as_the_per_step_guard(per_step):
    fused = _nan_episode()
    with per_step:
        stepped = _nan_episode()
    assert fused[1] >= 40 and fused[2]   # the plant never flew the NaN
    assert fused == stepped


def test_a_sensor_failure_due_later_steps_per_step_until_it_acts():
    d = Driver({"QP_CTRL": 0})
    d.run(0.2)
    assert d.sim.fallback == ""
    d.sim.sensors.inject(SensorUnit.BARO, SensorFailure.OFF, d.sim.plant.k, t_on=d.t + 0.05)
    d.run(0.01)
    assert d.sim.fallback == "a sensor failure is due later"
    d.run(0.1)
    assert d.sim.fallback == "" and d.sim.sensors.failure(SensorUnit.BARO) == SensorFailure.OFF


def test_a_replaced_answer_is_flown_per_step():
    d = Driver({"QP_CTRL": 0})
    seen = []
    answer = d.sim.runner.answer
    d.sim.runner.answer = lambda sample: (seen.append(sample[0]), answer(sample))[1]
    d.run(0.02)
    assert d.sim.fallback == "the runner's answer was replaced" and len(seen) == 20


def test_an_attitude_filter_fed_otherwise_or_replaced_is_flown_per_step():
    """The fused loop steps the filter on the sensor model's raw sensors of each step
    (`AttitudeSource.attach_imu`, one process) with `AttitudeSource.apply`'s choice: a filter fed
    another array, or the split shells' order (the raw sensors of the step before), or an
    `apply` replaced, steps one step at a time."""
    d = Driver(TUNING_3)
    d.run(0.02)
    attitude = d.vehicle.attitude
    assert attitude.active and d.sim.fallback == ""
    raw = attitude.imu
    attitude.attach_imu(raw.copy())
    d.run(0.01)
    assert d.sim.fallback == "the attitude filter's gyro is not the sensor model's of each step"
    attitude.imu = None
    attitude.expect_imu_before()
    d.run(0.01)
    assert d.sim.fallback == "the attitude filter's gyro is not the sensor model's of each step"
    attitude.expect_imu_before(False)
    attitude.attach_imu(raw)
    d.run(0.01)
    assert d.sim.fallback == ""
    seen = []
    apply = attitude.apply
    attitude.apply = lambda sample: (seen.append(sample[0]), apply(sample))
    d.run(0.01)
    assert d.sim.fallback == "the attitude source or its filter is a subclass" and len(seen) == 10


TAKEOFF_LAND = """\
name: fused_takeoff_land
duration: 20
mission:
  items:
    - takeoff: {alt: 4}
    - waypoint: {north: 3, east: 2, alt: 4}
    - land
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.1, do: mission}
checks:
  items_reached: all
"""


def _kept(backends: list):
    """An `EmbeddedBackend` class whose instances are appended to `backends`."""
    class Kept(EmbeddedBackend):
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            backends.append(self)
    return Kept


TUNING_3_VEHICLE = "vehicle:\n  params: {" + ", ".join(f"{k}: {v}" for k, v in TUNING_3.items()) + "}\n"
VEHICLES = [pytest.param("", id="default"), pytest.param(TUNING_3_VEHICLE, id="tuning3", marks=pytest.mark.slow)]
"""slow (tuning3): TUNING_3 is the default vehicle since session 20 (tests/autopilot/test_parameters.py
holds it): the same flight as the default case's."""


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_embedded_runs_send_the_same_bytes_fused_and_per_step(per_step, vehicle):
    """The take-off, waypoint and landing (the filter's touchdown restart with TUNING_3)."""
    backends = []
    Kept = _kept(backends)
    fused = run_scenario(parse_text(TAKEOFF_LAND + vehicle), Kept)
    with per_step:
        stepped = run_scenario(parse_text(TAKEOFF_LAND + vehicle), Kept)
    assert fused.passed and stepped.passed
    assert backends[0].sim.fallback == "" and backends[1].sim.fallback != ""
    assert backends[0].sim.vehicle.attitude.active or not vehicle
    assert len(backends[0].log) > 10_000 and backends[0].digest() == backends[1].digest()
    assert backends[0].sim.plant.state.tobytes() == backends[1].sim.plant.state.tobytes()


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_the_flight_log_of_a_fused_run_is_the_per_step_log_to_the_byte(per_step, tmp_path, monkeypatch, vehicle):
    backends, recording = [], []
    run = vehicle_loop.run
    monkeypatch.setattr(vehicle_loop, "run", lambda sim, n: (recording.append(sim.logger.recorder is not None),
                                                             run(sim, n))[1])
    Kept = _kept(backends)
    for name, switch in (("fused", None), ("stepped", per_step)):
        with switch or _Nothing():
            res = run_scenario(parse_text(TAKEOFF_LAND + vehicle),
                               lambda sc, name=name: Kept(sc, tmp_path / f"{name}.ulg"))
        backends[-1].close()
        assert res.passed
    fused, stepped = (tmp_path / "fused.ulg").read_bytes(), (tmp_path / "stepped.ulg").read_bytes()
    assert len(fused) > 100_000 and fused == stepped
    assert recording.count(True) > 1000   # the armed flight's steps and rows ran fused
    assert backends[0].digest() == backends[1].digest()


class _Nothing:
    def __enter__(self):
        pass

    def __exit__(self, *_exc):
        pass
