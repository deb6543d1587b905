"""Position targets from the ground-station client: go-to (MAV_CMD_DO_REPOSITION) and OFFBOARD
streams of SET_POSITION_TARGET_LOCAL_NED (local NED [m, m/s]), sent while the link pumps.

A mixin of :class:`gcs_tools.link.MavlinkLink`: it uses the link's ``mav``, target ids, ``t_s``,
``pump``, ``_beat``, ``_streams``, ``set_mode``, ``arm``, ``command_int`` and
``local_origin``."""
from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence

from autopilot.mavlink.dialect import Mode
from autopilot.mavlink.dialect import mavlink2 as M
from gcs_tools.link_common import mode_display_name, ned_to_global, parse_mode

POSITION_ONLY_MASK = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
                      | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                      | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                      | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
"""SET_POSITION_TARGET_LOCAL_NED type_mask using only x, y, z."""
_IGNORE_POS = (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
               | M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_IGNORE_VEL = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
               | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_IGNORE_ACC = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
               | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)



class OffboardClient:
    """Go-to and OFFBOARD targets."""

    def goto_ned(self, north_m: float, east_m: float, down_m: float, speed_m_s: float = -1.0):
        """Fly to a local NED position [m] with MAV_CMD_DO_REPOSITION (COMMAND_INT, AMSL frame);
        `speed_m_s` -1 keeps the vehicle's cruise speed."""
        if not all(math.isfinite(v) for v in (north_m, east_m, down_m)):
            raise ValueError(f"goto: position must be finite, got {(north_m, east_m, down_m)}")
        lat, lon, alt = ned_to_global(north_m, east_m, down_m, self.local_origin())
        return self.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_INT, speed_m_s,
                                M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan,
                                int(round(lat * 1e7)), int(round(lon * 1e7)), alt)

    def send_position_target_ned(self, north_m: float, east_m: float, down_m: float) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED (position only). OFFBOARD needs a stream of
        these (faster than ``COM_OF_LOSS_T``): see :meth:`stream_position_target_ned`."""
        self._require_target()
        self.mav.set_position_target_local_ned_send(
            int(self.t_s * 1000) & 0xFFFFFFFF, self.target_system, self.target_component, M.MAV_FRAME_LOCAL_NED,
            POSITION_ONLY_MASK, north_m, east_m, down_m, 0, 0, 0, 0, 0, 0, 0, 0)

    def stream_position_target_ned(self, north_m: float, east_m: float, down_m: float, seconds: float,
                                   rate_hz: float = 10.0) -> None:
        """Send the position target at `rate_hz` [Hz wall] for `seconds` [s wall], pumping."""
        end = time.monotonic() + seconds
        while True:
            self.send_position_target_ned(north_m, east_m, down_m)
            left = end - time.monotonic()
            if left <= 0:
                return
            stop = time.monotonic() + min(1.0 / rate_hz, left)
            while time.monotonic() < stop:
                self.pump(stop - time.monotonic())

    def send_target_ned(self, position: Sequence[float] | None, velocity: Sequence[float] | None = None) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED with the type_mask of what is given: position
        [m] and/or velocity [m/s] (local NED); acceleration, yaw and yaw rate ignored."""
        self._require_target()
        if position is None and velocity is None:
            raise ValueError("offboard target: a position or a velocity is needed")
        mask = _IGNORE_ACC | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        if position is None:
            mask |= _IGNORE_POS
        if velocity is None:
            mask |= _IGNORE_VEL
        p = tuple(position) if position is not None else (0.0, 0.0, 0.0)
        v = tuple(velocity) if velocity is not None else (0.0, 0.0, 0.0)
        self.mav.set_position_target_local_ned_send(
            int(self.t_s * 1000) & 0xFFFFFFFF, self.target_system, self.target_component, M.MAV_FRAME_LOCAL_NED,
            mask, *p, *v, 0, 0, 0, 0, 0)

    @contextlib.contextmanager
    def streaming(self, send: Callable[[], None], rate_hz: float = 20.0):
        """Call ``send()`` at `rate_hz` [Hz wall] while the block pumps the link (every wait,
        command and ACK in it keeps the stream going), starting now."""
        stream = [1.0 / rate_hz, time.monotonic(), send]
        self._streams.append(stream)
        try:
            self._beat()
            yield stream
        finally:
            self._streams.remove(stream)

    def offboard(self, target: Callable[[float], tuple], duration_s: float, rate_hz: float = 20.0,
                 prestream_s: float = 1.0, arm: bool = False, then: str | Mode | None = "AUTO.LOITER",
                 on_tick: Callable[[float], None] | None = None) -> None:
        """Fly `target` in OFFBOARD: stream first, then switch (PX4 refuses OFFBOARD without a
        stream), optionally arm, keep streaming for `duration_s` of simulation time, switch to
        `then` (None: stay in OFFBOARD and stop streaming; the vehicle's COM_OBL_ACT follows).

        Parameters
        ----------
        target : callable
            ``target(t) -> (position or None, velocity or None)``, local NED [m, m/s], `t` [s]
            of simulation time since the switch (0 while pre-streaming).
        """
        t0 = [None]

        def elapsed():
            return 0.0 if t0[0] is None else max(self.t_s - t0[0], 0.0)

        with self.streaming(lambda: self.send_target_ned(*target(elapsed())), rate_hz):
            wall_end = time.monotonic() + prestream_s
            while time.monotonic() < wall_end:
                self.pump(wall_end - time.monotonic())
            self.set_mode(Mode.OFFBOARD)
            t0[0] = self.t_s
            if arm and not self.armed:
                self.arm()
            while elapsed() < duration_s:
                self.pump(0.05)
                if on_tick is not None:
                    on_tick(elapsed())
            if then is not None:
                mode = parse_mode(then) if isinstance(then, str) else then
                self.set_mode(mode)
                self.wait_until(lambda: self.mode == mode_display_name(mode), 3.0, f"{mode_display_name(mode)} "
                                "in the HEARTBEAT")
