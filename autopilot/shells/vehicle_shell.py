"""The autopilot's process shell in vehicle mode: the MAVLink vehicle answering the plant.

A MAVLink vehicle (`autopilot.vehicle.vehicle.Vehicle`, the commander) with a `MavlinkEndpoint`
(UDP to 127.0.0.1:14550 for a GCS and 127.0.0.1:14540 for MAVSDK, loopback by default, optionally
a TCP server), as `gcs_tools.standalone` hosts them in one process: each sample is answered with
``Vehicle.step(sample)``; every ``--poll-ms`` of simulation time (10 ms), at the step boundary
before the sample of that time is stepped, incoming MAVLink is applied, the replies and due
telemetry go out, and the vehicle's fault requests go to the plant as FAULT messages
(`sitl/fault`) at the simulation time they name. In lockstep the vehicle therefore answers in
simulation time, paused when the plant pauses. With QP_ATT_SRC 1 each SAMPLE(k) is answered
after the attitude filter was given the raw sensors of SENSORS(k - 1) (`autopilot.shells.imu_feed`),
as the one-process host gives it those of each step.

The step matching, liveness and exit codes are `autopilot.shells.fc_shell.FcShell`'s, which this
shell extends with the step boundaries; the process around it is `autopilot.shells.fc_process`.
"""
from __future__ import annotations

import collections
import gc
import math
import os
import time

import numpy as np

from autopilot.mavlink.dialect import command_ack, mavlink2, statustext
from autopilot.mavlink.params import ParamListStreams
from autopilot.shells.fc_args import PLANT_LOST_LINGER
from autopilot.shells.fc_shell import EXIT_INTERRUPTED, TICK_LOCKSTEP, FcShell
from autopilot.shells.imu_feed import ImuFeed
from autopilot.shells.mavlink_endpoint import MESSAGES_PER_BOUNDARY
from autopilot.shells.process_state import process_stopped
from autopilot.vehicle.failsafes import SHELL_ALERT_S
from quadwire import mac, step_sync, transport, wire
from quadwire.compiled import bound
from quadwire.plant_config import PlantConfig, PlantConfigError
from quadwire.signals import IMU_INTEG_STEPS
from quadwire.transport import Interrupted
from quadwire.wire import Clock, PlantMode, State

MAV_SEVERITY_EMERGENCY, MAV_SEVERITY_CRITICAL = mavlink2.MAV_SEVERITY_EMERGENCY, mavlink2.MAV_SEVERITY_CRITICAL
MAV_SEVERITY_WARNING, MAV_SEVERITY_INFO = mavlink2.MAV_SEVERITY_WARNING, mavlink2.MAV_SEVERITY_INFO

MAVLINK_PER_BOUNDARY = MESSAGES_PER_BOUNDARY
"""Vehicle mode: most MAVLink datagrams (and messages) one step boundary takes in
(`autopilot.shells.mavlink_endpoint.MESSAGES_PER_BOUNDARY`)."""
MAVLINK_WALL_BUDGET_S = 0.002
"""Vehicle mode: wall time after which a boundary handles no further incoming message [s]: a
handler of bounded cost times MAVLINK_PER_BOUNDARY cannot stretch the boundary past it
(the requests whose work grows with a file are sliced by their protocol machines)."""
SLOW_BOUNDARY_S = 0.02
"""Vehicle mode: a step boundary longer than this [s, wall] is counted and reported."""
LAUNCHER_CHECK_S = 0.1
"""Wall time between looks at the launcher's process state [s]."""
LAUNCHER_FROZEN_S = 0.3
"""A launcher stopped this long [wall s] is told to the GCS (as the launcher tells a frozen
autopilot: `gcs_tools.launcher.FROZEN_REPORT_S`)."""


STALL_ALERT_S = SHELL_ALERT_S
"""Vehicle mode: wall seconds the heartbeat stays CRITICAL after the plant cut the thrust (the
failsafe room's `SHELL_ALERT_S`)."""
PAUSED_AFTER_S = 0.5
"""Vehicle mode: no new sample for this long [s, wall clock] and the plant counts as paused
(stopped, waiting, not started): the vehicle keeps its links (heartbeat and SYS_STATUS at 1 Hz
of wall time; parameters and missions answered) and refuses every command TEMPORARILY_REJECTED,
since nothing it commands could act until the plant runs again."""
PAUSED_REFUSED = ("COMMAND_LONG", "COMMAND_INT", "SET_MODE")
"""What a paused vehicle refuses (the rest it answers at the frozen simulation time)."""
SENSORS_CAPACITY = transport.INBOX_CAPACITY + 32
"""Depth of the ring of raw-sensor messages and of the messages held for the boundaries (1 kHz;
taken every boundary, 10 steps): the SAMPLE ring's depth and more, so that an autopilot behind its
plant by as many steps as it still answers in order (up to transport.INBOX_CAPACITY - 1) finds the
SENSORS of the step before its sample. With 32, one more than 32 behind (a real-time split on a
loaded host, a flood) found none: the navigation EKF and the attitude filter froze (1.5-3.9 s
measured) and the vehicle climbed away or flipped."""



class VehicleShell(FcShell):
    """Answers sensor samples with a MAVLink `Vehicle`; MAVLink, telemetry and fault requests
    at step boundaries every `poll_ms` of simulation time.

    The boundary at simulation time t = k Ts comes when sample k arrives, before it is
    stepped: the vehicle has seen the samples up to k - 1, as `gcs_tools.standalone` polls after
    stepping k - 1; what the messages change (mode, targets, faults) acts from step k on. The
    1 kHz path is `FcShell`'s plus one integer comparison and one test of None (with QP_ATT_SRC
    1: `ImuFeed.offer`, the gyro of the step before).

    Parameters
    ----------
    session, keys, sample_timeout, wait_report, out
        As for `FcShell`.
    vehicle : autopilot.vehicle.vehicle.Vehicle
    endpoint : autopilot.shells.mavlink_endpoint.MavlinkEndpoint
    poll_ms : float
        Simulation time between step boundaries [ms] (10: the outer-loop period).
    logger : autopilot.logs.logger.FlightLogger, optional
        Flight logs (`autopilot.logs.log_store.attach_flight_logs`, ``truth_in_rows=False``): told the
        vehicle's state at each boundary and, while a log is open, each step's row after its
        command was sent. This process has no true state nor applied wrench: the plant's
        ``sitl/truth`` rows (subscribed to here when logging) give quadpilot_truth and the
        ``*_groundtruth`` topics; the rows' applied wrench (quadpilot_wrench ``*_applied``) is
        NaN. A plant that publishes no truth leaves those topics empty.
    """

    def __init__(self, session, keys: wire.Keys, vehicle, endpoint, poll_ms: float = 10.0,
                 plant_lost_linger: float = PLANT_LOST_LINGER, logger=None, **kwargs):
        super().__init__(session, keys, vehicle, **kwargs)
        self.vehicle = vehicle
        self.endpoint = endpoint
        self.logger = logger
        self._rows_key = self._rows = None
        # The plant's truth rows: HIL_STATE_QUATERNION (and, when logging, the logs' truth).
        self.inbox.forward(keys.truth, wire.MsgType.TRUTH, transport.TRUTH_CAPACITY)
        self._take_sensors = self.inbox.forward(keys.sensors, wire.MsgType.SENSORS, SENSORS_CAPACITY)
        """The next SENSORS message waiting, or None: taken at every boundary (bounded ring:
        a burst drops the oldest)."""
        self._sensors_held: collections.deque = collections.deque(maxlen=SENSORS_CAPACITY)
        """SENSORS messages taken for a later boundary, oldest first: of step k or later at the
        boundary before k, or drained by a tick between boundaries (`_sensors_in`)."""
        self._sensors_now = False
        """A boundary is routing its SENSORS message (`_take_sensor_messages`)."""
        self.imu_feed = ImuFeed(self._take_sensors, self._sensors_held, vehicle.attitude, self.key.words,
                                SENSORS_CAPACITY, self._sensors_unsigned)
        """QP_ATT_SRC 1: the raw sensors of SENSORS(k - 1) to the attitude filter before SAMPLE(k)."""
        self._gyro_held_said = False
        self.pub_sensor_fault = transport.control_publisher(session, keys.sensor_fault)
        self.steps_per_poll = max(1, int(round(poll_ms * 1e-3 / self.Ts)))
        # Express like the commands, so a fault sent at a boundary reaches the plant before the
        # command of the step it acts from (same session, same link: delivered in order).
        self.pub_fault = transport.control_publisher(session, keys.fault)
        self.faults_sent = 0
        self.invalid_commands = 0
        self._invalid_k = -10**9
        self.plant_lost_linger = plant_lost_linger
        self._alert_since = None
        self._launcher_check_at, self._launcher_stopped_since, self._launcher_told = 0.0, None, False
        self.param_lists = ParamListStreams(vehicle.param_protocol)
        self.boundaries = 0
        self.boundary_wall = 0.0
        """Wall time spent in boundaries [s]."""
        self.boundary_worst = 0.0
        """The longest boundary so far [s, wall]."""
        self._mavlink_pending: collections.deque = collections.deque()
        self.mavlink_deferred = 0
        self.slow_boundaries = 0
        """Boundaries longer than SLOW_BOUNDARY_S."""
        self._slow_said = -math.inf
        """Boundaries that left taken-in messages for the next one (MAVLINK_WALL_BUDGET_S)."""
        self._next_boundary = self.steps_per_poll
        self._paused_since: float | None = None
        self._paused_beat, self._paused_told = -math.inf, False
        self.paused_refused = 0
        """Commands refused while the plant was paused."""

    def _truth(self, buf) -> None:
        """Ground-truth rows of the plant: the latest to the vehicle (HIL_STATE_QUATERNION;
        the two last rows, a step apart, give its acceleration), all to the logger when logging."""
        run, _k0, rows = wire.decode_truth(buf)
        if run != self.run_id or len(rows) == 0:
            return
        for row in rows[-2:]:
            self.vehicle.ground_truth(float(row[wire.TRUTH_T]), row[wire.TRUTH_STATE:wire.TRUTH_WRENCH])
        if self.logger is not None:
            self.logger.truth(rows)

    def run(self) -> int:
        self.inbox.start_ticker(TICK_LOCKSTEP)
        self.publish_status(State.STARTING, "waiting for a plant")
        self._paused_link()  # the first HEARTBEAT now (the warm-up flew while it booted: fc_process)
        recv = self.inbox.recv
        put = self.pub_command.put
        step = self.vehicle.step
        boundary = self._boundary
        spp, Ts = self.steps_per_poll, self.Ts
        sync_of, kind, size = step_sync.message_sync, wire.MsgType.SAMPLE, wire.SAMPLE_SIZE
        key = self.key.words
        sign = bound(mac.sign, np.frombuffer(self._answer, np.uint8), key)
        set_run_k, off_run, off_payload = wire.HEADER_RUN_K.pack_into, wire.OFF_RUN, wire.OFF_PAYLOAD
        REPEAT, STALE = step_sync.REPEAT, step_sync.STALE
        sample = np.zeros(wire.N_SENSOR)
        sample_bytes = memoryview(sample).cast("B")
        answer, answer_command = self._answer, self._answer_command  # the vehicle's command array changes
        isfinite, fsum = math.isfinite, math.fsum
        log_row = None  # the open log's row adder (`_log_rows`), from each boundary
        gyro_feed = self._gyro_feed
        waiting, on_to_newest = self._waiting, self._on_to_newest
        gc.collect()
        gc.freeze()  # the garbage collector stays on: boundaries allocate messages freely
        try:
            while self.exit_code is None:
                run_id, expected = self.run_id, self.expected
                next_boundary = self._next_boundary
                gyro = gyro_feed()  # what a message may have changed (QP_ATT_SRC, the plant's offer)
                newest = self.clock == Clock.REALTIME
                while True:
                    m = waiting.popleft() if waiting else recv()
                    buf = m.payload.to_bytes()
                    sync = sync_of(buf, kind, size, run_id, expected, key)
                    if sync >= 0:
                        k = expected + sync
                        if newest:  # real time: on to the newest sample waiting
                            buf, k = on_to_newest(buf, k, run_id)
                        if k > expected:
                            self.missing += k - expected
                        if k >= next_boundary:
                            self.expected = k
                            log_row = boundary(k * Ts, sample)  # the sample buffer still holds step k - 1
                            next_boundary = (k // spp + 1) * spp
                            gyro = gyro_feed()
                        sample_bytes[:] = memoryview(buf)[off_payload:]
                        if gyro is not None:  # QP_ATT_SRC 1: the gyro of step k - 1 first
                            gyro(k, run_id)
                        command = step(sample)
                        if isfinite(fsum(command.tolist())):
                            answer_command[:] = command
                        else:  # the previous command is held and the vehicle told
                            self._invalid_command(k)
                        set_run_k(answer, off_run, run_id, k)
                        sign()
                        put(answer)
                        expected = k + 1
                        if log_row is not None and log_row(k * Ts):  # after the answer went out
                            self.logger.recorder.write_block()
                        continue
                    if sync == REPEAT:
                        put(answer)
                        self.repeats += 1
                        continue
                    if sync == STALE:
                        self.stale += 1
                        continue
                    if sync == step_sync.FOREIGN:
                        self.foreign += 1
                        continue
                    if sync == step_sync.BAD_TAG:
                        self._bad_tag(m)
                        continue
                    if sync == step_sync.INVALID or sync == step_sync.FUTURE:
                        if self._refused(buf, m, expected):
                            waiting.appendleft(m)  # resynchronised to its step: answered next,
                            break  # after expected and the boundary (at it) are reloaded
                        continue
                    self.expected, self._next_boundary = expected, next_boundary
                    self._other(buf, m)
                    break
        except Interrupted as e:
            self.publish_status(State.STOPPED, f"interrupted ({e}) at step {self.expected}")
            self.say(f"interrupted ({e}) at step {self.expected}")
            self.endpoint.send(None, statustext(MAV_SEVERITY_CRITICAL, f"Autopilot stopped ({e})"[:50]))
            return EXIT_INTERRUPTED
        return self.exit_code

    def _resynced(self, k: int) -> None:
        self._next_boundary = k  # a boundary at once, then on the grid

    def _skip(self, n: int) -> None:
        """Not the vehicle's: its controller's step count stays the answers' (its jumps are
        counted in `missing`; the vehicle's controller is swapped and reset in flight)."""

    def _log_rows(self, sample: np.ndarray):
        """The open log's compiled row adder for this sample, the answer's command and the
        controller's set-points (`FlightRecorder.measured_rows`), or None between logs; rebuilt
        only when the log or the set-point array changed."""
        rec = self.logger.recorder
        if rec is None:
            self._rows_key = None
            return None
        key = (rec, self.logger.setpoints)
        if self._rows_key is None or any(a is not b for a, b in zip(key, self._rows_key)):
            self._rows_key = key
            self._rows = rec.measured_rows(sample, self._answer_command, self.logger.setpoints)
        return self._rows

    def _invalid_command(self, k: int) -> None:
        """The vehicle's command for step k is not finite: the last finite one is held (the
        answer message still carries it), the vehicle lands, the GCS is told (once per episode)."""
        self.invalid_commands += 1
        if self.invalid_commands == 1 or k - self._invalid_k > 1000:  # reported once an episode
            self.say(self.vehicle.report("output_invalid", k * self.Ts, time.monotonic()))
        self._invalid_k = k
        self._raise_alert()

    def _raise_alert(self) -> None:
        """Heartbeat CRITICAL and SYS_STATUS's control bits unhealthy for STALL_ALERT_S (wall)."""
        self.vehicle.commander.shell_alert = True
        self._alert_since = time.perf_counter()

    def _thrust_cut(self, text: str) -> bool:
        said = super()._thrust_cut(text)
        if said:
            self.vehicle.report("thrust_cut", self.expected * self.Ts, time.monotonic())
        self._raise_alert()
        return said

    def _tick(self) -> None:
        super()._tick()
        self._watch_launcher(time.monotonic())
        if self._alert_since is not None and time.perf_counter() - self._alert_since > STALL_ALERT_S:
            self._alert_since = None
            self.vehicle.commander.shell_alert = False
        # Before the handshake the plant has not started: heartbeats at once, not PAUSED_AFTER_S later.
        if self.exit_code is None and (self.run_id == 0 or time.perf_counter() - self._progress_wall >= PAUSED_AFTER_S):
            self._paused_link()
        elif self._paused_since is not None:
            paused_s = time.monotonic() - self._paused_since
            self.say(f"plant running again after {paused_s:.1f} s paused")
            self.vehicle.status.text(MAV_SEVERITY_INFO, f"Simulation running again after {paused_s:.1f} s")
            self._paused_since = None

    def _watch_launcher(self, now: float) -> None:
        """The launcher (this process's parent) stopped by a signal: the vehicle flies on without
        it, but Ctrl-C and the output forwarding are gone, so the GCS is told (issue 24's
        launcher:STOP cell), and again when it runs. Checked every LAUNCHER_CHECK_S [wall s]."""
        if now < self._launcher_check_at:
            return
        self._launcher_check_at = now + LAUNCHER_CHECK_S
        stopped = process_stopped(os.getppid())
        if stopped and self._launcher_stopped_since is None:
            self._launcher_stopped_since = now
        elif stopped and not self._launcher_told and now - self._launcher_stopped_since >= LAUNCHER_FROZEN_S:
            self._launcher_told = True
            self.vehicle.status.text(MAV_SEVERITY_WARNING, "Launcher frozen: stopped by a signal")
        elif not stopped and self._launcher_stopped_since is not None:
            if self._launcher_told:
                self.vehicle.status.text(
                    MAV_SEVERITY_INFO, f"Launcher running again after {now - self._launcher_stopped_since:.1f} s")
            self._launcher_stopped_since, self._launcher_told = None, False

    def _paused_link(self) -> None:
        """The links while the plant is paused: bounded MAVLink work each tick, commands refused."""
        vehicle, ep = self.vehicle, self.endpoint
        now = time.monotonic()
        if self._paused_since is None:
            self._paused_since, self._paused_beat, self._paused_told = now, -math.inf, False
            self.say("plant paused or not started (no sample for 0.5 s): commands are refused until it runs")
            if self.expected > 0:  # a simulation that ran and stopped: the GCS is told at once
                ep.send(None, statustext(MAV_SEVERITY_WARNING, "Simulation on hold: no sensor sample for 0.5 s"))
        self._take_mavlink(self.expected * self.Ts, now, paused=True)  # the simulation time stands still
        if now - self._paused_beat >= 1.0:
            self._paused_beat = now
            ep.send(None, vehicle.commander.heartbeat())
            ep.send(None, vehicle.messages.sys_status())

    def _refuse_paused(self, link, msg) -> None:
        self.paused_refused += 1
        command = mavlink2.MAV_CMD_DO_SET_MODE if msg.get_type() == "SET_MODE" else msg.command
        self.endpoint.send(link, command_ack(command, mavlink2.MAV_RESULT_TEMPORARILY_REJECTED,
                                             msg.get_srcSystem(), msg.get_srcComponent()))
        if not self._paused_told:  # once a pause
            self._paused_told = True
            what = "Arming denied" if command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM else "Command refused"
            self.endpoint.send(link, statustext(MAV_SEVERITY_CRITICAL, f"{what}: simulation paused"))

    def _end_with_claim(self) -> None:
        """As `FcShell`'s, and a GCS told when the simulator stopped before its flight ended
        (SIGTERM, Ctrl-C of the plant): otherwise its heartbeats just stop. With QP_ATT_SRC 1
        the attitude filter's figures are said (steps held without the gyro of the step before)."""
        state, text, _k = self._plant_claim
        attitude = self.vehicle.attitude
        if attitude.imu_before and attitude.active:
            self.say(f"attitude filter: {attitude.gyro_held} steps held without SENSORS(k - 1), "
                     f"{attitude.gyro_restarts} restarts")
        if state == State.STOPPED:
            self.endpoint.send(None, statustext(MAV_SEVERITY_CRITICAL, f"Simulator stopped: {text}"[:50]))
        super()._end_with_claim()

    def _on_plant_lost(self, why: str) -> None:
        """Tell every GCS the simulator is gone: a STATUSTEXT, then PLANT_LOST_LINGER seconds of
        heartbeats with system_status EMERGENCY and SYS_STATUS with the sensors unhealthy
        (the heartbeat stops only after that, so the vehicle does not just vanish)."""
        vehicle, ep = self.vehicle, self.endpoint
        commander = vehicle.commander
        vehicle.report("plant_lost", self.expected * self.Ts, time.monotonic())  # the failsafe room decides
        ep.send(None, statustext(MAV_SEVERITY_EMERGENCY, "Plant lost: simulator gone"))
        end = time.monotonic() + self.plant_lost_linger
        next_beat = 0.0
        try:
            while time.monotonic() < end:
                now = time.monotonic()
                if now >= next_beat:
                    next_beat = now + 1.0
                    ep.send(None, commander.heartbeat())
                    ep.send(None, vehicle.messages.sys_status())
                ep.poll(max_messages=64)  # drained, not acted on: there is no vehicle to command
                time.sleep(0.02)
        except Interrupted:
            pass

    def _boundary(self, t: float, sample: np.ndarray | None = None):
        """MAVLink in, replies and telemetry out, fault requests to the plant, at simulation time t;
        with a logger, its state told and the open log's row adder returned (`_log_rows`, None
        between logs or without a logger).

        Bounded work: at most MAVLINK_PER_BOUNDARY messages are taken in (the rest wait in the
        sockets), parameter lists go out PARAMS_PER_POLL values a boundary (`ParamListStreams`)."""
        vehicle, ep, log = self.vehicle, self.endpoint, self.logger
        now = time.monotonic()
        cpu = time.thread_time()
        if log is not None:
            log.t_s = t  # the time of this boundary's frames
        self._take_sensor_messages(self.expected)
        if self.vehicle.attitude.gyro_held and not self._gyro_held_said:
            self._gyro_held_said = True
            self.say(f"attitude filter: the gyro of the step before was not there at a step before "
                     f"t = {t:.3f} s; the one kept before held (counted, said once)")
        self._take_mavlink(t, now)
        t_in = time.monotonic()
        ep.send_all(vehicle.poll(t, now))
        self._forward_faults(t)
        t_poll = time.monotonic()
        rows = None
        if log is not None:
            log.observe(t, vehicle)  # opens a log on arming, closes it on disarm
            rows = None if sample is None else self._log_rows(sample)
        self.boundaries += 1
        end = time.monotonic()
        took = end - now
        self.boundary_wall += took
        if took > self.boundary_worst:
            self.boundary_worst = took
        if took > SLOW_BOUNDARY_S:
            self._slow_boundary(t, took, (t_in - now, t_poll - t_in, end - t_poll), time.thread_time() - cpu)
        return rows

    def _take_sensor_messages(self, k: int) -> None:
        """The SENSORS messages waiting (at most SENSORS_CAPACITY) at the boundary before step
        k: the newest of a step before k is checked and handed to the vehicle (it keeps only the
        newest), as `gcs_tools.standalone` hands it the sensors of step k - 1; one of step k or
        later (the plant publishes SENSORS(k) right after SAMPLE(k)) waits for the next
        boundary, so the navigation EKF sees the same windows in both hosts.

        Each is checked (`_sensor_step`) before its step orders anything: one not of this run,
        not signed, malformed or of a step past the window is refused and counted (issue 13). It
        used to be held in front of the real ones: one unsigned SENSORS of step 2^63 - 1 left the
        EKF without SENSORS for 0.14-0.25 s (until the held queue's depth pushed it out), one
        every 0.1 s for 90 % of the boundaries (tests/system/test_hardening_sensor_forgery.py).
        Those of step k or later no longer stop the scan: a key holder's within the window
        waits, in order, without holding up the real ones behind it."""
        take, newest, newest_step, held = self._take_sensors, None, -1, self._sensors_held
        later, window_ends = [], []
        for _ in range(SENSORS_CAPACITY):
            buf = held.popleft() if held else take()
            if buf is None:
                break
            step = self._sensor_step(buf, k)
            if step is None:
                continue
            if step >= k:
                later.append(buf)  # checked again when its boundary comes
            else:
                if newest is not None and (newest_step + 1) % IMU_INTEG_STEPS == 0:
                    window_ends.append(newest)
                newest, newest_step = buf, step
        if later:
            held.extendleft(reversed(later))  # in front of what is still held, in order
        if newest is not None:
            self.imu_feed.routed = newest  # SENSORS(k - 1): the attitude filter's at step k
            self._sensors_now = True
            try:
                for buf in window_ends:
                    # boundaries skipped (real time jumped to the newest sample): the EKF predicts
                    # only at the end of an IMU window, so each window ended since goes first, in
                    # order, as the boundaries on the grid would have routed them
                    self._route(buf, self.keys.sensors, True)
                self._route(newest, self.keys.sensors, True)
            finally:
                self._sensors_now = False

    def _sensor_step(self, buf, k: int) -> int | None:
        """The step of SENSORS message `buf` if it is one of this run's, signed under the run
        key, well formed, and of a step before k + SENSORS_CAPACITY (an autopilot behind its
        plant by up to transport.INBOX_CAPACITY - 1 steps holds the messages of those steps);
        else None, refused: counted and said once per reason."""
        try:
            run, step, _raw = wire.decode_sensors(buf)
            if not self.key.check(buf):
                raise wire.WireError("tag", "SENSORS not signed with this run's key")
            if run != self.run_id:
                raise wire.WireError("run", f"SENSORS of run {run:08x}, not this run's")
            if step >= k + SENSORS_CAPACITY:
                raise wire.WireError("step", f"SENSORS of step {step} at the boundary before step {k} "
                                             f"(more than {SENSORS_CAPACITY} ahead)")
        except wire.WireError as e:
            self._note_bad(self.keys.sensors, e)
            return None
        return step

    def _sensors_unsigned(self, _buf) -> None:
        """A SENSORS message not signed under the run key, taken by the gyro feed: never held,
        counted as the boundary counts one (said the first time, then only counted)."""
        if not self._counted_again(self.keys.sensors):
            self._note_bad(self.keys.sensors, wire.WireError("tag", "SENSORS not signed with this run's key"))

    def _sensors_in(self, buf) -> None:
        """A SENSORS message of this run: its values to the vehicle (`Vehicle.take_sensors`) at a
        boundary; one a tick drained between boundaries waits for the next boundary (in order)."""
        if not self._sensors_now:
            self._sensors_held.append(buf)
            return
        run, k, raw = wire.decode_sensors(buf)
        if run == self.run_id:
            self.vehicle.take_sensors(k, raw)

    def _gyro_feed(self):
        """`ImuFeed.offer` while the vehicle's attitude filter takes the raw sensors of the step
        before each sample from this shell (QP_ATT_SRC 1 on a plant with sensors), else None.
        Read again at every boundary and after every other message (what may change it)."""
        attitude = self.vehicle.attitude
        return self.imu_feed.offer if attitude.imu_before and attitude.active else None

    def _slow_boundary(self, t: float, took: float, parts: tuple, cpu: float) -> None:
        """A boundary longer than SLOW_BOUNDARY_S: counted, said at most every 5 s (wall) with
        where its time went (MAVLink in, vehicle poll and replies out, the logger) and the CPU
        time this thread spent in it (`cpu` [s]: far below the wall time, the process waited
        for a CPU, as on a loaded host; close to it, the boundary's own work was slow)."""
        self.slow_boundaries += 1
        now = time.monotonic()
        if now - self._slow_said >= 5.0:
            self._slow_said = now
            self.say(f"slow boundary {took * 1e3:.1f} ms at t = {t:.2f} s (MAVLink in {parts[0] * 1e3:.1f}, "
                     f"poll {parts[1] * 1e3:.1f}, logger {parts[2] * 1e3:.1f} ms; CPU {cpu * 1e3:.1f} ms; "
                     f"{self.slow_boundaries} so far)")

    def _take_mavlink(self, t: float, now: float, paused: bool = False) -> None:
        """At most MAVLINK_PER_BOUNDARY incoming messages handled at simulation time t (wall
        time `now`), and no more once MAVLINK_WALL_BUDGET_S of wall time went by (the messages
        taken in but not handled wait for the next boundary), their replies sent, the parameter
        lists streamed on; `paused`: commands are refused (`_refuse_paused`) instead of handled."""
        vehicle, ep, lists, pending = self.vehicle, self.endpoint, self.param_lists, self._mavlink_pending
        if not pending:
            pending.extend(ep.poll(max_messages=MAVLINK_PER_BOUNDARY, max_datagrams=MAVLINK_PER_BOUNDARY, t_sim=t))
        while pending:
            if time.monotonic() - now > MAVLINK_WALL_BUDGET_S:
                self.mavlink_deferred += 1  # the rest at the next boundary
                break
            link, msg = pending.popleft()
            kind = msg.get_type()
            if kind == "PARAM_REQUEST_LIST" and msg.target_system in (0, vehicle.sysid):
                lists.request(link)
            elif paused and kind in PAUSED_REFUSED:
                if msg.target_system in (0, vehicle.sysid):
                    self._refuse_paused(link, msg)
            else:
                for reply in vehicle.handle(msg, t, now, link):
                    ep.send(link, reply)
                self._forward_faults(t)
        if lists.active:
            ep.send_all(lists.take())

    def _forward_faults(self, t: float) -> None:
        """The vehicle's fault requests as FAULT messages: an additive fault from the
        simulation time it names (its "now" is t), efficiencies from t (the additive fault
        left as it is)."""
        for req in self.vehicle.take_fault_requests():
            if req.kind == "additive":
                a = req.additive
                fault = wire.FaultCommand(a.t_on, a.d_thrust, a.d_tau_phi, a.d_tau_theta, a.d_tau_psi)
                what = (f"additive dF_t = {a.d_thrust:g} N, dtau = ({a.d_tau_phi:g}, {a.d_tau_theta:g}, "
                        f"{a.d_tau_psi:g}) N m from t = {a.t_on:.3f} s")
            elif req.kind == "efficiency":
                fault = wire.FaultCommand(t_on=t, efficiency=tuple(req.efficiency), additive=False)
                what = f"rotor efficiency {tuple(req.efficiency)} from t = {t:.3f} s"
            elif req.kind == "sensor":
                unit, failure = req.sensor
                self.pub_sensor_fault.put(self.key.sign(wire.encode_sensor_fault(
                    wire.SensorFaultCommand(unit, failure), self.run_id, transport.fault_nonce())))
                self.faults_sent += 1
                self.say(f"sensor failure to the plant: {unit.name} {failure.name} at t = {t:.3f} s")
                continue
            elif req.kind == "gnss_satellites":   # SIM_GPS_USED: on the sensor-fault path (signed, once per nonce)
                self.pub_sensor_fault.put(self.key.sign(wire.encode_sensor_fault(
                    wire.SensorFaultCommand.gnss_satellites(req.satellites), self.run_id, transport.fault_nonce())))
                self.faults_sent += 1
                self.say(f"GNSS satellites used to the plant: {req.satellites} at t = {t:.3f} s")
                continue
            else:
                continue
            self.pub_fault.put(self.key.sign(wire.encode_fault(fault, self.run_id, transport.fault_nonce())))
            self.faults_sent += 1
            if self.logger is not None:
                self.logger.fault(t, req)
            self.say(f"fault to the plant: {what}")

    def _plant_offer(self, st: wire.Status) -> None:
        scenario = st.mode == PlantMode.SCENARIO
        if scenario:
            what = st.text.partition(": ")[2] or "a scenario"
            self.say(f"warning: the plant flies {what}, not the vehicle's plant (start it in vehicle mode)")
        # Motor (efficiency) faults act only through rotor limits.
        motor = st.rotor_limits and not scenario
        caps = {"additive", "motor_efficiency"} if motor else {"additive"}
        self.vehicle.capabilities = frozenset(caps | ({"sensors"} if st.sensors else set()))
        # QP_ATT_SRC 1's filter: the gyro of the step before each sample, from the plant's SENSORS.
        self.vehicle.attitude.expect_imu_before(bool(st.sensors))
        # The estimators predict with the torques the rotors realise (ControllerAssembly.rotor_limit).
        self.vehicle.rotor_limit = st.omega_max if st.rotor_limits else math.inf
        # The world it flies in (wind, turbulence, drag, noise): checked, said, kept, and shown in SIM_*.
        try:
            world = PlantConfig.from_json(st.world) if st.world else None
        except PlantConfigError as e:
            self.say(f"warning: the plant's configuration refused ({e}); SIM_* parameters left as they are")
            world = None
        if world is not None:
            self.vehicle.mirror_world(world)
            self.say(f"plant world: {world.describe()}")
            if self.logger is not None:  # every .ulg from now on says the world it was flown in
                self.logger.info["sim_world"] = world.to_json()

    def _status_text(self) -> str:
        st = self.endpoint.stats
        per = self.boundary_wall / self.boundaries * 1e6 if self.boundaries else 0.0
        return (super()._status_text() + f"; boundaries {self.boundaries} ({per:.0f} us each, worst "
                f"{self.boundary_worst * 1e3:.2f} ms, {self.slow_boundaries} over {SLOW_BOUNDARY_S * 1e3:g} ms), "
                f"mavlink in {st.received} out {st.sent} bad {st.bad_packets}, faults {self.faults_sent}")
