"""The autopilot process: the flight controller of `autopilot.control.flight_controller` behind Zenoh.

It answers every sensor sample (`sitl/sample`) with the command of the same step
(`fc/command`). Two modes:

vehicle (the default)
    a MAVLink vehicle (`autopilot.vehicle.vehicle.Vehicle`, the commander) with a `MavlinkEndpoint`
    (UDP to 127.0.0.1:14550 for a GCS and 127.0.0.1:14540 for MAVSDK, loopback by default,
    optionally a TCP server), as `gcs_tools.standalone` hosts them in one process: each sample is
    answered with ``Vehicle.step(sample)``; every ``--poll-ms`` of simulation time (10 ms),
    at the step boundary before the sample of that time is stepped, incoming MAVLink is
    applied, the replies and due telemetry go out, and the vehicle's fault requests go to
    the plant as FAULT messages (`sitl/fault`) at the simulation time they name. In lockstep
    the vehicle therefore answers in simulation time, paused when the plant pauses.
scenario (`serve_controller`, from `gcs_tools.split_scenario`)
    a scenario's flight controller: the inner loop on every sample, the outer loops on
    every 10th, exactly as the in-process runner does, so a lockstep run reproduces it to
    the bit.

Frames are matched by their step counter (`quadwire.step_sync`, the rule the plant follows
too): the expected step is answered and the next one expected; a repeat of the step just
answered (the plant retransmits in lockstep) gets the same command again without stepping
the controller; older ones are dropped; a jump ahead (samples lost in real time) is counted
as missing and answered. What the plant flies (mode, rotor limits, omega_max, Ts) comes as
fields of its handshake status.

Liveness (wall clock, about the other process): in a real-time run, no sample for
`sample_timeout` seconds puts the controller in FAILSAFE, reported on `fc/status`; samples
coming back end it. The plant's liveliness token vanishing (the process died) is a FAILSAFE
in any clock, and the process exits 3. In lockstep a silent plant is waiting or paused,
not lost: the controller only says, every `wait_report` seconds, that it waits.

Exit status: 0 the plant finished the flight, 3 plant lost (failsafe), 130 interrupted
(SIGINT/SIGTERM, or the plant was), 2 usage, 1 error.
"""
from __future__ import annotations

import argparse
import collections
import gc
import math
import os
import sys
import time

import numba
import numpy as np

from autopilot import parameters as P
from autopilot.control.flight_controller import observer_cascade_step
from autopilot.mavlink.dialect import command_ack, mavlink2, statustext
from autopilot.mavlink.params import ParamListStreams
from autopilot.shells.mavlink_endpoint import MESSAGES_PER_BOUNDARY, add_link_arguments
from autopilot.vehicle.failsafes import SHELL_ALERT_S
from quadwire import cli, mac, step_sync, transport, wire
from quadwire.compiled import bound
from quadwire.plant_config import PlantConfig, PlantConfigError
from quadwire.transport import Interrupted
from quadwire.wire import Clock, PlantMode, Source, State

EXIT_DONE, EXIT_ERROR, EXIT_USAGE, EXIT_PLANT_LOST, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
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
STALL_ALERT_S = SHELL_ALERT_S
"""Vehicle mode: wall seconds the heartbeat stays CRITICAL after the plant cut the thrust (the
failsafe room's `SHELL_ALERT_S`)."""
PLANT_LOST_LINGER = 3.0
"""Vehicle mode: wall seconds a vehicle whose plant died keeps heartbeating (system_status
EMERGENCY, a STATUSTEXT first) before the process exits, so a GCS sees why it vanished."""
PAUSED_AFTER_S = 0.5
"""Vehicle mode: no new sample for this long [s, wall clock] and the plant counts as paused
(stopped, waiting, not started): the vehicle keeps its links (heartbeat and SYS_STATUS at 1 Hz
of wall time; parameters and missions answered) and refuses every command TEMPORARILY_REJECTED,
since nothing it commands could act until the plant runs again."""
PAUSED_REFUSED = ("COMMAND_LONG", "COMMAND_INT", "SET_MODE")
"""What a paused vehicle refuses (the rest it answers at the frozen simulation time)."""

PLANT_LOST_S = 1.5
"""Real time: seconds without a sensor sample of this run (only signed ones advance the step)
after which the plant is lost, as if its liveliness token vanished: a token is a hint that
an outsider can hold on the same key, the absence of the plant's samples is the fact.
Counted on the wall clock only while this process runs (`FcShell._count_silence`)."""
TICK_LOCKSTEP = 0.05
"""Wall seconds between liveness checks in lockstep [s]."""
SENSORS_CAPACITY = 32
"""Depth of the ring of raw-sensor messages (1 kHz; taken every boundary, 10 steps)."""
TICK_REALTIME = 0.01
"""Wall seconds between liveness checks in real time [s] (bounds the failsafe latency)."""


class UsageError(ValueError):
    """A bad command-line value (exit 2)."""


@numba.njit(cache=True)
def _accept_sample(answer, sample, key, sample_msg, expected, run_id, k_ctrl):
    """Take a SAMPLE message in: `step_sync.header_sync` of it (step `expected` of run
    `run_id` awaited, signed under `key`: uint64[2], empty: unauthenticated); if it is to be
    answered (>= EXPECTED), reads the sample into `sample` and sets the run and k of the
    COMMAND message `answer` (uint8 view) to the sample's (the caller signs it once its
    command is written).
    Returns the sync result. For the controllers stepped in Python after it (`k_ctrl` is
    unused: the signature of `_answer_cycle`'s tail, so the shell calls either alike).
    Little-endian host, as the wire."""
    head = np.frombuffer(sample_msg, np.uint8)
    sync = step_sync.header_sync(head, wire.MsgType.SAMPLE.value, wire.SAMPLE_SIZE, run_id, expected, key)
    if sync < step_sync.EXPECTED:
        return sync
    values = head[wire.OFF_PAYLOAD:wire.SAMPLE_SIZE].view(np.float64)
    for i in range(len(sample)):
        sample[i] = values[i]
    answer[wire.OFF_RUN:wire.OFF_RUN + wire.SIZE_RUN].view(np.uint32)[0] = run_id
    answer[wire.OFF_K:wire.OFF_K + wire.SIZE_K].view(np.uint64)[0] = np.uint64(expected + sync)
    return sync


@numba.njit(cache=True)
def _answer_cycle(answer, sample, key, outer_every, outer_mem, table, setpoints, z, obs, law, work,
                  sample_msg, expected, run_id, k_ctrl):
    """The controller's whole answer to a SAMPLE message, in one compiled call.

    `_accept_sample`, then, if the sample is to be answered, step `k_ctrl` of the cascade
    (`observer_cascade_step`, the command written in place into the COMMAND message
    `answer`, then signed under `key`). Returns the sync result (`quadwire.step_sync`: >= 0
    the steps skipped; REPEAT, STALE, FOREIGN, BAD_TAG, NOT_THIS_TYPE with nothing done). Between the shell's recv and
    put nothing else runs: ~1 us a step less than the same in Python on cold caches.
    """
    sync = _accept_sample(answer, sample, key, sample_msg, expected, run_id, k_ctrl)
    if sync >= step_sync.EXPECTED:
        command = answer[wire.OFF_PAYLOAD:wire.COMMAND_SIZE].view(np.float64)
        observer_cascade_step(k_ctrl, outer_every, sample, outer_mem, table, command, setpoints, z, obs, law, work)
        for i in range(wire.N_COMMAND):
            if not abs(command[i]) <= step_sync.VALUE_LIMIT:  # NaN fails too
                return BAD_OUTPUT - sync
        mac.sign(answer, key)
    return sync


BAD_OUTPUT = -1000
"""`_answer_cycle`: the cascade stepped but its command is not finite (or beyond
`step_sync.VALUE_LIMIT`); BAD_OUTPUT - result is returned (result: the steps skipped)."""


class FcShell:
    """Answers sensor samples with commands of a `FlightController`.

    Parameters
    ----------
    session : zenoh.Session
    keys : wire.Keys
    controller : FlightController
    sample_timeout : float
        Real time: wall seconds without a sample before FAILSAFE [s].
    wait_report : float
        Wall seconds between "waiting" reports [s].
    out : callable
        Where report lines go (default: print to stdout).
    key : quadwire.mac.BusKey, optional
        The run key: every message sent is signed, every one received checked (None:
        unauthenticated).
    """

    logger = None
    """The flight logger (`autopilot.logs.logger.FlightLogger`) the ground truth goes to: only a
    vehicle that logs has one (`VehicleShell`)."""

    def __init__(self, session, keys: wire.Keys, controller, sample_timeout: float = 0.2,
                 wait_report: float = 3.0, out=None, key: mac.BusKey | None = None):
        self.session = session
        self.key = key or mac.BusKey(None)
        self.keys = keys
        self.fc = controller
        self.Ts = getattr(controller, "Ts", 1e-3)
        self.sample_timeout = sample_timeout
        self.wait_report = wait_report
        self.out = out or transport.say_line
        self.state = State.STARTING
        self.run_id = 0
        self.clock = Clock.UNKNOWN
        self.expected = 0
        self.missing = 0
        self.stale = 0
        self.repeats = 0
        self.foreign = 0
        self.bad = wire.BadMessages()
        self.plant_alive = False
        self.exit_code = None
        self.spoofed = 0
        """Plant end statuses (DONE, STOPPED, ERROR) ignored because samples kept coming."""
        self._thrust_cut_said = -1e9
        self._plant_status_k = -1
        """Step of the newest plant status taken in this run (`step_sync.status_fresh`)."""
        self._silent_s = 0.0
        self._last_tick = None
        """Real time: wall seconds without a new sample counted while this process ran
        (`_tick`), and when the last tick was: what declares the plant lost (PLANT_LOST_S)."""
        self._future_k, self._future_n = -2, 0
        self._plant_claim = None
        """(state, text, the status's step) of a plant end status not yet confirmed by the plant's
        liveliness token vanishing: a status alone never stops this process."""
        self._answer = bytearray(wire.encode_command(0, 0, np.zeros(wire.N_COMMAND)))
        """The COMMAND message this shell answers with, rewritten each step; a repeat of the
        step just answered re-sends it."""
        self._answer_command = np.frombuffer(self._answer, "<f8", wire.N_COMMAND, wire.OFF_PAYLOAD)
        self._seen_expected = 0
        self._progress_wall = time.perf_counter()
        self._reported_wait = 0.0
        self._last_status = 0.0
        self._failsafe_since = None
        self._cpu_start = time.process_time()

        self.pub_command = transport.control_publisher(session, keys.command)
        self.pub_status = transport.data_publisher(session, keys.fc_status)
        self.inbox = transport.Inbox(session, keys.sample)
        self.inbox.forward(keys.plant_status, wire.MsgType.STATUS)
        self.inbox.watch_liveliness(keys.plant_alive)
        self.token = session.liveliness().declare_token(keys.fc_alive)

    def say(self, line: str) -> None:
        self.out(line)

    def publish_status(self, state: State | None = None, text: str = "") -> None:
        if state is not None:
            self.state = state
        t = self.expected * self.Ts
        self.pub_status.put(self.key.sign(wire.encode_status(wire.Status(
            Source.FC, self.state, self.run_id, self.expected, t, self.clock, 0.0, 0, self.missing,
            self.bad.total, self.repeats, 0, text))))
        self._last_status = time.perf_counter()

    # ----------------------------------------------------------------- main loop

    def run(self) -> int:
        self.inbox.start_ticker(TICK_LOCKSTEP)
        self.publish_status(State.STARTING, "waiting for a plant")
        recv = self.inbox.recv
        put = self.pub_command.put
        sample = np.zeros(wire.N_SENSOR)
        answer = self._answer
        self.fc.bind_command(self._answer_command)  # the controller writes straight into it
        fc = self.fc
        answer_u8 = np.frombuffer(answer, np.uint8)
        arrays = fc.compiled_step_arrays()
        each_step = (bytes(wire.SAMPLE_SIZE), 0, 0, 0)  # the types of (message, expected, run_id, k)
        key = self.key.words
        sign = bound(mac.sign, answer_u8, key)
        if arrays is not None:  # the LMI cascade answers (and signs) in one compiled call
            cycle = bound(_answer_cycle, answer_u8, sample, key, fc.outer_every, *arrays, then=each_step)
            step = None
        else:  # others: the sample taken in compiled, the controller stepped in Python
            cycle = bound(_accept_sample, answer_u8, sample, key, then=each_step)
            step = fc.step
        REPEAT, STALE, FOREIGN = step_sync.REPEAT, step_sync.STALE, step_sync.FOREIGN
        BAD_TAG = step_sync.BAD_TAG
        INVALID, FUTURE = step_sync.INVALID, step_sync.FUTURE
        gc.collect()
        gc.freeze()
        gc.disable()  # the 1 kHz path allocates only short-lived objects, freed by refcount
        try:
            while self.exit_code is None:
                run_id, expected = self.run_id, self.expected
                while True:
                    m = recv()
                    buf = m.payload.to_bytes()
                    sync = cycle(buf, expected, run_id, fc.k)
                    if sync <= BAD_OUTPUT:  # stepped, but the command is not finite: never sent
                        fc.k += 1
                        expected += BAD_OUTPUT - sync + 1
                        self.expected = expected
                        self._bad_output(expected - 1)
                        break
                    if sync >= 0:
                        if step is None:
                            fc.k += 1  # the compiled cascade stepped
                        else:
                            step(sample)
                            sign()
                        put(answer)
                        expected += sync + 1
                        if sync:
                            self.missing += sync
                        continue
                    if sync == REPEAT:
                        put(answer)  # still the answer to k: nothing stepped since
                        self.repeats += 1
                    elif sync == STALE:
                        self.stale += 1
                    elif sync == FOREIGN:
                        self.foreign += 1
                    elif sync == BAD_TAG:
                        self._bad_tag(m)
                    elif sync == INVALID or sync == FUTURE:
                        if self._refused(buf, m, expected):
                            break
                    else:  # not a sample
                        self.expected = expected
                        self._other(buf, m)
                        break
        except Interrupted as e:
            self.publish_status(State.STOPPED, f"interrupted ({e}) at step {self.expected}")
            self.say(f"interrupted ({e}) at step {self.expected}")
            return EXIT_INTERRUPTED
        finally:
            gc.enable()
        return self.exit_code

    # ----------------------------------------------------------------- everything else

    def _other(self, buf, msg) -> None:
        """Everything in the hot ring that is not a sample to answer (msg: the zenoh sample)."""
        self._handle(buf, self.inbox.origin(msg), self.inbox.is_local(msg))

    def _drain(self) -> None:
        """The other keys' rings (plant status, truth, liveliness), a bounded number each."""
        for origin, buf in self.inbox.drain():
            self._handle(buf, origin, True)

    def _handle(self, buf, origin: str, routed: bool) -> None:
        """A message that is not a sample to answer; `routed`: it came on its own key's ring
        (of that key's type) or is this session's own tick, not something published on the
        sample key."""
        try:
            kind = wire.message_type(buf)
            if kind != wire.MsgType.SAMPLE and not routed:
                raise wire.WireError("type", f"{kind.name} published on {self.keys.sample}")
            if kind != wire.MsgType.WAKE and not self.key.check(buf):
                raise wire.WireError("tag", f"{kind.name} not signed with this run's key")
            if kind == wire.MsgType.WAKE:
                what = wire.decode_wake(buf)
                if what == wire.WAKE_TICK:
                    self._tick()
                elif what == wire.WAKE_PEER_ALIVE:
                    self.plant_alive = True
                elif what == wire.WAKE_PEER_LOST:
                    self._plant_lost()
            elif kind == wire.MsgType.STATUS:
                self._plant_status(wire.decode_status(buf))
            elif kind == wire.MsgType.TRUTH:
                self._truth(buf)
            elif kind == wire.MsgType.SENSORS:
                self._sensors_in(buf)
            elif kind == wire.MsgType.SAMPLE:
                wire.decode_sample(buf)  # the fast path refused it: say why
                raise wire.WireError("content", "SAMPLE refused")
            else:
                raise wire.WireError("type", f"{kind.name} does not belong on {self.keys.sample}")
        except wire.WireError as e:
            line = self.bad.note(origin, e)
            if line:
                self.say(line)

    def _bad_tag(self, msg) -> None:
        """A SAMPLE not signed under the run key: dropped, counted, reported once."""
        line = self.bad.note(self.inbox.origin(msg), wire.WireError("tag", "SAMPLE not signed with this run's key"))
        if line:
            self.say(line)

    def _sensors_in(self, buf) -> None:
        """The plant's raw sensors (forwarded only to a vehicle: `VehicleShell`)."""
        wire.decode_sensors(buf)

    def _truth(self, buf) -> None:
        """Ground-truth rows of the plant: only `VehicleShell` subscribes to them."""
        wire.decode_truth(buf)

    def _refused(self, buf, msg, expected: int) -> bool:
        """A SAMPLE of this run that fails the trust checks (`step_sync`): dropped, counted,
        reported once per kind; the controller never sees it. Returns True when it resynchronised
        (`step_sync.RESYNC_AFTER` consecutive steps beyond the window: `self.expected` moved to
        the next of them; the caller reloads it)."""
        sync = step_sync.message_sync(buf, wire.MsgType.SAMPLE, wire.SAMPLE_SIZE, self.run_id, expected,
                                      self.key.words)
        k = wire.HEADER_K.unpack_from(buf, wire.OFF_K)[0]
        if sync == step_sync.FUTURE:
            self._future_n = self._future_n + 1 if k == self._future_k + 1 else 1
            self._future_k = k
            if self._future_n >= step_sync.RESYNC_AFTER:
                self._future_n = 0
                self.missing += k + 1 - expected
                self.expected = k + 1
                self._resynced(k + 1)
                self.say(f"resynchronised at step {k + 1} after {k + 1 - expected} steps lost "
                         f"({step_sync.RESYNC_AFTER} consecutive samples beyond the window)")
                return True
            e = wire.WireError("future", f"SAMPLE of step {k}, more than {step_sync.WINDOW} steps after {expected}")
        else:
            e = wire.WireError("invalid", f"SAMPLE of step {k} with a value that is not finite or beyond "
                                          f"{step_sync.VALUE_LIMIT:g}")
        line = self.bad.note(self.inbox.origin(msg), e)
        if line:
            self.say(line)
        return False

    def _resynced(self, k: int) -> None:
        """After a resynchronisation to step k (the vehicle shell moves its boundary)."""

    def _plant_status(self, st: wire.Status) -> None:
        if st.source != Source.PLANT:
            return
        if st.state == State.HANDSHAKE:
            if self.run_id == 0:
                self.run_id, self.clock = st.run, st.clock
                self.inbox.tick_period = TICK_REALTIME if self.clock == Clock.REALTIME else TICK_LOCKSTEP
                steps = f"{st.n_steps} steps" if st.n_steps else "until stopped"
                limits = f"rotor limits {st.omega_max:g} rad/s" if st.rotor_limits else "no rotor limits"
                self.say(f"flying run {st.run:08x} of the plant ({st.clock.name.lower()}, {steps}, "
                         f"{st.mode.name.lower()} mode, {limits}, Ts {st.Ts:g} s)")
                if st.Ts and st.Ts != self.Ts:
                    self.say(f"warning: the plant steps at Ts = {st.Ts:g} s, the controller at {self.Ts:g} s")
                self._plant_offer(st)
                self._progress_wall = time.perf_counter()
                self._cpu_start = time.process_time()
            if st.run == self.run_id:
                self.publish_status(State.READY, f"ready for run {st.run:08x}")
            return
        if st.run != self.run_id or self.run_id == 0:
            return
        if not step_sync.status_fresh(st.k, self.expected, self._plant_status_k):
            raise wire.WireError("stale", f"STATUS {st.state.name} of step {st.k}: not fresh at step "
                                          f"{self.expected} (newest taken: {self._plant_status_k})")
        self._plant_status_k = st.k
        if st.state == State.THRUST_CUT:
            self._thrust_cut(st.text)
        if st.state in (State.DONE, State.STOPPED, State.ERROR) and self._plant_claim is None:
            # Believed only when the plant's liveliness token vanishes (a third session can
            # publish any status, not remove another session's token); samples that keep
            # coming prove it false (`_tick`).
            self._plant_claim = (st.state, st.text, st.k)  # the plant's last step: samples beyond it disprove it
            if st.state == State.DONE:  # the plant waits for this acknowledgement before it exits
                self.publish_status(State.DONE, f"plant done at step {st.k}: {st.text}")

    def _end_with_claim(self) -> None:
        """The plant's token vanished after it said how its flight ended: end that way."""
        state, text, _k = self._plant_claim
        if state == State.DONE:
            cpu = (time.process_time() - self._cpu_start) / max(self.expected, 1)
            self.say(f"plant done: {text}; autopilot CPU {cpu * 1e6:.1f} us/step")
            self.exit_code = EXIT_DONE
        elif state == State.STOPPED:
            self.publish_status(State.STOPPED, f"plant stopped: {text}")
            self.say(f"plant stopped: {text}")
            self.exit_code = EXIT_INTERRUPTED
        else:
            self._failsafe(f"plant error: {text}")
            self.exit_code = EXIT_PLANT_LOST

    def _thrust_cut(self, text: str) -> bool:
        """The plant cut the thrust (this process was silent longer than its hold time): said
        at most once every 5 s (a status can be forged); returns whether it was said."""
        now = time.perf_counter()
        if now - self._thrust_cut_said < 5.0:
            return False
        self._thrust_cut_said = now
        self.say(f"FAILSAFE: the plant cut the thrust ({text})")
        return True

    def _bad_output(self, k: int) -> None:
        """The controller's command for step k is not finite: not sent (the plant would
        refuse it); a scenario flight ends with an error."""
        self._failsafe(f"controller output not finite at step {k}")
        self.exit_code = EXIT_ERROR

    def _plant_offer(self, st: wire.Status) -> None:
        """The plant's handshake (its fields say what it flies); vehicle mode reads it."""

    def _plant_lost(self, why: str | None = None) -> None:
        """The plant is gone: its liveliness token vanished (`why` None), or, in real time, no
        sample of it came for PLANT_LOST_S (`why` says so)."""
        self.plant_alive = False
        if self.run_id == 0 or self.exit_code is not None:
            return
        if self._plant_claim is not None:
            self._end_with_claim()
            return
        why = f"plant lost ({why or 'its liveliness token vanished'}) at step {self.expected}"
        if self.state == State.FAILSAFE:  # in failsafe already (no sample for sample_timeout): say why it ends
            self.say(f"FAILSAFE: {why}")
        self._failsafe(why)
        self._on_plant_lost(why)
        self.exit_code = EXIT_PLANT_LOST

    def _on_plant_lost(self, why: str) -> None:
        """Vehicle mode tells the GCS (`VehicleShell`)."""

    def _failsafe(self, why: str) -> None:
        if self.state != State.FAILSAFE:
            self._failsafe_since = time.perf_counter()
            self.say(f"FAILSAFE: {why}")
        self.publish_status(State.FAILSAFE, why)

    def _tick(self) -> None:
        self._drain()
        if self.exit_code is not None:
            return
        now = time.perf_counter()
        if self.inbox.refused and (line := self.inbox.report_refused()):
            self.say(line)
        self._count_silence(now)
        if self._silent_s > PLANT_LOST_S:
            self._plant_lost(f"no sensor sample for {self._silent_s:.1f} s")
            return
        claim = self._plant_claim
        if claim is not None and self.expected > claim[2] + 1:
            self.spoofed += 1
            self._plant_claim = None
            self.say(f"ignored a plant {claim[0].name} status ({claim[1]!r}): samples keep coming "
                     f"(step {self.expected}); not the plant's (spoofed {self.spoofed})")
            self.publish_status(State.RUNNING, "a plant end status was ignored: samples keep coming")
        if self.expected != self._seen_expected:
            self._seen_expected = self.expected
            self._progress_wall = now
            if self.state == State.FAILSAFE:
                text = f"sensor samples back at step {self.expected} after {now - self._failsafe_since:.3f} s"
                self.say(text)
                self.publish_status(State.RUNNING, text)
            elif self.state != State.RUNNING:
                self.publish_status(State.RUNNING)
        elif self.run_id and self.state in (State.RUNNING, State.READY):
            silent = now - self._progress_wall
            if self.clock == Clock.REALTIME and self.state == State.RUNNING and silent > self.sample_timeout:
                self._failsafe(f"no sensor sample for {silent:.3f} s (timeout {self.sample_timeout:g} s) "
                               f"after step {self.expected - 1}")
                return
            if silent >= self.wait_report and now - self._reported_wait >= self.wait_report:
                self._reported_wait = now
                self.say(f"no sensor sample for {silent:.1f} s after step {self.expected - 1} "
                         f"({self.clock.name.lower()}: the plant is waiting or paused)")
        if now - self._last_status >= 0.5 and self.state in (State.RUNNING, State.FAILSAFE, State.READY):
            self.publish_status(text=self._status_text())

    def _count_silence(self, now: float) -> None:
        """Real time, running: add the wall time since the last tick to the plant's silence
        (reset by any new sample), at most two tick periods a tick, so that a pause of this
        process itself (SIGSTOP, a swap storm) is not counted against the plant: its timeout
        passes on the wall clock only while this process listens, and in real time the
        plant's simulation clock runs with the wall clock (in lockstep it stands still while
        no sample comes: a silent plant is paused, never lost by silence)."""
        last, self._last_tick = self._last_tick, now
        if self.expected != self._seen_expected or last is None:
            self._silent_s = 0.0
        elif self.clock == Clock.REALTIME and self.state in (State.RUNNING, State.FAILSAFE):
            self._silent_s += min(now - last, 2.0 * (self.inbox.tick_period or TICK_REALTIME))

    def _status_text(self) -> str:
        return (f"answered {self.expected}, repeats {self.repeats}, missing {self.missing}, "
                f"stale {self.stale}, bad {self.bad.total}, spoofed statuses {self.spoofed}")

    def close(self) -> None:
        self.inbox.close()
        self.token.undeclare()


class VehicleShell(FcShell):
    """Answers sensor samples with a MAVLink `Vehicle`; MAVLink, telemetry and fault requests
    at step boundaries every `poll_ms` of simulation time.

    The boundary at simulation time t = k Ts comes when sample k arrives, before it is
    stepped: the vehicle has seen the samples up to k - 1, as `gcs_tools.standalone` polls after
    stepping k - 1; what the messages change (mode, targets, faults) acts from step k on. The
    1 kHz path is the scenario mode's plus one integer comparison.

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
        gc.collect()
        gc.freeze()  # the garbage collector stays on: boundaries allocate messages freely
        try:
            while self.exit_code is None:
                run_id, expected = self.run_id, self.expected
                next_boundary = self._next_boundary
                while True:
                    m = recv()
                    buf = m.payload.to_bytes()
                    sync = sync_of(buf, kind, size, run_id, expected, key)
                    if sync >= 0:
                        if sync:
                            self.missing += sync
                        k = expected + sync
                        if k >= next_boundary:
                            self.expected = k
                            log_row = boundary(k * Ts, sample)  # the sample buffer still holds step k - 1
                            next_boundary = (k // spp + 1) * spp
                        sample_bytes[:] = memoryview(buf)[off_payload:]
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
                            break  # resynchronised: expected and the boundary reloaded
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
        if self._alert_since is not None and time.perf_counter() - self._alert_since > STALL_ALERT_S:
            self._alert_since = None
            self.vehicle.commander.shell_alert = False
        if self.exit_code is None and time.perf_counter() - self._progress_wall >= PAUSED_AFTER_S:
            self._paused_link()
        elif self._paused_since is not None:
            paused_s = time.monotonic() - self._paused_since
            self.say(f"plant running again after {paused_s:.1f} s paused")
            self.vehicle.status.text(MAV_SEVERITY_INFO, f"Simulation running again after {paused_s:.1f} s")
            self._paused_since = None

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
        (SIGTERM, Ctrl-C of the plant): otherwise its heartbeats just stop."""
        state, text, _k = self._plant_claim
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
        if log is not None:
            log.t_s = t  # the time of this boundary's frames
        self._take_sensor_messages()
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
            self._slow_boundary(t, took, (t_in - now, t_poll - t_in, end - t_poll))
        return rows

    def _take_sensor_messages(self) -> None:
        """The SENSORS messages waiting (at most SENSORS_CAPACITY), the newest to the vehicle."""
        take, handle, origin = self._take_sensors, self._handle, self.keys.sensors
        for _ in range(SENSORS_CAPACITY):
            buf = take()
            if buf is None:
                break
            handle(buf, origin, True)

    def _sensors_in(self, buf) -> None:
        """A SENSORS message of this run: its values to the vehicle (`SensorReadings.take`)."""
        run, k, raw = wire.decode_sensors(buf)
        if run == self.run_id:
            self.vehicle.status.sensors.take(k, raw)

    def _slow_boundary(self, t: float, took: float, parts: tuple) -> None:
        """A boundary longer than SLOW_BOUNDARY_S: counted, said at most every 5 s (wall) with
        where its time went (MAVLink in, vehicle poll and replies out, the logger)."""
        self.slow_boundaries += 1
        now = time.monotonic()
        if now - self._slow_said >= 5.0:
            self._slow_said = now
            self.say(f"slow boundary {took * 1e3:.1f} ms at t = {t:.2f} s (MAVLink in {parts[0] * 1e3:.1f}, "
                     f"poll {parts[1] * 1e3:.1f}, logger {parts[2] * 1e3:.1f} ms; {self.slow_boundaries} so far)")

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


def warm_up(make_controller, Ts: float = 1e-3) -> None:
    """Step a throwaway controller, so that loading the compiled kernels (a few hundred ms)
    does not fall inside the flight."""
    twin = make_controller()
    sample = np.zeros(wire.N_SENSOR)
    for k in range(2 * twin.outer_every):
        sample[0] = k * Ts
        twin.step(sample)


# --------------------------------------------------------------------------- command line

CONTROLLERS = ("lmi", "ekf-lqr")


def add_fc_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the autopilot (shared by `autopilot` and `sitl up`)."""
    g = parser.add_argument_group("autopilot")
    g.add_argument("--controller", choices=CONTROLLERS + ("ekf_lqr",), default=None,
                   help="inner loop: the paper's LMI observer-based feedback or the EKF-LQR baseline "
                   "(default lmi; vehicle mode: sets QP_CTRL, default its parameter value)")
    g.add_argument("--sample-timeout", type=cli.number(0.01, 60, unit="s"), default=0.2, metavar="S",
                   help="real time: FAILSAFE after S wall seconds without a sensor sample (default 0.2)")
    m = parser.add_argument_group("MAVLink (vehicle mode)")
    add_link_arguments(m)
    m.add_argument("--poll-ms", type=cli.number(1, 1000, unit="ms"), default=10.0, metavar="MS",
                   help="simulation time between the step boundaries where MAVLink is handled (default 10)")
    m.add_argument("--log-dir", type=cli.log_dir, default="logs", metavar="DIR",
                   help="write a .ulg + .tlog pair per arming into DIR/YYYY-MM-DD/HH_MM_SS.* (UTC), ground truth "
                   "from sitl/truth, and serve DIR over log download (default logs; none or off: no logs)")
    m.add_argument("--no-log", dest="log_dir", action="store_const", const="", help="no flight logs (--log-dir off)")


def mavlink_argv(args) -> list[str]:
    """The MAVLink options of `args` as command-line arguments (for `sitl up` to forward)."""
    out = ["--gcs", args.gcs, "--api", args.api, "--bind", args.bind, "--poll-ms", str(args.poll_ms),
           "--log-dir", os.path.abspath(args.log_dir) if args.log_dir else "off"]
    if args.tcp is not None:
        out += ["--tcp", str(args.tcp)]
    if args.params:
        out += ["--params", args.params]
    if args.signing_key:
        out += ["--signing-key", args.signing_key]
    if getattr(args, "signing_setup_link", None):
        out += ["--signing-setup-link", args.signing_setup_link]
    for item in args.param:
        out += ["--param", item]
    return out


def build_parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(prog="autopilot", description="The autopilot half of the split SITL: "
                                "answers each sensor sample with an actuator command over Zenoh.")
    add_fc_arguments(p)
    p.add_argument("--wait-report", type=cli.number(0.1, 3600, unit="s"), default=3.0, metavar="S",
                   help="say it waits every S wall seconds (default 3)")
    p.add_argument("--cpu", type=cli.cpu, default=None, help="pin this process to one CPU")
    transport.add_zenoh_arguments(p)
    return p


def _vehicle(args):
    """(Vehicle, MavlinkEndpoint, FlightLogger or None, description) from the command line, as
    `gcs_tools.standalone` builds them."""
    from autopilot.logs.log_store import DirectoryLogStore, attach_flight_logs
    from autopilot.parameters import registry_from_args
    from autopilot.shells.mavlink_endpoint import MavlinkEndpoint, links_from_args, read_signing_key
    from autopilot.vehicle.vehicle import Vehicle

    try:
        params = registry_from_args(args.params, args.param,
                                    lambda line: print(f"autopilot: {line}", file=sys.stderr, flush=True))
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.controller:
        params.set(P.QP_CTRL, 0 if args.controller == "lmi" else 1)
    links = links_from_args(args)
    # Capabilities follow the plant's rotor limits, read from its handshake (VehicleShell).
    vehicle = Vehicle(params)
    kind = "lmi" if params.get_int(P.QP_CTRL) == 0 else "ekf_lqr"
    _warm_up_vehicle(kind, bool(params.get_int(P.QP_PREFILTER)))
    try:
        key = read_signing_key(args.signing_key) if args.signing_key else None
    except (OSError, ValueError) as e:
        raise UsageError(f"--signing-key: {e}") from None
    endpoint = MavlinkEndpoint(links, sysid=vehicle.sysid, compid=vehicle.compid, signing_key=key)
    boot = time.time()
    log_dir = getattr(args, "log_dir", "")
    vehicle.attach_shell(unix_time=boot, links=range(len(links)),  # SYSTEM_TIME, per-link rates, logs
                         log_store=DirectoryLogStore(log_dir) if log_dir else None,
                         onboard_links=[i for i, c in enumerate(links) if c.name == "api"])
    logger = attach_flight_logs(vehicle, endpoint, log_dir, boot, truth_in_rows=False) if log_dir else None
    names = ", ".join(f"{c.name} {c.kind} " + (f"-> {c.remote[0]}:{c.remote[1]}" if c.kind == "udp"
                                               else f"on {c.local[0]}:{c.local[1]}") for c in links)
    text = (f"vehicle mode, sysid {vehicle.sysid}, controller {kind}, MAVLink links: {names or 'none'}"
            + (", MAVLink 2 signing on" if key is not None else "") + f", logs: {log_dir or 'off'}")
    if vehicle.controller_error:
        text += f"; warning: {vehicle.controller_error} (arming will be refused)"
    return vehicle, endpoint, logger, text


def _warm_up_vehicle(kind: str, prefilter: bool) -> None:
    """Load the compiled kernels of the vehicle's inner loop before the flight (its first arming
    would otherwise stall a real-time run for a few hundred ms)."""
    from autopilot.control.flight_controller import FlightController
    from autopilot.control.outer_loop import PAPER_GAINS
    from autopilot.vehicle.vehicle import default_inner_loop_factory

    try:
        warm_up(lambda: FlightController(default_inner_loop_factory(kind, prefilter),
                                         PAPER_GAINS[f"{kind}_surveillance"]))
    except Exception:  # noqa: BLE001 - the vehicle reports an unavailable controller itself
        pass


def main(argv=None) -> int:
    """`autopilot`: the MAVLink vehicle answering the plant over Zenoh."""
    args = build_parser().parse_args(argv)
    try:
        vehicle, endpoint, logger, what = _vehicle(args)
    except UsageError as e:
        print(f"autopilot: {e}", file=sys.stderr, flush=True)
        return EXIT_USAGE

    def make_shell(session, keys):
        return VehicleShell(session, keys, vehicle, endpoint, poll_ms=args.poll_ms, logger=logger,
                            sample_timeout=args.sample_timeout, wait_report=args.wait_report)
    try:
        return serve(args, make_shell, what)
    finally:
        if logger is not None:
            logger.close()  # an armed flight's pending block and frames (disarm closes it otherwise)
            logger.files.wait()  # the writer threads' last bytes reach the disk
        endpoint.close()
        st = endpoint.stats
        print(f"autopilot: MAVLink received {st.received}, sent {st.sent}, bad {st.bad_packets}, "
              f"mavlink1 received {st.mavlink1_received} dropped {st.mavlink1_dropped}, "
              f"unsigned refused {st.unsigned_refused}, bad signature {st.bad_signature}", flush=True)


def serve_controller(args, make_controller, what: str) -> int:
    """Fly a bare `FlightController` against the plant: ``make_controller()`` builds it (a
    scenario's, built by the scenario host `gcs_tools.split_scenario`)."""
    controller = make_controller()
    warm_up(make_controller)

    def make_shell(session, keys):
        return FcShell(session, keys, controller, sample_timeout=args.sample_timeout,
                       wait_report=args.wait_report)
    return serve(args, make_shell, what)


def serve(args, make_shell, what: str) -> int:
    """Open the Zenoh session of `args`, build the shell (``make_shell(session, keys)``) and
    run it until the flight ends."""
    if args.cpu is not None:
        transport.pin_to_cpu(args.cpu)
    transport.use_one_zenoh_thread()
    keys = wire.Keys(args.vehicle)
    bus_key = transport.bus_key_from_args(args, "autopilot")
    endpoints = transport.endpoints_from_args(args, transport.fc_endpoints(args.port))
    conf = transport.make_config(endpoints, args.zenoh_config)
    transport.raise_on_interrupt()
    try:
        with transport.shell_session(conf, "autopilot") as session:
            shell = make_shell(session, keys)
            shell.key = bus_key
            print(f"autopilot: {what}, vehicle {args.vehicle}, "
                  f"connecting to {', '.join(endpoints.connect) or '(config file)'}, "
                  + ("messages signed and checked (run key)" if bus_key.authenticated else "bus UNAUTHENTICATED")
                  + (f", pinned to CPU {args.cpu}" if args.cpu is not None else ""), flush=True)
            try:
                return shell.run()
            finally:
                shell.close()
                if isinstance(shell, VehicleShell):
                    print(f"autopilot: {shell._status_text()}", flush=True)
    except Interrupted as e:
        print(f"autopilot: interrupted ({e}) before the flight", flush=True)
        return EXIT_INTERRUPTED
    except transport.SessionError as e:
        print(f"autopilot: error: {e}", file=sys.stderr, flush=True)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
