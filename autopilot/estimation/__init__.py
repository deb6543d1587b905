"""The navigation estimator, pure: an EKF in the spirit of PX4's EKF2 (issue 21).

`autopilot.estimation.ekf`: position, velocity, attitude and IMU biases from the plant's raw
sensors (IMU windows at 100 Hz, GNSS with its latency, barometer, magnetometer), compiled.
The vehicle (`autopilot.vehicle.navigation`) builds it from the EKF2_* parameters and flies its
output in the outer loops.

May import: numpy, numba, and of ours only `autopilot.frames` and `quadwire`. Never the
vehicle, logs, MAVLink, parameters or shells; no sockets, no Zenoh, no clock.
"""
