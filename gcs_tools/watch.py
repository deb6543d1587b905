"""``gcs watch``: a live terminal view of a vehicle built from its MAVLink messages (pure: it is
fed messages, it renders lines)."""
from __future__ import annotations

import math
from collections import deque

from autopilot.mavlink.dialect import mavlink2 as M
from gcs_tools.link_common import enum_name, message_text, mode_name
from gcs_tools.link_offboard import _IGNORE_POS


# =============================================================================================
# A live view
# =============================================================================================
class WatchView:
    """``gcs watch``: the vehicle's state from its messages, as a few lines of text.

    Feed it every message (:meth:`add`, a link listener); :meth:`render` is one frame: mode and
    arming, position and velocity (local NED), attitude, the tracking error against
    POSITION_TARGET_LOCAL_NED, the health flags of SYS_STATUS (motors, pre-arm) and the latest
    STATUSTEXT lines (failsafes and faults arrive as those).
    """

    def __init__(self, n_texts: int = 5):
        self.hb = None
        self.pos = None
        self.att = None
        self.target = None
        self.sys_status = None
        self.landed_state = None
        self.t_s = 0.0
        self.texts: deque = deque(maxlen=n_texts)

    def add(self, msg) -> None:
        kind = msg.get_type()
        if getattr(msg, "time_boot_ms", None) is not None and kind in ("LOCAL_POSITION_NED", "ATTITUDE"):
            self.t_s = msg.time_boot_ms * 1e-3
        if kind == "HEARTBEAT":
            self.hb = msg
        elif kind == "LOCAL_POSITION_NED":
            self.pos = msg
        elif kind == "ATTITUDE":
            self.att = msg
        elif kind == "POSITION_TARGET_LOCAL_NED":
            self.target = msg
        elif kind == "SYS_STATUS":
            self.sys_status = msg
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif kind == "STATUSTEXT":
            sev = enum_name("MAV_SEVERITY", msg.severity).removeprefix("MAV_SEVERITY_")
            self.texts.append(f"{self.t_s:8.2f} s  {sev:<9} {message_text(msg)}")

    @property
    def tracking_error(self) -> float | None:
        """|position - position target| [m], when both arrived and the target has a position."""
        if self.pos is None or self.target is None or (self.target.type_mask & _IGNORE_POS) == _IGNORE_POS:
            return None
        return math.dist((self.pos.x, self.pos.y, self.pos.z), (self.target.x, self.target.y, self.target.z))

    def render(self) -> list[str]:
        """One frame, line by line."""
        if self.hb is None:
            return ["waiting for the vehicle's HEARTBEAT ..."]
        armed = bool(self.hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        state = enum_name("MAV_STATE", self.hb.system_status).removeprefix("MAV_STATE_")
        landed = "" if self.landed_state is None else \
            enum_name("MAV_LANDED_STATE", self.landed_state).removeprefix("MAV_LANDED_STATE_")
        lines = [f"t {self.t_s:8.2f} s   mode {mode_name(self.hb.custom_mode):<13} "
                 f"{'ARMED' if armed else 'disarmed'}   {state}   {landed}"]
        if self.pos is not None:
            p = self.pos
            lines.append(f"position NED  N {p.x:8.2f}  E {p.y:8.2f}  D {p.z:8.2f} m    "
                         f"velocity {p.vx:6.2f} {p.vy:6.2f} {p.vz:6.2f} m/s")
        if self.att is not None:
            a = self.att
            lines.append(f"attitude      roll {math.degrees(a.roll):7.2f}  pitch {math.degrees(a.pitch):7.2f}  "
                         f"yaw {math.degrees(a.yaw):7.2f} deg   rates {a.rollspeed:6.2f} {a.pitchspeed:6.2f} "
                         f"{a.yawspeed:6.2f} rad/s")
        err = self.tracking_error
        if err is not None:
            t = self.target
            lines.append(f"target NED    N {t.x:8.2f}  E {t.y:8.2f}  D {t.z:8.2f} m    tracking error {err:6.2f} m")
        if self.sys_status is not None:
            health = self.sys_status.onboard_control_sensors_health
            motors = "OK" if health & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS else "FAILED"
            prearm = "ok" if health & M.MAV_SYS_STATUS_PREARM_CHECK else "failing"
            lines.append(f"health        motors {motors}   pre-arm checks {prearm}")
        lines.append("messages:")
        lines.extend("  " + t for t in self.texts)
        return lines
