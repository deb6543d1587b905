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
