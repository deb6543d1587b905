"""The flight controller, in rooms by job; a room imports only the rooms below it.

Rooms (top to bottom; the import-linter contracts in pyproject.toml hold the order)
-----------------------------------------------------------------------------------
shells
    The processes: the autopilot process behind Zenoh and the MAVLink UDP/TCP endpoint. The
    only room that opens sockets, reads the clock or sleeps.
vehicle
    PX4's rooms, pure: the vehicle facade, commander, navigator, offboard, failsafes, detectors,
    the command table, telemetry builders.
logs
    The flight logs, pure: ULog and .tlog writers, the per-arming logger, the shells' log store.
    Beside the vehicle: neither imports the other.
mavlink
    The MAVLink protocol core: dialect, PX4 modes, parameter/mission/FTP/log protocol machines.
parameters
    The one parameter registry (module `autopilot.parameters`).
estimation
    The navigation EKF, pure (beside control, neither importing the other): position, velocity,
    attitude and IMU biases from the raw sensors (issue 21).
control
    The paper's mathematics, pure: attitude model, LMI design, inner and outer loops, the
    cascade, trajectories, the EKF-LQR baseline, the shipped designs.
frames
    The core frame <-> MAVLink NED/FRD maps (module `autopilot.frames`), imported by every room.

The sub-packages import nothing when imported themselves: import the module you need.
"""
