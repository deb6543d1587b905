"""What the vehicle flies on: the EKF of the raw sensors, or the plant's exact state (pure).

PX4's ekf2 module in one object. The shells hand every boundary's newest SENSORS to
:meth:`Navigation.take` (in one process and split, at the same place: the boundary before
step k takes the sensors of step k - 1); when they end an IMU window the EKF
(`autopilot.estimation`) predicts and fuses. With QP_NAV_SRC = 1 and a plant that publishes
sensors, :meth:`Navigation.apply` writes the estimate's position and velocity into every
sample before the flight controller answers it, so the outer loops (10)-(12), the navigator,
the land detector and the telemetry see the estimate; the inner loop keeps its own observer of
the measured angles (the paper's). :meth:`Navigation.boundary` gives the commander its one view
of the estimate, `VehicleStatus.estimate_validity` (PX4's vehicle_local_position flags).

Frames: the estimate is NED inside the EKF; `position` / `velocity` here are the core's ENU.

The output (`Navigation.output`) is the EKF's state after each window, except under QP_TUNING 3
(`smooths_output`): there a GNSS fix's horizontal correction is spread over OUTPUT_TAU_S, as
PX4's EKF2 output predictor applies the delayed horizon's corrections to the published states
through a complementary filter (EKF2_TAU_VEL, EKF2_TAU_POS, 0.25 s), so the outer loops' angle
set-points see no step at 8 Hz. QP_TUNING 3's inner loop (pre-filter M* 332 N m/rad) turned
each such step into a torque spike past the rotors (3.8 N m asked in hover, 14 N m with a
drifting gyro), the body rates then alternated window to window, the EKF judged its gyro noisy
and froze its bias states (a gyro DRIFT never learnt; docs/fault_tilt.md sec. 6). The
default vehicle's soft loop (QP_TUNING 1) does not: its flights are unchanged.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot import parameters as P
from autopilot.estimation import ekf
from autopilot.estimation.estimator import EkfConfig, NavigationEkf
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.vehicle.estimate_validity import PERFECT, EstimateValidity
from autopilot.vehicle.land_detector import GROUND_HEIGHT
from autopilot.vehicle.messages import MAG_NED_GAUSS
from quadwire import signals as sig
from quadwire.signals import S_X

__all__ = ["Navigation", "SOURCE_TRUTH", "SOURCE_EKF", "FUSION_TIMEOUT_S"]

SOURCE_TRUTH, SOURCE_EKF = 0, 1
"""QP_NAV_SRC values."""
FUSION_TIMEOUT_S = {M.MAV_SYS_STATUS_SENSOR_GPS: 1.0, M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE: 0.5,
                    M.MAV_SYS_STATUS_SENSOR_3D_MAG: 0.5}
"""A sensor the EKF has not fused for this long [s] counts as rejected (timed out)."""
STALE_WITHHELD = (sig.VALID_GYRO, sig.VALID_ACCEL, sig.VALID_GNSS, sig.VALID_BARO, sig.VALID_MAG)
"""Sensors the EKF is not given while stale (`SensorReadings.stale`)."""
_STALE_WITHHELD_BITS = sum(STALE_WITHHELD)
LPOS_STALE_S = 1.0
"""The IMU missing this long [s] in one outage (a gyro or accelerometer off, stuck and found
stale, or dropping out again and again: `IMU_PROBATION_S`), the estimate is invalid in every
field: PX4's EKF2 stops without the IMU, and its commander takes a vehicle_local_position older
than 1 s as stale (checkPosVelValidity). The EKF here coasts meanwhile
(`autopilot.estimation.ekf`), so a shorter dropout is ridden through."""
IMU_PROBATION_S = 1.0
"""An IMU outage (the EKF without an IMU window) ends once the IMU has delivered for this long
[s] without a gap; the time it was missing meanwhile adds up (`Navigation.imu_missing_s`), so an
IMU that keeps dropping out (INTERMITTENT) is lost as one that stopped, while a single short
dropout is coasted through. PX4's sensor voter likewise keeps a sensor whose errors come densely
failed (DataValidator ERROR_FLAG_HIGH_ERRDENSITY)."""
IMU_BITS = M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
SENS_EN_GNSS0 = 1
"""EKF2_SENS_EN's bit 0: the EKF may fuse the (first) GNSS receiver (PX4's GNSS0)."""


OUTPUT_TAU_S = 0.25
"""Time constant [s] over which the output takes a GNSS fix's correction (`smooths_output`):
PX4's EKF2_TAU_VEL and EKF2_TAU_POS defaults."""
_RESET_FIELDS = ("initialised", "resets_pos", "resets_hgt", "resets_yaw", "resets_vel")
"""EKF status fields whose change makes the output take the state as it is (PX4 applies a reset
to its output predictor at once)."""
_VERTICAL = [2, 5]
"""The down position and velocity (NED) in the output's six: taken as they are (`_smoothed`)."""


_VALIDITIES: dict[tuple, EstimateValidity] = {}


def _validity(xy: bool, z: bool, v_xy: bool, v_z: bool, heading: bool, rejected: int) -> EstimateValidity:
    """The (frozen, so shareable) `EstimateValidity` of these fields: made once, then looked up,
    since it is asked at every boundary and takes the same few values (a frozen dataclass
    costs ~2 us to build)."""
    key = (bool(xy), bool(z), bool(v_xy), bool(v_z), bool(heading), int(rejected))
    v = _VALIDITIES.get(key)
    if v is None:
        v = _VALIDITIES[key] = EstimateValidity(*key)
    return v


def _since(v: float, t: float) -> float:
    """`NavigationEkf.since` on a time of the status's values (`ekf.StatusValues`): seconds from v
    to t (inf if never)."""
    return math.inf if v == -math.inf else t - v


def ekf_config(params, Ts: float, g: float) -> EkfConfig:
    """The EKF's numbers from the EKF2_* parameters; the declination of the field the vehicle
    assumes (`messages.MAG_NED_GAUSS`, PX4's world magnetic model at home)."""
    p = params
    return EkfConfig(ts=Ts, g=g, gyr_noise=p[P.EKF2_GYR_NOISE], acc_noise=p[P.EKF2_ACC_NOISE],
                     gyr_b_noise=p[P.EKF2_GYR_B_NOISE], acc_b_noise=p[P.EKF2_ACC_B_NOISE],
                     gps_p_noise=p[P.EKF2_GPS_P_NOISE], gps_v_noise=p[P.EKF2_GPS_V_NOISE],
                     baro_noise=p[P.EKF2_BARO_NOISE], head_noise=p[P.EKF2_HEAD_NOISE],
                     gps_p_gate=p[P.EKF2_GPS_P_GATE], gps_v_gate=p[P.EKF2_GPS_V_GATE],
                     baro_gate=p[P.EKF2_BARO_GATE], hdg_gate=p[P.EKF2_HDG_GATE], noaid_tout=p[P.EKF2_NOAID_TOUT],
                     req_eph=p[P.EKF2_REQ_EPH], req_nsats=p[P.EKF2_REQ_NSATS], hgt_ref=p[P.EKF2_HGT_REF],
                     mag_decl=math.atan2(MAG_NED_GAUSS[1], MAG_NED_GAUSS[0]))


class Navigation:
    """The navigation estimate and the source the outer loops fly on.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
        Its `sensors` are taken here; its `estimate_validity` written at each boundary.
    Ts, g : float
        The step [s] and gravity [m/s^2].

    Attributes
    ----------
    ekf : NavigationEkf
    output : ndarray (6,)
        The estimate's position [m] and velocity [m/s] (ENU) as of the last window.
    """

    def __init__(self, params, status, Ts: float = 1e-3, g: float = 9.81):
        self.params = params
        self.status = status
        self.Ts, self.g = Ts, g
        self._config = ekf_config(params, Ts, g)
        self.ekf = NavigationEkf(self._config)
        self.output = np.zeros(6)
        self._smooth: tuple[list, list] | None = None
        """QP_TUNING 3 (`smooths_output`): the output (NED position, velocity) and the EKF's last
        prediction increment of them (a window without a fix), as Python floats (six-element
        numpy arithmetic cost ~1 us an operation at every boundary)."""
        self._pv = self.ekf.x[ekf.X_P:ekf.X_V + 3]
        """The EKF's position and velocity (NED): a view of its state."""
        self._seen_fields = tuple(self.ekf.fields[name] for name in ("t_gnss_seen",) + _RESET_FIELDS)
        """The status fields a window's smoothing compares before and after (one-element views)."""
        self._masked = np.zeros(len(sig.RAW_SENSOR_FIELDS))
        self.active = False
        """The samples carry the estimate (QP_NAV_SRC 1 and the plant publishes sensors)."""
        self.imu_missing_s = 0.0
        """IMU time missing [s] in the current outage (0: none; `IMU_PROBATION_S`)."""
        self._imu_back_t: float | None = None   # start of the IMU's current run without a gap
        self._tilt_offset: tuple[float, float] | None = None
        """The EKF's roll and pitch minus the attitude filter's [rad] at the last boundary the gyro
        was not judged noisy (`tell_tilt`): what the filter's tilt is fused with while it is."""
        self._reconfigure = False
        self._source, self._tuning = params.get_int(P.QP_NAV_SRC), params.get_int(P.QP_TUNING)
        """QP_NAV_SRC and QP_TUNING, kept by `_param_changed` (asked 3 and 1 times a boundary)."""
        params.on_change(self._param_changed)

    def _param_changed(self, name: str, value: float) -> None:
        if name.startswith("EKF2_"):
            self._reconfigure = True  # at the next window, in both hosts alike
        elif name == P.QP_NAV_SRC:
            self._source = int(value)
        elif name == P.QP_TUNING:
            self._tuning = int(value)

    @property
    def source(self) -> int:
        """QP_NAV_SRC."""
        return self._source

    def take(self, k: int, raw, f_thrust: float = math.nan) -> None:
        """The SENSORS of step k (the newest at this boundary): kept (`SensorReadings.take`),
        and, if they end an IMU window, the EKF's predict and fusion; `f_thrust` [m/s^2] the
        specific force of the thrust commanded (T / m; NaN: none), for a noisy accelerometer."""
        readings = self.status.sensors
        if k <= readings.k:
            return
        readings.take(k, raw)
        if self._reconfigure:
            self._reconfigure = False
            self._config = ekf_config(self.params, self.Ts, self.g)
            self.ekf.reconfigure(self._config)
        smooth = self.smooths_output and (k + 1) % self._config.window == 0   # a window ends (`ekf_window`)
        if smooth:
            before = self._pv.tolist()
            seen = tuple([v[0] for v in self._seen_fields])
        if self.ekf.window(k, self._fusable(readings), f_thrust):
            x = self._pv.tolist()   # position and velocity, NED, as floats
            if smooth:
                x = self._smoothed(x, before, seen)
            else:
                self._smooth = None
            # e.position and e.velocity (NED -> ENU: east, north, -down) from one list, at every window
            n, e, d, vn, ve, vd = x
            self.output[:] = (e, n, -d, ve, vn, -vd)
            self._imu_outage(k * self.Ts)
        self.active = self.source == SOURCE_EKF and self.ekf.initialised

    @property
    def smooths_output(self) -> bool:
        """The output spreads a GNSS fix's correction over OUTPUT_TAU_S (QP_TUNING 3; module notes)."""
        return self._tuning == 3

    def _smoothed(self, x: list, before: list, seen: tuple) -> list:
        """The output (NED position and velocity) after a window that took the EKF's state from
        `before` to `x`: PX4's output predictor in the EKF's increments. A window without a new
        fix moves the output by the EKF's prediction (x - before); one with a fix by the last
        such prediction, the fix's correction left to the complementary term, which pulls the
        output toward x by T / OUTPUT_TAU_S a window (T the window). The EKF's first window, its
        resets (`_RESET_FIELDS`) and its windows without the IMU (coasting, and until the IMU is
        back for IMU_PROBATION_S: PX4's output predictor runs on the IMU; spread, an accelerometer
        OFF in the square mission came down 36.9 m from the failure instead of 18.4) are taken as
        they are, and so is the vertical (`_VERTICAL`):
        its corrections move the thrust, not the angle set-points, and a touchdown in a window
        with a fix was spread with it, so the land detector's condition came later and the loops
        flew against the ground (imu_drift_mission: touched down 4.7 deg tilted, levelled by the
        plant's ground unseen by the gyro, and the EKF walked 0.5 m on the ground)."""
        seen_now = [v[0] for v in self._seen_fields]
        if (self._smooth is None or not seen[1] or self.ekf.fields["imu_gap"][0] or self.imu_missing_s > 0.0
                or any(now != v for now, v in zip(seen_now[1:], seen[1:], strict=True))):
            self._smooth = (x, [0.0] * 6)
            return x
        out, prediction = self._smooth
        if seen_now[0] == seen[0]:
            prediction[:] = [a - b for a, b in zip(x, before)]
        gain = self._config.window * self.Ts / OUTPUT_TAU_S
        for i in range(6):   # the numpy form's operations, element by element: the same floats
            o = out[i] + prediction[i]
            out[i] = o + gain * (x[i] - o)
        for i in _VERTICAL:
            out[i] = x[i]
        return out

    def _imu_outage(self, t: float) -> None:
        """Count the IMU's missing time after the window ending at t [s] (`IMU_PROBATION_S`)."""
        if not self.ekf.initialised:
            return
        window_s = self._config.window * self.Ts
        if self.ekf.fields["imu_gap"][0]:
            self.imu_missing_s += window_s
            self._imu_back_t = None
        elif self.imu_missing_s > 0.0:
            if self._imu_back_t is None:
                self._imu_back_t = t
            elif t - self._imu_back_t >= IMU_PROBATION_S:
                self.imu_missing_s = 0.0
                self._imu_back_t = None

    def _fusable(self, readings) -> np.ndarray:
        """The raw sensors the EKF may fuse: a stale (stuck) GNSS, baro or mag is withheld (its
        valid bit cleared), as PX4's sensor voter drops a sensor whose DataValidator flags
        ERROR_FLAG_STALE_DATA, so the estimator sees no data from it (a stale gyro or
        accelerometer: no IMU window, the EKF coasts, and EKF2 without vehicle_imu stops);
        the GNSS is withheld too while EKF2_SENS_EN's bit 0 (GNSS0) is cleared (EKF2 then
        does not intend to fuse it: its local position goes invalid after EKF2_NOAID_TOUT)."""
        raw = readings.raw
        stale = readings.stale_bits & _STALE_WITHHELD_BITS
        if not self.params.get_int(P.EKF2_SENS_EN) & SENS_EN_GNSS0:
            stale |= sig.VALID_GNSS
        if not stale:
            return raw
        self._masked[:] = raw
        self._masked[sig.R_VALID] = float(int(raw[sig.R_VALID]) & ~stale)
        return self._masked

    def apply(self, sample: np.ndarray) -> None:
        """Position and velocity of `sample` (SENSOR_FIELDS) replaced by the estimate's, when
        the vehicle flies on the EKF (the 1 kHz path: one slice copy)."""
        sample[S_X:S_X + 6] = self.output

    def boundary(self, t: float) -> EstimateValidity:
        """The estimate's validity at time t [s] (PERFECT when the vehicle flies on the exact
        state), written into the status."""
        v = self.validity(t) if self.flies_on_ekf else PERFECT
        self.status.estimate_validity = v
        return v

    @property
    def flies_on_ekf(self) -> bool:
        """QP_NAV_SRC asks for the EKF and the plant publishes sensors."""
        return self.source == SOURCE_EKF and self.status.sensors.present

    def validity(self, t: float) -> EstimateValidity:
        """EKF2's flags at time t [s]: a quantity is valid while its aiding was fused within
        EKF2_NOAID_TOUT (PX4 keeps local position valid that long dead reckoning)."""
        tout = self.params[P.EKF2_NOAID_TOUT]
        st = self.ekf.values()   # every boundary: the status as floats once, not ~15 numpy scalars
        if st.initialised == 0.0 or self.imu_missing_s > LPOS_STALE_S:   # no IMU: EKF2 would have stopped
            return _validity(False, False, False, False, False, self._rejected(t, st))
        hpos = _since(st.t_hpos, t) <= tout
        vel = _since(st.t_vel, t) <= tout
        vpos = _since(st.t_vpos, t) <= tout
        return _validity(hpos, vpos, vel, vel or vpos, _since(st.t_hdg, t) <= tout, self._rejected(t, st))

    def rejected(self, t: float) -> int:
        """MAV_SYS_STATUS_SENSOR bits of the sensors the EKF rejects now: its last check failed,
        or it was not fused for FUSION_TIMEOUT_S; the IMU (gyro and accelerometer) during an outage:
        from a window without it until it has delivered for IMU_PROBATION_S again."""
        return self._rejected(t, self.ekf.values())

    def _rejected(self, t: float, st: ekf.StatusValues) -> int:
        """`rejected` of the EKF's status values `st` (`NavigationEkf.values`)."""
        bits = 0
        gps = M.MAV_SYS_STATUS_SENSOR_GPS
        if st.rej_gps_pos or st.rej_gps_vel or st.rej_gps_quality or _since(st.t_gnss_fused, t) > FUSION_TIMEOUT_S[gps]:
            bits |= gps
        baro = M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        if self.params.get_int(P.EKF2_HGT_REF) == 0 and (st.rej_baro
                                                         or _since(st.t_baro_fused, t) > FUSION_TIMEOUT_S[baro]):
            bits |= baro
        mag = M.MAV_SYS_STATUS_SENSOR_3D_MAG
        if st.rej_mag or _since(st.t_hdg, t) > FUSION_TIMEOUT_S[mag]:
            bits |= mag
        if st.imu_gap or self.imu_missing_s > 0.0:   # the IMU out, or not yet back for IMU_PROBATION_S
            bits |= IMU_BITS
        return bits | self.imu_noisy_bits(st.imu_noisy)

    def tell_tilt(self, angles) -> None:
        """The attitude filter's angles (phi, theta, psi) [rad] at a boundary, or None when no
        filter runs (QP_ATT_SRC 0, the measured angles flown): the EKF's tilt gap (NaN too while the
        IMU is out or on probation)
        (the status's tilt_gap, the roll and pitch between the two), which its gyro bias check needs
        (`ekf._gyro_bias_check`): a gyro bias tilts the EKF but not the filter, whose angles the
        accelerometer pulls back within tau_c; an accelerometer bias tilts both alike."""
        f = self.ekf.fields
        if angles is None or not f["initialised"][0] or f["imu_gap"][0] or self.imu_missing_s > 0.0:   # nor the IMU out
            f["tilt_gap"][0] = math.nan
            self._tilt_offset = None
            return
        roll, pitch, _ = ekf.euler(self.ekf.x)
        roll_f, pitch_f = float(angles[0]), -float(angles[1])   # theta: of the other sign
        f["tilt_gap"][0] = math.hypot(roll - roll_f, pitch - pitch_f)
        if not self.imu_noisy_bits() & M.MAV_SYS_STATUS_SENSOR_3D_GYRO:
            self._tilt_offset = (roll - roll_f, pitch - pitch_f)
        elif self._tilt_offset is not None:
            self.ekf.fuse_tilt(roll_f + self._tilt_offset[0], pitch_f + self._tilt_offset[1])

    def imu_noisy_bits(self, noisy: float | None = None) -> int:
        """MAV_SYS_STATUS_SENSOR bits of the IMU sensors the EKF judges noisy now (GARBAGE, a
        vibrating mount: `ekf._imu_sigma`), whatever the vehicle flies on (the EKF always runs):
        unhealthy in SYS_STATUS, as PX4's health checks clear the bit of an IMU its checks flag.
        Not while armed below the land detector's GROUND_HEIGHT: the ground's jolts at touchdown
        and lift-off look white from window to window (0.7 s of it at a landing), and the EKF
        rightly widens its noise for them, but they are not a fault of the IMU. `noisy`: the
        status's imu_noisy if the caller has read it (`NavigationEkf.values`)."""
        noisy = int(self.ekf.fields["imu_noisy"][0] if noisy is None else noisy)
        if noisy and self.status.armed and self.status.position[2] < GROUND_HEIGHT:
            return 0
        return ((M.MAV_SYS_STATUS_SENSOR_3D_GYRO if noisy & 1 else 0)
                | (M.MAV_SYS_STATUS_SENSOR_3D_ACCEL if noisy & 2 else 0))

    def solution(self, t: float) -> tuple:
        """The EKF at time t [s] as ESTIMATOR_STATUS says it (whatever QP_NAV_SRC flies on):
        (flags ESTIMATOR_*, velocity, horizontal position, height and heading test ratios
        (innovation^2 / (gate^2 S), EKF2's), 1-sigma horizontal and vertical accuracy [m],
        innovation-check failure bits (EKF2's innovation_check_flags: 1 velocity, 2 and 4
        horizontal position, 8 height, 16 heading), resets of position, height and yaw)."""
        e, v = self.ekf, self.validity(t)
        st = e.values()
        flags = M.ESTIMATOR_ATTITUDE if e.initialised and v.heading_valid else 0
        flags |= M.ESTIMATOR_VELOCITY_HORIZ if v.v_xy_valid else 0
        flags |= M.ESTIMATOR_VELOCITY_VERT if v.v_z_valid else 0
        if v.xy_valid:
            flags |= (M.ESTIMATOR_POS_HORIZ_REL | M.ESTIMATOR_POS_HORIZ_ABS | M.ESTIMATOR_PRED_POS_HORIZ_REL
                      | M.ESTIMATOR_PRED_POS_HORIZ_ABS)
        flags |= M.ESTIMATOR_POS_VERT_ABS if v.z_valid else 0
        flags |= M.ESTIMATOR_GPS_GLITCH if st.rej_gps_pos or st.rej_gps_vel else 0
        # EKF2's fake position (no horizontal aiding): MAVLink's constant position mode
        flags |= M.ESTIMATOR_CONST_POS_MODE if e.initialised and st.fake_pos else 0
        # ACCEL_ERROR also while the IMU is judged noisy (EKF2 reports its bad_acc_vertical so),
        # as SYS_STATUS says it (not for a touchdown's jolts: `imu_noisy_bits`)
        flags |= M.ESTIMATOR_ACCEL_ERROR if st.imu_gap or self.imu_noisy_bits(st.imu_noisy) else 0
        checks = ((1 if st.rej_gps_vel else 0) | (6 if st.rej_gps_pos else 0)
                  | (8 if st.rej_baro else 0) | (16 if st.rej_mag else 0))
        return (flags, st.ratio_vel, st.ratio_pos, st.ratio_hgt, st.ratio_mag, e.sigma_horizontal(),
                e.sigma_vertical(), checks, int(st.resets_pos), int(st.resets_hgt), int(st.resets_yaw))

    def prearm_failures(self, t: float) -> list[str]:
        """Why the estimate forbids arming now (PX4's estimator checks), empty if it does not;
        each fits a STATUSTEXT after "Preflight Fail: "."""
        if not self.flies_on_ekf:
            return []
        v = self.status.estimate_validity
        out = []
        if not self.ekf.initialised:
            out.append("ekf2 not aligned (no IMU)")
            return out
        if not (v.xy_valid and v.v_xy_valid):
            out.append("no position estimate (no GNSS)")
        if not (v.z_valid and v.v_z_valid):
            out.append("no height estimate")
        if not v.heading_valid:
            out.append("no heading estimate (no mag)")
        return out
