"""Layouts of the two signals that cross between plant and flight controller each 1 ms step.

Both are flat float64 arrays so the compiled kernels on either side read them without
copies. Frames are the paper's: positions x, y, z with z up [m], ZYX Euler angles [rad].
"""

SENSOR_FIELDS = ("t", "phi", "theta", "psi", "x", "y", "z", "vx", "vy", "vz")
"""Sensor sample: simulation time [s], measured angles [rad], position [m], velocity [m/s]."""
S_T, S_PHI, S_THETA, S_PSI, S_X, S_Y, S_Z, S_VX, S_VY, S_VZ = range(len(SENSOR_FIELDS))
S_ANGLES = 1
"""Index of the first of the three measured angles."""

COMMAND_FIELDS = ("thrust", "tau_phi", "tau_theta", "tau_psi")
"""Actuator command: total thrust F_t [N] and torques [N m] of eq. (1)."""
C_THRUST, C_TAU_PHI, C_TAU_THETA, C_TAU_PSI = range(len(COMMAND_FIELDS))

STATE_FIELDS = ("x", "y", "z", "vx", "vy", "vz",
                "phi", "theta", "psi", "phi_dot", "theta_dot", "psi_dot")
"""Plant state (ground truth): position [m], velocity [m/s], angles [rad], Euler rates [rad/s]."""
X_X, X_Y, X_Z, X_VX, X_VY, X_VZ, X_PHI, X_THETA, X_PSI, X_PHI_DOT, X_THETA_DOT, X_PSI_DOT = range(12)

SETPOINT_FIELDS = ("phi_d", "theta_d", "psi_d", "x_d", "y_d", "z_d", "vx_d", "vy_d", "vz_d")
"""The flight controller's set-points, logged with each step (`quadwire.log_row`): attitude
set-points [rad], position reference [m], velocity set-point [m/s]."""

RAW_SENSOR_FIELDS = ("t_imu", "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z",
                     "dt_ang", "dang_x", "dang_y", "dang_z", "dt_vel", "dvel_x", "dvel_y", "dvel_z",
                     "t_mag", "mag_x", "mag_y", "mag_z",
                     "t_baro", "pressure", "temperature",
                     "t_gnss", "gnss_x", "gnss_y", "gnss_z", "gnss_vx", "gnss_vy", "gnss_vz",
                     "eph", "epv", "fix_type", "satellites", "valid")
"""The plant's raw sensors (`sitl.sensors`, wire message SENSORS), core frame like every signal
here: body axes Forward-Left-Up, world East-North-Up about the plant's origin (the autopilot
turns them into FRD / NED / geodetic in `autopilot.frames`).

t_imu [s]: time of the newest IMU sample; gyro [rad/s] body rates; accel [m/s^2] specific
force (gravity included: +g along body up at rest); dt_ang [s], dang [rad]: the gyro
integrated over the samples of the current integration window (PX4's vehicle_imu delta_angle_dt
and delta_angle; the windows are IMU_INTEG_STEPS steps aligned on k % IMU_INTEG_STEPS == 0, so
the message of a step k with (k + 1) % IMU_INTEG_STEPS == 0 carries a whole window); dt_vel [s],
dvel [m/s]: the accelerometer likewise (delta_velocity_dt, delta_velocity); t_mag [s], mag [gauss]; t_baro [s],
pressure [Pa], temperature [deg C]; t_gnss [s] (time the fix is valid for, latency not
included), gnss position [m] and velocity [m/s] (ENU), eph / epv [m], fix_type (GPS_FIX_TYPE),
satellites; valid: bit mask VALID_* of the sensors whose values are current. A t_* field that
stops advancing: no new sample of that sensor (off, intermittent)."""
(R_T_IMU, R_GYRO, _R_GY, _R_GZ, R_ACCEL, _R_AY, _R_AZ, R_DT_ANG, R_DANG, _R_DAY, _R_DAZ, R_DT_VEL, R_DVEL,
 _R_DVY, _R_DVZ, R_T_MAG, R_MAG, _R_MY, _R_MZ, R_T_BARO, R_PRESSURE,
 R_TEMPERATURE, R_T_GNSS, R_GNSS_POS, _R_GNY, _R_GNZ, R_GNSS_VEL, _R_GVY, _R_GVZ, R_EPH, R_EPV, R_FIX_TYPE,
 R_SATELLITES, R_VALID) = range(len(RAW_SENSOR_FIELDS))
IMU_INTEG_STEPS = 10
"""Plant steps per IMU integration window (10 ms at 1 kHz: the estimator's prediction period,
PX4's EKF2_PREDICT_US 10000 us and its IMU down-sampling to it)."""
VALID_GYRO, VALID_ACCEL, VALID_MAG, VALID_BARO, VALID_GNSS = 1, 2, 4, 8, 16
"""Bits of the `valid` field, one per sensor (the order of `quadwire.wire.SensorUnit`)."""
