"""PX4's rooms, pure: the MAVLink vehicle the shells host.

The facade (`vehicle`) routes messages to the commander (arming, modes), the command table
(`commands`), navigator and mission sequencer, offboard, manual control, heading, failsafes,
failure and land detectors, fault injection requests, the controller assembly (which inner and
outer loops fly) and the telemetry builders (`messages`, `vehicle_status`). Time is passed in
(simulation and wall clock); nothing here opens a socket, reads the clock or sleeps.

May import: `autopilot.control`, `autopilot.parameters`, `autopilot.mavlink`,
`autopilot.frames`, `quadwire`. Never the logs or the shells.
"""
