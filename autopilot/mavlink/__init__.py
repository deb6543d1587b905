"""Pure MAVLink protocol core: message building and protocol state machines.

No sockets, no clock, no `pymavlink.mavutil`: messages are objects of the pymavlink common
dialect (`pymavlink.dialects.v20.common`), times are passed in (simulation time ``t_sim`` and
wall-clock time ``t_wall``, both [s]). The shell in `autopilot.shells.mavlink_endpoint` packs and
moves them; the commander in `autopilot.vehicle.commander` owns the state they describe.

May import: `autopilot.parameters`, `autopilot.frames`, pymavlink's dialect. Never the vehicle,
the logs or the shells.

Modules
-------
dialect
    The dialect, PX4 custom-mode numbering, COMMAND_ACK / STATUSTEXT builders, link timers.
params
    Parameter protocol over `autopilot.parameters.ParameterRegistry`.
mission
    Mission items (validation, frames), upload/download state machine.
telemetry
    Per-message rates in simulation time (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE).
events, event_messages, event_catalog, component_metadata
    PX4's events protocol (EVENT, CURRENT_EVENT_SEQUENCE, REQUEST_EVENT, RESPONSE_EVENT_ERROR),
    its messages (registered in the common dialect), the events quadpilot raises and their
    libevents JSON, and the COMPONENT_METADATA / FTP files a ground station decodes them with.
"""
