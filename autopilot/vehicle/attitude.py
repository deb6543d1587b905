"""The angles the inner loop flies on (QP_ATT_SRC; not in the paper; docs/fault_tilt.md).

QP_ATT_SRC 0 (default): the plant's measured angles as they come (the paper's measurement,
white noise of 0.34 deg std). QP_ATT_SRC 1: the complementary filter of the 1 kHz gyro and
those angles (`autopilot.estimation.attitude_filter`, crossover time constant QP_ATT_TAU),
written into every sample before the cascade answers it, as the navigation room writes the
estimate's position. The filter needs the gyro reading of every step: the host hands the
array the plant's sensor model writes each step before the vehicle answers it
(`attach_imu`: the one-process hosts, `gcs_tools.standalone.make_simulation`). The split
shells receive the raw sensors once a boundary, so there QP_ATT_SRC 1 has no IMU: the vehicle
refuses to arm (`prearm_failures`) rather than fly the measured angles it was told not to.
"""
from __future__ import annotations

import numpy as np

from autopilot import parameters as P
from autopilot.estimation.attitude_filter import AttitudeFilter

__all__ = ["AttitudeSource"]


class AttitudeSource:
    """QP_ATT_SRC's choice and the filter it runs.

    Parameters
    ----------
    params : ParameterRegistry
    Ts : float
        Step [s].
    """

    def __init__(self, params, Ts: float = 1e-3):
        self.params = params
        self.Ts = Ts
        self.filter = AttitudeFilter(params[P.QP_ATT_TAU], Ts)
        self.imu: np.ndarray | None = None
        """The raw sensors of the current step (RAW_SENSOR_FIELDS), written by the host before each
        answer (None: no 1 kHz IMU, the split shells)."""
        params.on_change(self._param_changed)

    def _param_changed(self, name: str, value: float) -> None:
        if name == P.QP_ATT_TAU:
            self.filter = AttitudeFilter(float(value), self.Ts)
        elif name == P.QP_ATT_SRC:
            self.filter.reset()

    def attach_imu(self, raw: np.ndarray) -> None:
        """The host's array of each step's raw sensors (`sitl.sensors.SensorModel.raw`)."""
        self.imu = raw

    @property
    def active(self) -> bool:
        """QP_ATT_SRC 1 with a 1 kHz IMU attached."""
        return self.imu is not None and self.params.get_int(P.QP_ATT_SRC) == 1

    def prearm_failures(self) -> list[str]:
        """Why QP_ATT_SRC forbids arming (it fits a STATUSTEXT after "Preflight Fail: ")."""
        if self.params.get_int(P.QP_ATT_SRC) == 1 and self.imu is None:
            return ["QP_ATT_SRC 1: no 1 kHz gyro"]
        return []

    def apply(self, sample: np.ndarray) -> None:
        """The sample's angles replaced by the filtered ones (one compiled call)."""
        self.filter.step(sample, self.imu)
