"""A shipped mission through sensor drift (`imu_drift_mission`, FAILURE_TYPE_DRIFT, issue 21):
flown on the navigation EKF (QP_NAV_SRC 1), the square passes its checks through a gyro and
then an accelerometer drift of 20 s each, and its flight log shows the gyro drift as injected
(`sensor_combined` against `vehicle_angular_velocity_groundtruth` in the .ulg, pyulog: the
difference grows at `sitl.sensors.DRIFT_RATE` on every axis) while the EKF rejected nothing.
(The accelerometer's closed form is checked in hover, `tests/autopilot/vehicle/test_sensor_drift.py`:
the log has no true specific force to hold a manoeuvring vehicle's against.)"""
from __future__ import annotations

import numpy as np
import pytest
from pyulog import ULog

from gcs_tools.fault_delay import TUNING_3
from gcs_tools.scenario_tests.embedded import EmbeddedBackend
from gcs_tools.scenario_tests.engine import run_scenario
from gcs_tools.scenario_tests.runner import shipped_files
from gcs_tools.scenario_tests.schema import apply_sweep_point, load_file
from sitl.sensors import DRIFT_RATE


def _mean(data, field, t0, t1):
    t = data["timestamp"] * 1e-6
    return float(np.mean(data[field][(t >= t0) & (t < t1)]))


# slow (tuning_3): TUNING_3 is the default vehicle since session 20 (tests/autopilot/test_parameters.py
# holds it): the defaults' flight again.
@pytest.mark.parametrize("tuning", ["defaults", pytest.param("tuning_3", marks=pytest.mark.slow)])
def test_the_square_flies_through_gyro_and_accel_drift_on_the_ekf(tmp_path, tuning):
    """The shipped file (the defaults), and with issue 22's vehicle (`TUNING_3`): before
    its navigation output spread the GNSS fixes' corrections (`Navigation.smooths_output`), the
    gyro's log showed -0.0109 rad/s of pitch drift against -0.0185 +- 0.004: its stiff inner loop
    turned each fix's step of the angle set-points into a saturated torque spike at the boundary,
    and the log pairs the gyro of the step before each boundary (sensor_combined) with the true
    rates of the boundary (1 ms later, interpolated at 100 Hz) across the spike. Now (seed 0)
    +0.0197 / -0.0170 / -0.0190 rad/s on FLU x / y / z (the defaults: +0.0201 / -0.0165 / -0.0191)."""
    (path,) = [f for f in shipped_files() if f.stem == "imu_drift_mission"]
    sc = load_file(path)
    if tuning == "tuning_3":
        sc = apply_sweep_point(sc, {f"params.{k}": v for k, v in TUNING_3.items()})
    assert sc.parameters()["QP_NAV_SRC"] == 1
    ulg = tmp_path / "drift.ulg"
    res = run_scenario(sc, lambda s: EmbeddedBackend(s, ulog_path=ulg), file=str(path))
    assert res.passed, res.failures()
    on = {text.split()[1]: t for t, _sev, text in res.texts if text.startswith("Failure: ") and " drift at " in text}
    assert set(on) == {"gyro", "accel"} and on["accel"] - on["gyro"] == pytest.approx(20.0, abs=0.02)
    log = ULog(str(ulg), ["sensor_combined", "estimator_status", "vehicle_angular_velocity_groundtruth"])
    imu = log.get_dataset("sensor_combined").data
    truth = log.get_dataset("vehicle_angular_velocity_groundtruth").data
    t_imu = imu["timestamp"] * 1e-6
    t0 = on["gyro"]
    for axis, sign in ((0, 1.0), (1, -1.0), (2, -1.0)):   # the drift on every FLU axis: FRD +b, -b, -b
        # The gyro against the true rates (the mission's turns), its bias cancelled by the difference.
        err = imu[f"gyro_rad[{axis}]"] - np.interp(t_imu, truth["timestamp"] * 1e-6, truth[f"xyz[{axis}]"])
        change = err[(t_imu >= t0 + 17.0) & (t_imu < t0 + 20.0)].mean() - err[(t_imu >= t0 - 3.0) & (t_imu < t0)].mean()
        assert change == pytest.approx(sign * DRIFT_RATE[0] * 18.5, abs=0.004), axis     # 0.0185 rad/s
    status = log.get_dataset("estimator_status").data
    assert (status["innovation_check_flags"] == 0).all()     # the EKF followed both drifts within its gates


@pytest.mark.slow
def test_the_drift_crosses_the_wire_split_with_the_embedded_verdicts():
    """Split (`sitl plant` and the autopilot over Zenoh): the DRIFTs reach the plant as
    SENSOR_FAULTs (wire version 8) and the mission passes as embedded (real time: ~90 s, slow)."""
    from gcs_tools.scenario_tests.split import SplitBackend

    (path,) = [f for f in shipped_files() if f.stem == "imu_drift_mission"]
    sc = load_file(path)
    backends = []

    def split(s):
        backends.append(SplitBackend(s))
        return backends[-1]

    s = run_scenario(sc, split)
    assert not s.error, s.error
    assert s.passed, s.failures()
    (b,) = backends
    said = [x for x in b.output if "sensor failure:" in x]
    assert any("GYRO DRIFT" in x for x in said) and any("ACCEL DRIFT" in x for x in said), b.output[-20:]
