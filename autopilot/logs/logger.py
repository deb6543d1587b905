"""The vehicle's flight logger, as PX4's ``logger`` module: one .ulg and one .tlog per arming
(pure: no clock, no files of its own).

A log starts when the vehicle arms and ends when it disarms (PX4's SDLOG_MODE 0). The shell
tells :class:`FlightLogger` the vehicle's state at every step boundary (:meth:`update`, every
10 ms of simulation time), the 1 kHz rows (:meth:`step`, after the command has gone out) and
the MAVLink frames its endpoint received and sent (:meth:`received`, :meth:`sent`); it gives
the logger a function that opens the two files of a new log (``open_pair(t_s)``, where the
shell reads the wall clock to name them) and the Unix time of boot. Everything else here runs
on simulation time.

What a log holds
----------------
.ulg (:class:`autopilot.logs.ulog.FlightRecorder`): all parameters at the start, ``parameter_changed``
for every accepted change (PARAM_SET or a command; the registry's listener), vehicle_status on
mode / arming / failsafe changes, vehicle_land_detected changes, every STATUSTEXT the vehicle
sends (as logged strings), the true fault whenever one is requested, the inner loop's estimate
at each boundary (the outer rate, 100 Hz) and the 1 kHz rows (PX4 topics at PX4's logger
intervals, quadpilot_* at 50 Hz in float32, unless QP_LOG_FULL is 1: all at 1 kHz, ours in double).

.tlog (:class:`autopilot.logs.tlog.TlogWriter`): every frame received and sent, its link index as
the tlog link number (0..3; higher indices share 3), stamped with simulation time plus the
Unix time of boot (dated records, as MAVExplorer expects). A log's .tlog opens with the
traffic since the previous log closed (or since boot), at most `backlog_bytes` of it, so a
mission uploaded before arming is in the log of the flight that flies it.

The .ulg is flushed every `ULOG_BLOCK_S` (80 ms) of simulation time (the recorder's blocks),
the .tlog every 100 ms (its flush interval): a SIGKILL loses at most the last 100 ms.
:meth:`close` (disarm, shutdown) writes what is pending and closes the files.

A log that cannot be written never stops the vehicle: the shell's files
(`autopilot.logs.log_store.LogFile`) queue the bytes and never raise; their ``error`` (a full disk, a
file-size limit) and ``restored`` count (a removed log folder, put back) are read at each
boundary and told once as a STATUSTEXT (:attr:`texts`, sent by :meth:`observe`) and in
:attr:`healthy` (SYS_STATUS's logging bit). A log that cannot even be opened is told the same
way, and tried again at the next arming.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import BinaryIO

import numpy as np

from autopilot import parameters as P
from autopilot.logs.tlog import TlogWriter, tlog_record
from autopilot.logs.ulog import FlightRecorder
from autopilot.mavlink.dialect import mavlink2 as M
from quadwire.airframe import TABLE2, QuadrotorParams

__all__ = ["FlightLogger", "LOG_FULL_PARAM"]

LOG_FULL_PARAM = P.QP_LOG_FULL
"""Parameter: 1 logs PX4's topics at every step, 0 (default) at PX4's logger intervals."""
ULOG_BLOCK_S = 0.08
"""Simulation time a block of the vehicle's .ulg spans [s] (`FlightRecorder`'s ``block_s``).
Not the recorder's 0.1 s, so that a SIGKILL still loses less than 100 ms of the flight before
the vehicle's last telemetry: the block handed over in the last boundary before the kill may
still sit in the file's writer thread (`autopilot.logs.log_store.LogFile`: the loop never
waits for the disk), so the file can end a whole block earlier, and at the last row of the
fastest topic (every 10 ms, `autopilot.logs.ulog.LOG_INTERVAL_MS`) up to 9 ms before that
block's end: 10 ms (one boundary) + 80 ms + 9 ms < 100 ms."""


class FlightLogger:
    """Opens a log pair at arming, closes it at disarm; routes rows, events and frames to it.

    Parameters
    ----------
    open_pair : callable
        ``open_pair(t_s) -> (ulg_file, tlog_file)``: two binary files of a new log, opened by
        the shell (closed by the logger).
    params : ParameterRegistry
        Logged at the start of each log; its changes are logged as they happen.
    boot_unix_us : int
        Unix time at simulation time 0 [us]: added to the tlog's times.
    origin : (lat_deg, lon_deg, alt_m), optional
        The local frame's geodetic origin (vehicle_local_position ref_*).
    info : mapping, optional
        Extra ULog info messages.
    truth_in_rows : bool
        False: the true state comes through :meth:`truth` (the split vehicle).
    backlog_bytes : int
        Most tlog bytes kept from before arming [bytes].
    airframe : QuadrotorParams
        Thrust and drag factors b, d of the rotors (actuator_outputs, eq. (4)).
    """

    def __init__(self, open_pair: Callable[[float], tuple[BinaryIO, BinaryIO]], params, *, boot_unix_us: int,
                 origin=None, info=None, truth_in_rows: bool = True, backlog_bytes: int = 8 << 20,
                 airframe: QuadrotorParams = TABLE2):
        self.open_pair = open_pair
        self.params = params
        self.boot_unix_us = int(boot_unix_us)
        self.origin = origin
        self.info = dict(info or {})
        self.truth_in_rows = truth_in_rows
        self.backlog_bytes = backlog_bytes
        self.airframe = airframe
        self.rotor_limit = math.inf
        """The plant's rotor speed limit [rad/s] (the vehicle's, at each :meth:`observe`): with
        the airframe's b and d, what actuator_outputs' demanded rotor speeds saturate at."""
        self._t_s = 0.0
        self._stamp_us = self.boot_unix_us
        self.recorder: FlightRecorder | None = None
        """The open log's ULog recorder (None between logs): the shells test it per step."""
        self.tlog: TlogWriter | None = None
        self.logs_opened = 0
        self._files: tuple = ()
        self._backlog: deque[bytes] = deque()
        self._backlog_size = 0
        self._last_text = None
        self._last_out = None
        """The last message sent (the object): a message sent on every link is one record."""
        self._additive = (0.0, 0.0, 0.0, 0.0)
        self._efficiency = (1.0, 1.0, 1.0, 1.0)
        self.healthy = True
        """The log is being written (SYS_STATUS MAV_SYS_STATUS_LOGGING healthy)."""
        self.texts: list[tuple[int, str]] = []
        """(MAV_SEVERITY, text) to tell the GCS: a log that failed, resumed or was restored."""
        self._open_failed = False
        self._restored = 0
        self._no_setpoints = np.full(9, np.nan)
        self.setpoints = self._no_setpoints
        """The controller's set-point array (SETPOINT_FIELDS) for the rows, NaN without a controller
        (refreshed by :meth:`observe`)."""
        params.on_change(self.parameter_changed)

    @property
    def t_s(self) -> float:
        """Simulation time of the last boundary [s]: the time of frames, texts and parameter
        changes (the shells set it at each boundary, before its MAVLink is read)."""
        return self._t_s

    @t_s.setter
    def t_s(self, t_s: float) -> None:
        self._t_s = t_s
        self._stamp_us = self.boot_unix_us + int(round(t_s * 1e6))

    @property
    def active(self) -> bool:
        """A log is open."""
        return self.recorder is not None

    # -- state, at every boundary ------------------------------------------------------------
    def update(self, t_s: float, armed: bool, mode: str, failsafe: bool = False, landed: bool = True,
               maybe_landed: bool = False, ground_contact: bool = False) -> None:
        """The vehicle's state at a step boundary: opens a log on arming, closes it on disarm,
        logs status and land-detector changes."""
        self.t_s = t_s
        if armed and self.recorder is None and not self._open_failed:
            self._open(t_s)
        self._open_failed &= armed  # tried again at the next arming
        rec = self.recorder
        if rec is None:
            return
        self._check_files()
        rec.status(t_s, armed, mode, failsafe)
        rec.land(t_s, landed, maybe_landed, ground_contact)
        if not armed:
            self.close()

    def observe(self, t_s: float, vehicle) -> None:
        """:meth:`update` from an `autopilot.vehicle.vehicle.Vehicle` at a step boundary, and the inner
        loop's estimate (the outer rate)."""
        on_ground = vehicle.landed_state == M.MAV_LANDED_STATE_ON_GROUND
        failsafe = vehicle.gcs_lost or vehicle.offboard_lost or vehicle.sensor_lost
        det = vehicle.land_detector
        self.update(t_s, vehicle.armed, vehicle.mode.name, failsafe, on_ground,
                    on_ground or det.maybe_landed.state, on_ground or det.ground_contact.state)
        for severity, text in self.texts:
            vehicle.status.text(severity, text)
        self.texts.clear()
        vehicle.commander.logging_healthy = self.healthy
        self.rotor_limit = vehicle.rotor_limit
        fc = vehicle.controller.fc
        self.setpoints = self._no_setpoints if fc is None else fc.setpoints
        if fc is not None and self.recorder is not None:
            self.recorder.estimate(t_s, fc.inner.estimate)
        readings = vehicle.status.sensors
        if readings.present and self.recorder is not None:
            self.recorder.raw_sensors(t_s, readings.raw)
        nav = getattr(vehicle, "navigation", None)
        if self.recorder is not None:
            solution = nav.solution(t_s) if nav is not None and readings.present else None
            self.recorder.navigation(t_s, vehicle.status.estimate_validity, solution)

    def _open(self, t_s: float) -> None:
        try:
            ulg, tlog_file = self.open_pair(t_s)
        except OSError as e:
            self._open_failed = True
            self._set_health(f"cannot open log ({e.strerror or e})")
            return
        self._files = (ulg, tlog_file)
        self._restored = 0
        p = self.params
        full = LOG_FULL_PARAM in p and p.get_int(LOG_FULL_PARAM) == 1
        self.recorder = FlightRecorder(
            ulg, [(n, p[n], p.spec(n).type) for n in p.names], info=self.info, origin=self.origin,
            start_us=int(round(t_s * 1e6)), block_s=ULOG_BLOCK_S,
            intervals_ms={} if full else None, full_precision=full,
            truth_in_rows=self.truth_in_rows,
            rotors=(self.airframe.b, self.airframe.d, self.rotor_limit))
        self.tlog = TlogWriter(tlog_file)
        tlog_file.write(b"".join(self._backlog))
        self._backlog.clear()
        self._backlog_size = 0
        self.tlog.flush()
        self.logs_opened += 1
        self.recorder.fault(t_s, self._additive, self._efficiency)

    def _check_files(self) -> None:
        """The open files' state (`autopilot.logs.log_store.LogFile`: ``error``, ``restored``), told
        once a change."""
        restored = min((getattr(f, "restored", 0) for f in self._files), default=0)  # once both are back
        if restored > self._restored:
            self._restored = restored
            self.texts.append((M.MAV_SEVERITY_WARNING, "Log folder removed: log restored"))
        self._set_health(next((f.error for f in self._files if getattr(f, "error", None)), None))

    def _set_health(self, error: str | None) -> None:
        if error is not None and self.healthy:
            self.texts.append((M.MAV_SEVERITY_CRITICAL, f"Logging failed: {error}"[:50]))
        elif error is None and not self.healthy:
            self.texts.append((M.MAV_SEVERITY_INFO, "Logging resumed"))
        self.healthy = error is None

    # -- 1 kHz and the inner loop ------------------------------------------------------------
    def step(self, t_s: float, sample: np.ndarray, state: np.ndarray, command: np.ndarray, wrench: np.ndarray,
             setpoints: np.ndarray, omega: np.ndarray | None = None) -> None:
        """One step's row (`FlightRecorder.step`); nothing between logs."""
        if self.recorder is not None:
            self.recorder.step(t_s, sample, state, command, wrench, setpoints, omega)

    def truth(self, rows: np.ndarray) -> None:
        """Ground-truth rows of `quadwire.wire.TRUTH_FIELDS` (the split vehicle's sitl/truth)."""
        if self.recorder is not None:
            self.recorder.truth(rows)

    def estimate(self, t_s: float, z: np.ndarray | None) -> None:
        """The inner loop's estimate z^ (9,) at an outer step (None: no controller)."""
        if self.recorder is not None and z is not None:
            self.recorder.estimate(t_s, z)

    # -- events ------------------------------------------------------------------------------
    def fault(self, t_s: float, req) -> None:
        """A fault request the shell applied to the plant (`autopilot.vehicle.failure_injection.FaultRequest`):
        the whole true fault from then on (the additive fault from its t_on if later)."""
        if req.kind == "additive" and req.additive is not None:
            a = req.additive
            self._additive = (a.d_thrust, a.d_tau_phi, a.d_tau_theta, a.d_tau_psi)
            if math.isfinite(a.t_on) and a.t_on > t_s:
                t_s = a.t_on
        elif req.kind == "efficiency":
            self._efficiency = tuple(float(e) for e in req.efficiency)
        if self.recorder is not None:
            self.recorder.fault(t_s, self._additive, self._efficiency)

    def parameter_changed(self, name: str, value: float) -> None:
        """The registry's listener: a change at the last boundary's time."""
        if self.recorder is not None:
            self.recorder.parameter_changed(self.t_s, name, value)

    # -- MAVLink frames ----------------------------------------------------------------------
    def frame(self, link: int, data: bytes) -> None:
        """One raw frame (either direction) on link index `link`, at the last boundary's time."""
        link = link if link < 3 else 3
        if self.tlog is not None:
            self.tlog.write(data, self._stamp_us, link)
            return
        rec = tlog_record(data, self._stamp_us, link)
        self._backlog.append(rec)
        self._backlog_size += len(rec)
        while self._backlog_size > self.backlog_bytes:
            self._backlog_size -= len(self._backlog.popleft())

    def received(self, link: int, msg, data: bytes) -> None:
        """The endpoint's tap for a frame it accepted."""
        self.frame(link, data)

    def sent(self, link: int, msg, data: bytes) -> None:
        """The endpoint's tap for a frame it sent: a message sent on every link (the same
        object, once per link) is one .tlog record and one ULog text, as a ground station's
        .tlog has it once."""
        if msg is self._last_out:
            return
        self._last_out = msg
        self.frame(link, data)
        if self.recorder is not None and msg.msgname == "STATUSTEXT" and msg is not self._last_text:
            self._text(msg)

    def _text(self, msg) -> None:
        self._last_text = msg
        text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
        self.recorder.statustext(self._t_s, int(msg.severity), text.rstrip("\0"))

    def tap(self, link: int, msg, data: bytes, incoming: bool) -> None:
        """`autopilot.shells.mavlink_endpoint.MavlinkEndpoint.tap`: every frame in and out (the
        open log's path inlined: it runs for every frame)."""
        if not incoming:
            if msg is self._last_out:
                return   # the same message on the next link: logged once (`sent`)
            self._last_out = msg
        tlog = self.tlog
        if tlog is None:
            self.frame(link, data)  # the backlog
            return
        tlog.write(data, self._stamp_us, link if link < 3 else 3)
        if not incoming and msg.msgname == "STATUSTEXT" and msg is not self._last_text:
            self._text(msg)

    # -- end ---------------------------------------------------------------------------------
    def close(self) -> None:
        """End the open log (disarm, shutdown): pending rows and frames handed to the files, which
        are closed. A shell's files (`log_store.LogFile`) finish on their own threads, so this never
        waits for the disk; a host that reads the log next waits for them (`DatedLogFiles.wait`)."""
        rec, tlog = self.recorder, self.tlog
        self.recorder = self.tlog = None
        self._last_text = None
        try:
            if rec is not None:
                rec.close()
            if tlog is not None:
                tlog.close()
        finally:
            for f in self._files:
                f.close()
            self._files = ()
