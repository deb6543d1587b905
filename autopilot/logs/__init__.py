"""The flight logs: ULog (.ulg) and MAVLink telemetry logs (.tlog), a pair per arming.

`ulog` writes PX4's ULog, `tlog` the .tlog format, `logger` (PX4's logger) opens and closes
them per arming and is fed by the shells; `log_store` is the shells' log directory, listed for
the MAVLink log protocol and FTP. The writers are pure: bytes in memory, files only through the
store the shell injects.

May import: `autopilot.mavlink`, `autopilot.parameters`, `autopilot.control`,
`autopilot.frames`, `quadwire`. Never the vehicle or the shells.
"""
