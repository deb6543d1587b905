"""The autopilot's process shell around a bare flight controller: answers each sensor sample
(`sitl/sample`) with the command of the same step (`fc/command`), nothing else.

`FcShell` flies a `autopilot.control.flight_controller.FlightController` (a paper flight's, from
`gcs_tools.split_paper_flight`); `autopilot.shells.vehicle_shell.VehicleShell` builds the MAVLink
vehicle on it. The process around both (command line, Zenoh session) is
`autopilot.shells.fc_process`.

Frames are matched by their step counter (`quadwire.step_sync`, the rule the plant follows
too): the expected step is answered and the next one expected; a repeat of the step just
answered (the plant retransmits in lockstep) gets the same command again without stepping
the controller; older ones are dropped; a jump ahead (samples lost in real time) is counted
as missing and answered. In real time the newest sample waiting is the one answered
(`FcShell._on_to_newest`), and a jump past the window to a step the plant's clock allows, or
a lockstep resynchronisation, answers the sample it jumped to (`FcShell._refused`). What the
plant flies (mode, rotor limits, omega_max, Ts) comes as fields of its handshake status.

Liveness (wall clock, about the other process): in a real-time run, no sample for
`sample_timeout` seconds puts the controller in FAILSAFE, reported on `fc/status`; samples
coming back end it. The plant's liveliness token vanishing (the process died) is a FAILSAFE
in any clock, and the process exits 3. In lockstep a silent plant is waiting or paused,
not lost: the controller only says, every `wait_report` seconds, that it waits.

Exit status: 0 the plant finished the flight, 3 plant lost (failsafe), 130 interrupted
"""
from __future__ import annotations

import collections
import gc
import time

import numba
import numpy as np

from autopilot.control.flight_controller import observer_cascade_step
from autopilot.shells.fc_args import EXIT_DONE, EXIT_ERROR, EXIT_INTERRUPTED, EXIT_PLANT_LOST, EXIT_USAGE  # noqa: F401
from quadwire import mac, routing, step_sync, transport, wire
from quadwire.compiled import bound
from quadwire.transport import Interrupted
from quadwire.wire import Clock, Source, State

PLANT_LOST_S = 1.5
"""Real time: seconds without a sensor sample of this run (only signed ones advance the step)
after which the plant is lost, as if its liveliness token vanished: a token is a hint that
an outsider can hold on the same key, the absence of the plant's samples is the fact.
Counted on the wall clock only while this process runs (`FcShell._count_silence`)."""
TICK_LOCKSTEP = 0.05
"""Wall seconds between liveness checks in lockstep [s]."""
TICK_REALTIME = 0.01
"""Wall seconds between liveness checks in real time [s] (bounds the failsafe latency)."""
REALTIME_SLACK = 50
"""Real time: steps a signed SAMPLE may be past the wall time since the handshake (in steps)
before it is refused as beyond the window (`FcShell._future_plausible`): the clock reads' and
the plant's catch-up (it sleeps to each deadline, so at most a step) with margin."""
NEWEST_SCAN = transport.INBOX_CAPACITY
"""Real time: most messages the look for the newest sample takes from the hot ring before an
answer (the ring's depth: bounded under a flood).

An autopilot behind its plant (a stall, a loaded host, a flood) answered every sample waiting
in order, each with a step of the controller, so its answers came 32-199 steps late (the plant
holds the newest command it hears: a delay far past the cascade's 30 ms margin) and, in the
vehicle, each cost more than a step's time (a boundary at almost every answer): it never caught
up. Now, as PX4's controllers run on the newest sensor data, a real-time answer takes every
signed sample of this run that follows the one received, each within `step_sync.WINDOW` steps
of the one before it or a step the plant's clock allows (`FcShell._future_plausible`), and
answers the newest (the steps between counted missing, as a jump ahead always was): the bare
shell since session 23, the vehicle since session 21. What else it took (a tick, a message of
another type) waits in `_waiting`, at most this many, handled right after the answer.
Lockstep never has a second sample waiting and never looks: each sample is answered in order."""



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


class FcShell(routing.InboxRouting):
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
    HOT_TYPE = wire.MsgType.SAMPLE
    """What the hot key carries (`quadwire.routing.InboxRouting`): the samples to answer."""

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
        self.realtime_jumps = 0
        self._run_wall: float | None = None
        """time.perf_counter() when this run's handshake was first heard: the plant's step 0 and
        its real-time clock start after it (`_future_plausible`)."""
        """Real time: signed samples beyond the window taken at once (`_future_plausible`)."""
        self._plant_claim = None
        """(state, text, the status's step) of a plant end status not yet confirmed by the plant's
        liveliness token vanishing: a status alone never stops this process."""
        self._answer = bytearray(wire.encode_command(0, 0, np.zeros(wire.N_COMMAND)))
        """The COMMAND message this shell answers with, rewritten each step; a repeat of the
        step just answered re-sends it."""
        self._answer_command = np.frombuffer(self._answer, "<f8", wire.N_COMMAND, wire.OFF_PAYLOAD)
        self._waiting: collections.deque = collections.deque()
        """Real time: what the look for the newest sample took from the hot ring that is not a
        sample (a tick, a message of another type): handled after the answer, in order."""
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
        self.routes = {wire.MsgType.STATUS: lambda buf: self._plant_status(wire.decode_status(buf)),
                       wire.MsgType.TRUTH: self._truth, wire.MsgType.SENSORS: self._sensors_in,
                       wire.MsgType.SAMPLE: self._sample_refused}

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
        recv, put, answer, fc = self.inbox.recv, self.pub_command.put, self._answer, self.fc
        sample = np.zeros(wire.N_SENSOR)
        cycle, look, step, sign = self._answer_calls(sample)
        on_to_newest, waiting, not_answered = self._on_to_newest, self._waiting, self._not_answered
        INVALID, FUTURE = step_sync.INVALID, step_sync.FUTURE
        gc.collect()
        gc.freeze()
        gc.disable()  # the 1 kHz path allocates only short-lived objects, freed by refcount
        try:
            while self.exit_code is None:
                run_id, expected = self.run_id, self.expected
                newest = self.clock == Clock.REALTIME
                first = look if newest else cycle  # real time: looked at, answered once the newest is known
                while True:
                    m = recv()
                    buf = m.payload.to_bytes()
                    sync = first(buf, expected, run_id, fc.k)
                    if sync == FUTURE or sync == INVALID:
                        if not self._refused(buf, m, expected):
                            continue
                        expected = self.expected  # resynchronised to its step: it is answered
                        sync = first(buf, expected, run_id, fc.k)
                    if sync >= 0 and newest:
                        buf, k = on_to_newest(buf, expected + sync, run_id)
                        self.missing += k - expected
                        self._skip(k - expected)
                        expected, sync = k, cycle(buf, k, run_id, fc.k)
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
                        if waiting:  # what the look took that is not a sample, after the answer
                            self.expected = expected
                            self._after_the_answer()
                            break
                        continue
                    if not_answered(sync, buf, m, expected):
                        break
        except Interrupted as e:
            self.publish_status(State.STOPPED, f"interrupted ({e}) at step {self.expected}")
            self.say(f"interrupted ({e}) at step {self.expected}")
            return EXIT_INTERRUPTED
        finally:
            gc.enable()
        return self.exit_code

    def _answer_calls(self, sample: np.ndarray):
        """(cycle, look, step, sign), the run loop's calls of ``(message, expected, run_id, k)``.

        `cycle` answers a sample: with the LMI cascade in one compiled call (`_answer_cycle`:
        checked, stepped, signed; `step` None), for other controllers only checked and read into
        `sample` (`_accept_sample`; `step` the controller's, then `sign`). `look` only checks and
        reads: real time looks at a sample first, since the one to answer is the newest waiting
        (`_on_to_newest`), and steps the controller once, on that one."""
        fc = self.fc
        answer_u8 = np.frombuffer(self._answer, np.uint8)
        self.fc.bind_command(self._answer_command)  # the controller writes straight into it
        arrays = fc.compiled_step_arrays()
        each_step = (bytes(wire.SAMPLE_SIZE), 0, 0, 0)  # the types of (message, expected, run_id, k)
        key = self.key.words
        look = bound(_accept_sample, answer_u8, sample, key, then=each_step)
        if arrays is None:
            return look, look, fc.step, bound(mac.sign, answer_u8, key)
        return bound(_answer_cycle, answer_u8, sample, key, fc.outer_every, *arrays, then=each_step), look, None, None

    def _not_answered(self, sync: int, buf: bytes, m, expected: int) -> bool:
        """A message of the hot ring that is not a sample to answer (`step_sync` result `sync`,
        at step `expected`): a repeat answered again, the rest counted, refused or routed.
        Returns True when the run loop must reload its state (a message of another type was
        routed: the run, the clock or the exit may have changed)."""
        if sync == step_sync.REPEAT:
            self.pub_command.put(self._answer)  # still the answer to k: nothing stepped since
            self.repeats += 1
        elif sync == step_sync.STALE:
            self.stale += 1
        elif sync == step_sync.FOREIGN:
            self.foreign += 1
        elif sync == step_sync.BAD_TAG:
            self._bad_tag(m)
        elif sync == step_sync.INVALID or sync == step_sync.FUTURE:
            return self._refused(buf, m, expected)
        else:  # not a sample
            self.expected = expected
            self._other(buf, m)
            return True
        return False

    def _after_the_answer(self) -> None:
        """Real time: the messages the look for the newest sample took that are not samples (a
        tick, a message of another type; `_on_to_newest`), routed in order once the answer is out."""
        waiting = self._waiting
        while waiting and self.exit_code is None:
            m = waiting.popleft()
            self._other(m.payload.to_bytes(), m)

    # ----------------------------------------------------------------- everything else

    def _sample_refused(self, buf) -> None:
        """A SAMPLE the fast path refused that reached the router: say why."""
        wire.decode_sample(buf)
        raise wire.WireError("content", "SAMPLE refused")

    def _peer_alive(self) -> None:
        self.plant_alive = True

    def _peer_lost(self) -> None:
        self._plant_lost()

    def _sensors_in(self, buf) -> None:
        """The plant's raw sensors (forwarded only to a vehicle: `VehicleShell`)."""
        wire.decode_sensors(buf)

    def _truth(self, buf) -> None:
        """Ground-truth rows of the plant: only `VehicleShell` subscribes to them."""
        wire.decode_truth(buf)

    def _refused(self, buf, msg, expected: int) -> bool:
        """A SAMPLE of this run that fails the trust checks (`step_sync`): dropped, counted,
        reported once per kind; the controller never sees it. Except a step beyond the window
        that is a live plant's (`_future_plausible`, or `step_sync.RESYNC_AFTER` consecutive
        ones): `_resync` to it, and True (the caller reloads `self.expected` and answers it)."""
        sync = step_sync.message_sync(buf, wire.MsgType.SAMPLE, wire.SAMPLE_SIZE, self.run_id, expected,
                                      self.key.words)
        k = wire.HEADER_K.unpack_from(buf, wire.OFF_K)[0]
        if sync == step_sync.FUTURE and self._future_plausible(k):
            self._resync(k, expected)
            self.realtime_jumps += 1
            if self.realtime_jumps == 1:
                self.say(f"real time: on to step {k} after {k - expected} steps lost (the plant's clock "
                         f"allows it; further jumps are counted, not reported)")
            return True
        if sync == step_sync.FUTURE:
            self._future_n = self._future_n + 1 if k == self._future_k + 1 else 1
            self._future_k = k
            if self._future_n >= step_sync.RESYNC_AFTER:
                self._resync(k, expected)
                self.say(f"resynchronised at step {k} after {k - expected} steps lost "
                         f"({step_sync.RESYNC_AFTER} consecutive samples beyond the window)")
                return True
            e = wire.WireError("future", f"SAMPLE of step {k}, more than {step_sync.WINDOW} steps after {expected}")
        else:
            e = wire.WireError("invalid", f"SAMPLE of step {k} with a value that is not finite or beyond "
                                          f"{step_sync.VALUE_LIMIT:g}")
        self._note_bad(self.inbox.origin(msg), e)
        return False

    def _resync(self, k: int, expected: int) -> None:
        """On to SAMPLE(k), the steps from `expected` before it counted missing: it is the one
        to answer. A real-time plant waits at its newest sample for an answer within its
        max_lag (`sitl.plant_loops.FlightLoops._await_answer`, that sample sent again every
        20 ms), a lockstep plant for the answer of the one it sent last; moving on to k + 1
        instead answered those retransmits with the answer of an older step (a REPEAT), which
        the plant does not count as heard: it waited a hold time (0.1 s) for nothing, and a
        lockstep one for ever. A free-running plant takes the answer as a late command, the
        newest it has."""
        self._future_n = 0
        self.missing += k - expected
        self._skip(k - expected)
        self.expected = k
        self._resynced(k)

    def _skip(self, n: int) -> None:
        """n samples skipped before the one answered next: the controller's clock advances by
        them (`FlightController.skip`: its outer loops keep to the plant's time)."""
        self.fc.skip(n)

    def _on_to_newest(self, buf: bytes, k: int, run_id: int) -> tuple[bytes, int]:
        """Real time, SAMPLE(k) (`buf`) to answer: the newest signed sample of this run waiting
        behind it, (its bytes, its step) (NEWEST_SCAN): each taken if within `step_sync.WINDOW`
        steps after the one before or a step the plant's clock allows (`_future_plausible`);
        an unsigned message only counted (`_bad_tag`), a signed one to refuse refused here; only
        what is not a sample (a tick, another type) is left in `_waiting`, for the loop after the
        answer. (Leaving the samples to refuse there too made it an unbounded queue: one beyond the
        window deferred the newer ones behind it, which were answered from it in order, and the
        autopilot fell 10 s behind its plant.)"""
        try_recv, sync_of, key, waiting = self.inbox.try_recv, step_sync.message_sync, self.key.words, self._waiting
        kind, size, k_of, off_k = wire.MsgType.SAMPLE, wire.SAMPLE_SIZE, wire.HEADER_K.unpack_from, wire.OFF_K
        for _ in range(NEWEST_SCAN):
            m = try_recv()
            if m is None:
                break
            later = m.payload.to_bytes()
            ahead = sync_of(later, kind, size, run_id, k + 1, key)
            if ahead >= 0:
                buf, k = later, k + 1 + ahead
            elif ahead == step_sync.BAD_TAG:
                self._bad_tag(m)
            elif ahead == step_sync.NOT_THIS_TYPE:
                waiting.append(m)  # a tick, another type: after the answer
            elif ahead == step_sync.FUTURE and self._future_plausible(far := k_of(later, off_k)[0]) \
                    and sync_of(later, kind, size, run_id, far, key) == step_sync.EXPECTED:  # its values too
                buf, k = later, far
            elif ahead == step_sync.FUTURE or ahead == step_sync.INVALID:
                self._note_bad(self.inbox.origin(m), wire.WireError(
                    "future" if ahead == step_sync.FUTURE else "invalid",
                    f"SAMPLE of step {k_of(later, off_k)[0]} beyond the plant's clock or with a value out of range"))
            else:  # a stale or foreign sample, a repeat: nothing to answer
                self.stale += 1
        return buf, k

    def _resynced(self, k: int) -> None:
        """After a resynchronisation to step k (the vehicle shell moves its boundary)."""

    def _future_plausible(self, k: int) -> bool:
        """Real time: whether a signed SAMPLE of step k beyond `step_sync.WINDOW` is one the plant
        can have reached: at most the wall time since this run's handshake, in steps, and
        REALTIME_SLACK more (a real-time plant starts its step 0 after the handshake and never
        runs ahead of the wall clock: it sleeps to each step's deadline, and after a stall it
        only falls behind). Such a sample is answered at once: samples lost in a stall or pushed
        out of the ring by a flood are not a forgery, and the RESYNC_AFTER consecutive ones the
        rule of lockstep waits for never came while a flood scattered the real ones (each one
        before them refused: silences of 0.1 s and more, the plant cut the thrust). A key
        holder's step beyond it is refused as before; one within it moves this shell past the
        plant by at most what the plant lost to its own stalls, plus REALTIME_SLACK. (A bound
        from this shell's own last step was tried: an autopilot 400 steps behind its plant found
        the plant's samples implausible.) Lockstep: never (the plant waits for each answer)."""
        if self.clock != Clock.REALTIME or self._run_wall is None:
            return False
        return k <= (time.perf_counter() - self._run_wall) / self.Ts + REALTIME_SLACK

    def _plant_status(self, st: wire.Status) -> None:
        if st.source != Source.PLANT:
            return
        if st.state == State.HANDSHAKE:
            if self.run_id == 0:
                self.run_id, self.clock = st.run, st.clock
                self._run_wall = time.perf_counter()  # before the plant's step 0 (`_future_plausible`)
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
        refuse it); a paper flight ends with an error."""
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
