"""The MAVLink dialect, PX4 mode numbering and small message builders shared by the core.

PX4 custom modes (px4_custom_mode.h): ``custom_mode = main_mode << 16 | sub_mode << 24``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["mavlink2", "Mode", "mode_from_custom", "statustext", "command_ack", "LinkTimer",
           "QP_CMD_ADDITIVE_FAULT", "QP_CMD_LEMNISCATE"]

# PX4 main modes and AUTO sub-modes.
PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
PX4_SUB_READY, PX4_SUB_TAKEOFF, PX4_SUB_LOITER, PX4_SUB_MISSION = 1, 2, 3, 4
PX4_SUB_RTL, PX4_SUB_LAND = 5, 6

QP_CMD_ADDITIVE_FAULT = mavlink2.MAV_CMD_USER_1
"""31010, quadpilot's additive actuator fault (the paper's fault model, eq. (1)):

param1 thrust deviation [N], param2..4 roll, pitch, yaw torque deviations [N m] (core body
axes, the torques of eq. (1)), param5 switch-on simulation time [s] (NaN or negative: now).
All zero clears the fault. Answered DENIED for non-finite or out-of-range values, UNSUPPORTED
when the plant cannot apply additive faults."""

QP_CMD_LEMNISCATE = mavlink2.MAV_CMD_USER_2
"""31011, quadpilot's lemniscate mission item (eq. (19)), flown from where the previous item
ended (the curve starts there, centre ``n_a`` to the West): param1 half-width n_a [m],
param2 number of turns, param3 angular rate w [rad/s] (0: the paper's 1 rad/s), param4 ramp
time T_r [s] (0: the paper's form, a step in the velocity reference). Position fields unused
(frame MAV_FRAME_MISSION)."""


class Mode(Enum):
    """Flight modes with their PX4 (main, sub) numbers."""

    MANUAL = (PX4_MAIN_MANUAL, 0)
    ALTCTL = (PX4_MAIN_ALTCTL, 0)
    POSCTL = (PX4_MAIN_POSCTL, 0)
    TAKEOFF = (PX4_MAIN_AUTO, PX4_SUB_TAKEOFF)
    LOITER = (PX4_MAIN_AUTO, PX4_SUB_LOITER)
    MISSION = (PX4_MAIN_AUTO, PX4_SUB_MISSION)
    RTL = (PX4_MAIN_AUTO, PX4_SUB_RTL)
    LAND = (PX4_MAIN_AUTO, PX4_SUB_LAND)
    OFFBOARD = (PX4_MAIN_OFFBOARD, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @property
    def base_mode_flags(self) -> int:
        """base_mode bits describing the mode (without SAFETY_ARMED)."""
        f = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self in (Mode.MANUAL, Mode.ALTCTL, Mode.POSCTL):
            return f | mavlink2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        return f | mavlink2.MAV_MODE_FLAG_AUTO_ENABLED | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED


def mode_from_custom(main: int, sub: int) -> Mode | None:
    """The Mode of PX4 (main, sub) numbers; None if unknown. AUTO needs a sub-mode; other main
    modes ignore it (QGC sends 0)."""
    for mode in Mode:
        m, s = mode.value
        if m == main and (s == sub or main != PX4_MAIN_AUTO):
            return mode
    return None


def statustext(severity: int, text: str) -> mavlink2.MAVLink_statustext_message:
    """STATUSTEXT of at most 50 characters (longer text is cut, not split)."""
    return mavlink2.MAVLink_statustext_message(severity, text[:50].encode("ascii", "replace"), 0, 0)


def command_ack(command: int, result: int, target_system: int = 0, target_component: int = 0,
                progress: int = 0, result_param2: int = 0) -> mavlink2.MAVLink_command_ack_message:
    return mavlink2.MAVLink_command_ack_message(command, result, progress, result_param2,
                                                target_system, target_component)


@dataclass
class LinkTimer:
    """Age of the last event on a link to the outside, on both clocks.

    The link counts as lost only when its timeout has passed in simulation time AND in
    wall-clock time, so neither a simulation running faster than real time nor a paused one
    trips it falsely.
    """

    t_sim: float = -math.inf
    t_wall: float = -math.inf

    @property
    def seen(self) -> bool:
        return self.t_sim > -math.inf

    def mark(self, t_sim: float, t_wall: float) -> None:
        self.t_sim, self.t_wall = t_sim, t_wall

    def expired(self, t_sim: float, t_wall: float, timeout: float) -> bool:
        """True when `timeout` [s] has passed since the last mark on both clocks."""
        return (t_sim - self.t_sim) > timeout and (t_wall - self.t_wall) > timeout
