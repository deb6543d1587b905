"""The navigation EKF as an object: its configuration, one call per IMU window, its output.

`NavigationEkf.window(k, raw)` runs the compiled `autopilot.estimation.ekf.ekf_window` on the
plant's raw sensors of step k (`quadwire.signals.RAW_SENSOR_FIELDS`, core frame) through its
entry point (`quadwire.compiled.bound`: no dispatch per call). The output is read in the core
frame (`position`, `velocity`: ENU [m], [m/s]) for the outer loops, and in NED for MAVLink
and the log (`x`, `P`, `st`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from autopilot.estimation import ekf
from autopilot.frames import ned_to_enu
from quadwire.compiled import bound
from quadwire.signals import IMU_INTEG_STEPS, RAW_SENSOR_FIELDS

__all__ = ["EkfConfig", "NavigationEkf"]


@dataclass(frozen=True)
class EkfConfig:
    """The filter's numbers (`autopilot.estimation.ekf.CFG_FIELDS` says each one's meaning and
    unit); the defaults are PX4 EKF2's parameter defaults, the vehicle's from EKF2_* parameters."""

    ts: float = 1e-3
    window: int = IMU_INTEG_STEPS
    g: float = 9.81
    gyr_noise: float = 1.5e-2
    acc_noise: float = 3.5e-1
    gyr_b_noise: float = 1.0e-3
    acc_b_noise: float = 3.0e-3
    gps_p_noise: float = 0.5
    gps_v_noise: float = 0.3
    baro_noise: float = 3.5
    head_noise: float = 0.3
    gps_p_gate: float = 5.0
    gps_v_gate: float = 5.0
    baro_gate: float = 5.0
    hdg_gate: float = 2.6
    noaid_tout: float = 5.0
    req_eph: float = 3.0
    req_nsats: float = 6.0
    hgt_ref: float = 0.0
    mag_decl: float = 0.0
    gbias_init: float = 0.1
    abias_init: float = 0.2
    angerr_init: float = 0.1

    def array(self) -> np.ndarray:
        """The values as the kernels read them: a one-record `ekf.EKF_CONFIG` array (CFG_FIELDS)."""
        names = [f.name for f in fields(self)]
        assert tuple(names) == ekf.CFG_FIELDS, "EkfConfig and ekf.CFG_FIELDS must list the same fields"
        return np.array([tuple(float(getattr(self, n)) for n in names)], dtype=ekf.EKF_CONFIG)


class NavigationEkf:
    """One filter: the compiled arrays and the bound window call.

    Parameters
    ----------
    config : EkfConfig

    Attributes
    ----------
    x : ndarray (16,)
        Nominal state (NED, FRD; layout `ekf.X_*`).
    P : ndarray (15, 15)
        Error covariance.
    status : ndarray
        Status, one EKF_STATUS record (`ekf.EKF_STATUS`).
    st : numpy.void
        Its record (a view: st["t_hpos"] reads, st["tilt_gap"] = ... writes the kernels' array);
        `values()` reads it all as floats at once.
    fields : dict
        Each status field by name as a one-element view (fields["imu_gap"][0]): a read or write
        of one field from Python at a tenth of the record's st["imu_gap"] (a numpy scalar).
    """

    def __init__(self, config: EkfConfig = EkfConfig()):
        self.config = config
        self.cfg = config.array()
        self.x, self.P, self.status, self.hist, self._work = ekf.new_arrays(self.cfg)
        self.st = self.status[0]
        self._floats = self.status.view(np.float64)
        """The status as its float64 numbers (one view made once: `ndarray.view` of a record
        dtype runs numpy's Python-level safety check, ~2 us a call)."""
        self.fields = {name: self.status[name] for name in ekf.EKF_STATUS.names}
        self._f_thrust, self._initialised = self.fields["f_thrust"], self.fields["initialised"]
        self._t = self.fields["t"]
        self._window = bound(ekf.ekf_window, self.x, self.P, self.cfg, self.status, self.hist, self._work,
                             then=(np.zeros(len(RAW_SENSOR_FIELDS)), 0))
        self._fuse_tilt = bound(ekf.fuse_tilt, self.x, self.P, self.status, self.hist, self._work, then=(0.0, 0.0))

    def reconfigure(self, config: EkfConfig) -> None:
        """New noises, gates and timeouts from now on (the state is kept)."""
        self.config = config
        self.cfg[:] = config.array()

    def window(self, k: int, raw: np.ndarray, f_thrust: float = math.nan) -> bool:
        """The filter after the IMU window ending with step k (`raw`: the SENSORS of step k, a
        float64 array); False if k ends no new window (nothing done). `f_thrust` [m/s^2]: the
        specific force of the collective thrust commanded now (T / m; NaN: not known), which the
        prediction leans on while the accelerometer is judged noisy (`ekf._thrust_blend`)."""
        self._f_thrust[0] = f_thrust
        return self._window(raw, k)

    def values(self) -> ekf.StatusValues:
        """The status now as Python floats by name (`ekf.status_values`: v.t_hpos, v.rate0)."""
        return ekf.StatusValues._make(self._floats.tolist())

    def fuse_tilt(self, roll: float, pitch: float) -> int:
        """The attitude filter's roll and pitch [rad] (NED) fused as a tilt measurement
        (`ekf.fuse_tilt`: while the gyro is judged noisy); the components fused (0-2)."""
        return self._fuse_tilt(roll, pitch)

    @property
    def initialised(self) -> bool:
        """Aligned (roll and pitch from the first IMU window)."""
        return self._initialised[0] != 0.0

    @property
    def t(self) -> float:
        """Time of the estimate [s] (-inf before the first window)."""
        return float(self._t[0])

    @property
    def position(self) -> tuple[float, float, float]:
        """Estimated position, core frame (ENU) [m]."""
        return ned_to_enu.py_func(*self.x[ekf.X_P:ekf.X_P + 3].tolist())   # floats: the compiled map's answer

    @property
    def velocity(self) -> tuple[float, float, float]:
        """Estimated velocity, core frame (ENU) [m/s]."""
        return ned_to_enu.py_func(*self.x[ekf.X_V:ekf.X_V + 3].tolist())

    @property
    def euler_ned(self) -> tuple[float, float, float]:
        """Estimated (roll, pitch, yaw) [rad], NED/FRD."""
        return ekf.euler(self.x)

    def since(self, field: str, t: float) -> float:
        """Seconds from the status's time `field` (its name, "t_hpos") to t (inf if never)."""
        v = self.st[field]
        return math.inf if v == -math.inf else t - float(v)

    def sigma_horizontal(self) -> float:
        """1-sigma horizontal position accuracy [m] (sqrt(P_NN + P_EE))."""
        return math.sqrt(self.P[0, 0] + self.P[1, 1])

    def sigma_vertical(self) -> float:
        """1-sigma vertical position accuracy [m]."""
        return math.sqrt(self.P[2, 2])
