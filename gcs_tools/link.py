"""A small pymavlink ground-station client for the quadpilot vehicle (or any PX4-like one).

:class:`MavlinkLink` is what the ``gcs`` MAVLink subcommands and ``gcs demo`` are built on:

* ``connect()`` waits for the vehicle's HEARTBEAT and raises :class:`LinkTimeout` when none
  comes (it never returns None);
* parameters (``param_get`` / ``param_set``, INT32 values PX4-style, bytewise);
* missions with the MAVLink mission protocol (MISSION_COUNT, MISSION_REQUEST_INT,
  MISSION_ITEM_INT, MISSION_ACK), from :class:`PlanItem` lists or ``QGC WPL 110`` files; a
  refused upload raises :class:`MissionError` with the vehicle's MAV_MISSION_RESULT;
* arm / disarm, PX4 modes by name (numbering of :mod:`autopilot.mavlink.dialect`), take-off,
  land, RTL, goto (MAV_CMD_DO_REPOSITION), offboard position targets
  (SET_POSITION_TARGET_LOCAL_NED);
* faults: MAV_CMD_INJECT_FAILURE (motors) and quadpilot's additive fault (command 31010);
* telemetry recording (LOCAL_POSITION_NED, ATTITUDE, MISSION_ITEM_REACHED, STATUSTEXT,
  HEARTBEAT) into :class:`Telemetry`, whose ``arrays()`` are numpy arrays.

Every wait pumps the link: messages are dispatched to the state, the recorders and the
listeners, and a GCS HEARTBEAT goes out once a second of wall-clock time, so the vehicle's
data-link-loss failsafe (``COM_DL_LOSS_T``) never trips while a script waits.

Frames and units: MAVLink's local NED [m] (origin on the ground at the vehicle's boot home),
angles in radians unless the name ends in ``_deg``, times: ``*_s`` of simulation time when they
come from the vehicle (``time_boot_ms``), timeouts in seconds of wall-clock time.

The link is this module's connection, receiving, waits, commands and faults, with the protocol
clients as mixins in their own modules: parameters (`gcs_tools.link_params`), missions
(`gcs_tools.link_mission`), go-to and offboard targets (`gcs_tools.link_offboard`). The pure
parts, usable without a vehicle, live in `gcs_tools.plan_files` (mission, .plan, parameter and
trajectory files), `gcs_tools.link_common` (errors, names, modes, NED <-> geodetic) and
`gcs_tools.watch` (``gcs watch``'s view); this module re-exports them, with :class:`Telemetry`.
"""
from __future__ import annotations

import contextlib
import math
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# MAVLink 2 only (the vehicle drops MAVLink 1): pymavlink reads this when a connection picks
# its dialect, so it must be set before the first mavlink_connection().
os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from autopilot import frames  # noqa: E402
from autopilot.mavlink.dialect import QP_CMD_ADDITIVE_FAULT, Mode  # noqa: E402
from autopilot.mavlink.dialect import mavlink2 as M  # noqa: E402
from gcs_tools.link_common import (  # noqa: E402
    CommandRefused,
    LinkError,
    LinkTimeout,
    MissionError,
    ParamError,
    command_name,
    global_to_ned,
    message_text,
    mode_display_name,
    mode_name,
    ned_to_global,
    parse_mode,
)
from gcs_tools.link_mission import MissionClient  # noqa: E402
from gcs_tools.link_offboard import POSITION_ONLY_MASK, OffboardClient  # noqa: E402
from gcs_tools.link_params import ParamClient  # noqa: E402
from gcs_tools.plan_files import (  # noqa: E402
    PlanItem,
    Trajectory,
    format_param_file,
    format_plan,
    format_wpl,
    parse_param_file,
    parse_plan,
    parse_wpl,
    read_mission,
    read_wpl,
    write_mission,
    write_wpl,
)
from gcs_tools.watch import WatchView  # noqa: E402

__all__ = ["DEFAULT_URL", "LinkError", "LinkTimeout", "CommandRefused", "MissionError", "ParamError",
           "PlanItem", "read_wpl", "write_wpl", "parse_wpl", "format_wpl", "parse_mode", "mode_name",
           "mode_display_name", "ned_to_global", "global_to_ned", "Telemetry", "MavlinkLink", "parse_plan",
           "format_plan", "read_mission", "write_mission", "parse_param_file", "format_param_file", "Trajectory",
           "WatchView", "POSITION_ONLY_MASK"]

DEFAULT_URL = "udpin:127.0.0.1:14550"
"""Where PX4 SITL (and quadpilot's standalone server) sends a ground station's traffic."""
GCS_HEARTBEAT_PERIOD = 1.0
"""Wall-clock seconds between our GCS HEARTBEATs (MAVLink's 1 Hz convention)."""
INT32_UNSET = 2**31 - 1
"""COMMAND_INT x/y value meaning "not given"."""



# =============================================================================================
# Pure: telemetry record
# =============================================================================================
@dataclass
class Telemetry:
    """Telemetry of one vehicle as it arrived; :meth:`arrays` turns it into numpy arrays.

    Times ``t_s`` are the vehicle's simulation time (``time_boot_ms``) [s]; messages without a
    time field (MISSION_ITEM_REACHED, STATUSTEXT, HEARTBEAT) carry the latest time seen.

    Attributes
    ----------
    position : list of tuple
        LOCAL_POSITION_NED rows ``(t_s, north_m, east_m, down_m, vn_m_s, ve_m_s, vd_m_s)``.
    attitude : list of tuple
        ATTITUDE rows ``(t_s, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed)`` [rad, rad/s]
        (FRD body, yaw from North).
    reached : list of tuple
        MISSION_ITEM_REACHED ``(t_s, seq)``.
    statustext : list of tuple
        ``(t_s, severity, text)``.
    heartbeat : list of tuple
        ``(t_s, custom_mode, armed, system_status)``.
    """

    position: list = field(default_factory=list)
    attitude: list = field(default_factory=list)
    reached: list = field(default_factory=list)
    statustext: list = field(default_factory=list)
    heartbeat: list = field(default_factory=list)

    def add(self, msg, t_s: float) -> None:
        """Record one message (ignores types that are not recorded)."""
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            self.position.append((t_s, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))
        elif kind == "ATTITUDE":
            self.attitude.append((t_s, msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed,
                                  msg.yawspeed))
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.append((t_s, msg.seq))
        elif kind == "STATUSTEXT":
            self.statustext.append((t_s, msg.severity, message_text(msg)))
        elif kind == "HEARTBEAT":
            self.heartbeat.append((t_s, msg.custom_mode, bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED),
                                   msg.system_status))

    def arrays(self) -> dict[str, np.ndarray]:
        """Everything as arrays (shape (n, columns) per kind; the texts as a str array)."""
        def arr(rows, cols):
            return np.array(rows, dtype=float).reshape(-1, cols)
        return {"position": arr(self.position, 7), "attitude": arr(self.attitude, 7),
                "reached": arr(self.reached, 2), "heartbeat": arr(self.heartbeat, 4),
                "statustext_t": np.array([r[0] for r in self.statustext], dtype=float),
                "statustext_severity": np.array([r[1] for r in self.statustext], dtype=int),
                "statustext": np.array([r[2] for r in self.statustext], dtype=str)}

    def save(self, path: str | os.PathLike) -> Path:
        """Write :meth:`arrays` as an .npz file (loads with ``np.load`` without pickle)."""
        path = Path(path)
        np.savez(path, **self.arrays())
        return path


# =============================================================================================
# The link
# =============================================================================================
class MavlinkLink(ParamClient, MissionClient, OffboardClient):
    """A ground station on one pymavlink connection to one vehicle.

    Parameters
    ----------
    url : str
        pymavlink connection string: ``udpin:HOST:PORT`` (listen; the default, where PX4 SITL
        sends), ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, a serial device, ... A ``udpin`` port
        of 0 lets the OS choose one (see :attr:`local_port`).
    source_system, source_component : int
        Our ids (255 / MAV_COMP_ID_MISSIONPLANNER, as QGroundControl).
    check : callable, optional
        Called on every pump; raise from it to abort any wait (e.g. when the vehicle's process
        died).

    Raises
    ------
    LinkError
        When the connection cannot be opened (port in use, bad URL).
    """

    def __init__(self, url: str = DEFAULT_URL, source_system: int = 255,
                 source_component: int = M.MAV_COMP_ID_MISSIONPLANNER, check: Callable[[], None] | None = None):
        self.url = url
        self.check = check
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=source_system,
                                                   source_component=source_component, dialect="common")
        except (OSError, ValueError) as err:
            raise LinkError(f"cannot open MAVLink connection {url!r}: {err}") from err
        if getattr(self.conn.mav, "protocol_marker", None) != M.PROTOCOL_MARKER_V2:
            self.conn.close()
            raise LinkError("pymavlink picked MAVLink 1 (MAVLINK20 was unset when it loaded); "
                            "the vehicle speaks MAVLink 2 only")
        self.mav = self.conn.mav
        self.target_system = 0
        self.target_component = 0
        self._last_hb_sent = -math.inf
        # Vehicle state, from its messages.
        self.heartbeat = None
        self.t_s = 0.0                       # latest time_boot_ms seen [s of simulation time]
        self.position_ned = None             # (north, east, down) [m]
        self.landed_state = M.MAV_LANDED_STATE_UNDEFINED
        self.prearm_ok = False
        self.texts: deque = deque(maxlen=200)  # (arrival number, severity, text)
        self._arrivals = 0
        self._recorders: list[Telemetry] = []
        self.listeners: list[Callable] = []
        self._origin: frames.GeodeticOrigin | None = None
        self._param_types: dict[str, int] = {}
        self._streams: list[list] = []   # [period_s, next_due (monotonic), fn]: sent while any wait pumps

    # -- lifetime ----------------------------------------------------------------------------
    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.conn.close()

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def local_port(self) -> int | None:
        """The local UDP port of a udpin/udpout connection (None for other kinds)."""
        port = getattr(self.conn, "port", None)
        try:
            return port.getsockname()[1]
        except (AttributeError, OSError):
            return None

    # -- receiving ---------------------------------------------------------------------------
    def _beat(self) -> None:
        now = time.monotonic()
        if now - self._last_hb_sent >= GCS_HEARTBEAT_PERIOD:
            self._last_hb_sent = now
            # A udpin link cannot send before it heard the vehicle (pymavlink drops it).
            with contextlib.suppress(OSError):
                self.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
        for stream in self._streams:
            if now >= stream[1]:
                stream[1] = max(stream[1] + stream[0], now)
                with contextlib.suppress(OSError):
                    stream[2]()

    def _from_vehicle(self, msg) -> bool:
        if self.target_system == 0:
            return True
        return msg.get_srcSystem() == self.target_system and msg.get_srcComponent() == self.target_component

    def _dispatch(self, msg) -> None:
        kind = msg.get_type()
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None and kind in ("LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT"):
            self.t_s = tb * 1e-3
        if kind == "HEARTBEAT":
            self.heartbeat = msg
        elif kind == "LOCAL_POSITION_NED":
            self.position_ned = (msg.x, msg.y, msg.z)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif kind == "SYS_STATUS":
            self.prearm_ok = bool(msg.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
        elif kind == "STATUSTEXT":
            self._arrivals += 1
            self.texts.append((self._arrivals, msg.severity, message_text(msg)))
        for rec in self._recorders:
            rec.add(msg, self.t_s)
        for fn in self.listeners:
            fn(msg)

    def pump(self, timeout_s: float = 0.0):
        """Receive for up to `timeout_s` [s wall]; returns the first vehicle message or None.

        Every message is dispatched (state, recorders, listeners); our heartbeat goes out when
        due; ``check`` runs first.
        """
        if self.check is not None:
            self.check()
        self._beat()
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            try:
                # timeout None when the time is up: one non-blocking read (pymavlink's timeout 0
                # ends before reading anything, so pump(0) read nothing).
                msg = self.conn.recv_match(blocking=left > 0, timeout=min(left, 0.1) if left > 0 else None)
            except OSError:
                # A udp link to a port nobody listens on reports ECONNREFUSED; that is not data.
                if time.monotonic() >= deadline:
                    return None
                time.sleep(min(0.05, max(left, 0.0)))
                continue
            if msg is not None and msg.get_type() != "BAD_DATA" and self._from_vehicle(msg):
                self._dispatch(msg)
                return msg
            if time.monotonic() >= deadline:
                return None
            if self.check is not None:
                self.check()
            self._beat()

    def wait_for(self, types, condition: Callable | None = None, timeout_s: float = 5.0, what: str = ""):
        """Next vehicle message of `types` (str or list) with ``condition(msg)`` true.

        Raises
        ------
        LinkTimeout
            None within `timeout_s` [s wall] (never returns None).
        """
        types = [types] if isinstance(types, str) else list(types)
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkTimeout(f"no {what or ' / '.join(types)} from the vehicle within {timeout_s:g} s")
            msg = self.pump(left)
            if msg is not None and msg.get_type() in types and (condition is None or condition(msg)):
                return msg

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Pump until ``predicate()`` is true; raises LinkTimeout naming `what` after `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkTimeout(f"timed out after {timeout_s:g} s waiting for {what}")
            self.pump(min(left, 0.1))

    def connect(self, timeout_s: float = 10.0):
        """Wait for a vehicle's HEARTBEAT and target it; returns the HEARTBEAT. A booting vehicle's
        (system_status BOOT: a split vehicle's while its autopilot builds it) is not yet one: what
        is sent to it waits unanswered until it runs.

        Raises
        ------
        LinkTimeout
            No vehicle heartbeat within `timeout_s` [s wall].
        """
        try:
            hb = self.wait_for("HEARTBEAT", lambda m: m.type != M.MAV_TYPE_GCS
                               and m.autopilot != M.MAV_AUTOPILOT_INVALID and m.system_status != M.MAV_STATE_BOOT,
                               timeout_s)
        except LinkTimeout:
            raise LinkTimeout(f"no vehicle HEARTBEAT on {self.url} within {timeout_s:g} s: is the vehicle "
                              f"running and sending to this address?") from None
        self.target_system, self.target_component = hb.get_srcSystem(), hb.get_srcComponent()
        self.conn.target_system, self.conn.target_component = self.target_system, self.target_component
        self.heartbeat = hb
        return hb

    def _require_target(self) -> None:
        if self.target_system == 0:
            raise LinkError("not connected: call connect() first")

    # -- state -------------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        """From the latest HEARTBEAT."""
        return bool(self.heartbeat is not None and self.heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        """PX4 name of the mode in the latest HEARTBEAT ("" before one arrived)."""
        return "" if self.heartbeat is None else mode_name(self.heartbeat.custom_mode)

    def add_listener(self, fn: Callable) -> None:
        """``fn(msg)`` for every vehicle message from now on; an exception from `fn` leaves the
        pump that dispatched the message (raise to abort a wait)."""
        self.listeners.append(fn)

    @contextlib.contextmanager
    def recording(self, telemetry: Telemetry | None = None):
        """Record telemetry while the block pumps the link; yields the :class:`Telemetry`."""
        rec = telemetry if telemetry is not None else Telemetry()
        self._recorders.append(rec)
        try:
            yield rec
        finally:
            self._recorders.remove(rec)

    def record(self, seconds: float) -> Telemetry:
        """Telemetry of the next `seconds` [s wall]."""
        with self.recording() as rec:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                self.pump(end - time.monotonic())
        return rec

    def _texts_after(self, mark: int) -> list[str]:
        return [t for n, _sev, t in self.texts if n > mark]

    # -- commands ----------------------------------------------------------------------------
    def _ack(self, command: int, send: Callable[[int], None], timeout_s: float, retries: int, check: bool):
        """Send (again, with the confirmation count) until a COMMAND_ACK for `command` comes."""
        self._require_target()
        mark = self._arrivals
        ack = None
        for attempt in range(retries + 1):
            send(attempt)
            try:
                ack = self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s)
                while ack.result == M.MAV_RESULT_IN_PROGRESS:
                    ack = self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s)
                break
            except LinkTimeout:
                continue
        if ack is None:
            raise LinkTimeout(f"no COMMAND_ACK for {command_name(command)} after {retries + 1} attempts "
                              f"of {timeout_s:g} s")
        if check and ack.result != M.MAV_RESULT_ACCEPTED:
            # The vehicle sends its reason as STATUSTEXT right behind the ACK.
            with contextlib.suppress(LinkTimeout):
                self.wait_for("STATUSTEXT", timeout_s=0.3)
            texts = self._texts_after(mark)
            raise CommandRefused(command, ack.result, "; ".join(texts))
        return ack

    def command_long(self, command: int, *params: float, timeout_s: float = 1.5, retries: int = 2,
                     check: bool = True):
        """COMMAND_LONG with up to 7 params; returns the COMMAND_ACK.

        Raises
        ------
        CommandRefused
            The result is not ACCEPTED (with `check`).
        LinkTimeout
            No ACK after `retries` + 1 attempts.
        """
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        return self._ack(command, lambda n: self.mav.command_long_send(
            self.target_system, self.target_component, command, n, *p), timeout_s, retries, check)

    def command_int(self, command: int, frame: int, p1: float = 0.0, p2: float = 0.0, p3: float = 0.0,
                    p4: float = 0.0, x: int = 0, y: int = 0, z: float = 0.0, timeout_s: float = 1.5,
                    retries: int = 2, check: bool = True):
        """COMMAND_INT (x, y as integers: deg x 1e7 in global frames); returns the COMMAND_ACK."""
        return self._ack(command, lambda n: self.mav.command_int_send(
            self.target_system, self.target_component, frame, command, 0, 0, p1, p2, p3, p4, x, y, z),
            timeout_s, retries, check)

    def request_message(self, msg_id: int, timeout_s: float = 2.0):
        """MAV_CMD_REQUEST_MESSAGE and the message it brings."""
        name = M.mavlink_map[msg_id].msgname
        self.command_long(M.MAV_CMD_REQUEST_MESSAGE, msg_id)
        return self.wait_for(name, timeout_s=timeout_s)

    # -- flying ------------------------------------------------------------------------------
    def arm(self, force: bool = False):
        """Arm (``force``: skip the pre-arm checks, PX4's magic 21196); returns the ACK."""
        return self.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)

    def disarm(self, force: bool = False):
        """Disarm (refused in the air unless `force`)."""
        return self.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def set_mode(self, name: str | Mode):
        """Switch to a PX4 mode by name (see :func:`parse_mode`) with MAV_CMD_DO_SET_MODE."""
        mode = parse_mode(name) if isinstance(name, str) else name
        main, sub = mode.value
        return self.command_long(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def takeoff(self, altitude_m: float):
        """MAV_CMD_NAV_TAKEOFF to `altitude_m` [m above home], straight up."""
        return self.command_int(M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0, 0, 0, math.nan,
                                INT32_UNSET, INT32_UNSET, float(altitude_m))

    def land(self):
        """MAV_CMD_NAV_LAND where the vehicle is."""
        return self.command_long(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def rtl(self):
        """MAV_CMD_NAV_RETURN_TO_LAUNCH."""
        return self.command_long(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def local_origin(self, timeout_s: float = 2.0) -> frames.GeodeticOrigin:
        """The geodetic point of the local NED origin, from HOME_POSITION (home's geodetic
        position and its local NED position); cached, the origin does not move."""
        if self._origin is None:
            hp = self.request_message(M.MAVLINK_MSG_ID_HOME_POSITION, timeout_s)
            home = frames.GeodeticOrigin(hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3)
            self._origin = frames.GeodeticOrigin(*ned_to_global(-hp.x, -hp.y, -hp.z, home))
        return self._origin

    # -- faults ------------------------------------------------------------------------------
    def inject_failure(self, unit: int, failure_type: int, instance: int = 0, param4: float = 0.0):
        """MAV_CMD_INJECT_FAILURE (FAILURE_UNIT, FAILURE_TYPE, instance 0 = all)."""
        return self.command_long(M.MAV_CMD_INJECT_FAILURE, unit, failure_type, instance, param4)

    def motor_fault(self, instance: int, fraction: float):
        """Motor `instance` (1-4, 0 all) at `fraction` of its thrust efficiency: 0 OFF, 1 OK
        (clears), in between SLOW with the fraction in param4 (quadpilot's reading)."""
        if not (math.isfinite(fraction) and 0.0 <= fraction <= 1.0):
            raise ValueError(f"motor fault: fraction must be in [0, 1], got {fraction}")
        if fraction == 0.0:
            ftype = M.FAILURE_TYPE_OFF
        elif fraction == 1.0:
            ftype = M.FAILURE_TYPE_OK
        else:
            ftype = M.FAILURE_TYPE_SLOW
        return self.inject_failure(M.FAILURE_UNIT_SYSTEM_MOTOR, ftype, instance, fraction)

    def additive_fault(self, thrust_n: float, tau_phi_nm: float = 0.0, tau_theta_nm: float = 0.0,
                       tau_psi_nm: float = 0.0, t_on_s: float = math.nan):
        """quadpilot's additive actuator fault (command 31010, the paper's model, eq. (1)).

        Parameters
        ----------
        thrust_n : float
            Thrust deviation [N].
        tau_phi_nm, tau_theta_nm, tau_psi_nm : float
            Roll, pitch, yaw torque deviations [N m], in the core's body axes (the torques of
            eq. (1); not FRD).
        t_on_s : float
            Switch-on time [s of simulation time]; NaN: now. All zero clears the fault.
        """
        return self.command_long(QP_CMD_ADDITIVE_FAULT, thrust_n, tau_phi_nm, tau_theta_nm, tau_psi_nm, t_on_s)

    # -- waits -------------------------------------------------------------------------------
    def wait_prearm(self, timeout_s: float = 10.0) -> None:
        """Until SYS_STATUS says the pre-arm checks pass."""
        self.wait_until(lambda: self.prearm_ok, timeout_s, "the pre-arm checks to pass (SYS_STATUS)")

    def wait_disarmed(self, timeout_s: float) -> None:
        """Until a HEARTBEAT says disarmed and EXTENDED_SYS_STATE says on the ground."""
        self.wait_until(lambda: not self.armed and self.landed_state == M.MAV_LANDED_STATE_ON_GROUND,
                        timeout_s, "landed and disarmed")
