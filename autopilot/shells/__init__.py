"""The process shells: receive, call the pure rooms, send.

`fc_process` is the autopilot process (console script ``autopilot``, or
``python -m autopilot.shells.fc_process``): the flight controller or the MAVLink vehicle behind
Zenoh, stepped by the plant's samples, around its two shells: `fc_shell` (`FcShell`, a bare
flight controller: samples answered, step matching, liveness) and `vehicle_shell`
(`VehicleShell`, the MAVLink vehicle's step boundaries). `mavlink_endpoint` is the UDP/TCP
MAVLink link, with a non-blocking poll. The only room that opens sockets, reads the clock or sleeps.

May import every room of `autopilot` and `quadwire`; nothing imports it but the ground tools.
"""
