"""The plant shell's two flight loops (a mixin of `sitl.plant_process.PlantShell`).

lockstep (`_fly_lockstep`)
    publish the sample of step k, block until the command answering it arrives, step; the
    step itself is one compiled call (`sitl.cycle.command_cycle`: check the command's header
    and tag, apply it, integrate, ground, record, measure and sign the next sample).
real time (`_fly_realtime`)
    publish the sample of step k, sleep to its deadline, take whatever commands came
    (`_take_commands`); if the newest is more than `max_lag` behind, wait for a newer one
    (`_await_answer`: the clock stretched, at most `hold_time`); apply the newest one or, after
    `hold_time` of silence, zero thrust (`_hold_or_cut`), step (`sitl.cycle.plant_cycle`).

Both publish ground truth in blocks, stop one step after the state left its bounds, and
leave the unfinished block and the run's figures behind however they end. They use the
shell's state (plant, recorder, inbox, publishers, counters) and its message handlers.
"""
from __future__ import annotations

import itertools
import time

import numpy as np

from quadwire import mac, step_sync, transport, wire
from quadwire.compiled import bound
from quadwire.wire import State
from sitl.cycle import BAD_TAG_COMMAND, REFUSED_COMMAND, STALE_COMMAND, command_cycle, plant_cycle
from sitl.plant import bounds_status, describe_divergence

_F8 = np.dtype("<f8")
WAIT_TICK = 0.005
"""Real time with `max_lag`: wall seconds between the inbox's ticks, which wake a wait for the
autopilot (`FlightLoops._await_answer`): its end past the hold time comes at most this late [s]."""
WAIT_RETRANSMIT_S = 0.02
"""Real time, waiting for the autopilot: wall seconds between sends of the awaited step's sample [s]."""


class FlightLoops:
    """`_fly_lockstep` and `_fly_realtime` with their bookkeeping, for `PlantShell`."""

    def _sample_buffer(self):
        """The SAMPLE message the plant measures into: header, then the sample's floats."""
        msg = bytearray(wire.encode_sample(self.run_id, 0, np.zeros(wire.N_SENSOR)))
        return msg, np.frombuffer(msg, _F8, wire.N_SENSOR, wire.OFF_PAYLOAD)

    def _sensor_sender(self):
        """``send(k)``: the raw sensors of step k (`sitl.sensors.SensorModel.update` on the
        plant's state, measured into a SENSORS message in place), signed and published; None
        without sensors."""
        model = self.sensors
        if model is None:
            return None
        msg = bytearray(wire.encode_sensors(self.run_id, 0, model.raw))
        model.attach(np.frombuffer(msg, _F8, wire.N_RAW_SENSOR, wire.OFF_PAYLOAD))
        update, state, put = model.update, self.plant.state, self.pub_sensors.put
        set_k, sign = wire.HEADER_K.pack_into, self.key.sign_in_place
        take = self._take_sensor_fault

        def send(k: int) -> None:
            for _ in range(transport.FORWARD_CAPACITY):  # one sent before this step's command came first
                if (fault := take()) is None:
                    break
                self._k = k
                self._take_routed(fault, self.keys.sensor_fault)
            update(state, k)
            set_k(msg, wire.OFF_K, k)
            sign(msg)
            put(msg)
        return send

    def _fly_lockstep(self) -> None:
        plant, rec, cfg = self.plant, self.recorder, self.cfg
        msg, sample = self._sample_buffer()
        self._sample_msg = msg
        msg_u8 = np.frombuffer(msg, np.uint8)
        mem, state = plant.memory, plant.state
        take_noise_rows = plant.take_noise_rows
        recv = self.inbox.recv
        put = self.pub_sample.put
        other = self._other
        take_fault, fault_in = self._take_fault, self._fault_in
        rows, block = rec.rows, rec.block
        run_id = self.run_id
        ground = bool(cfg.ground)
        cycle = bound(command_cycle, run_id, self.key.words, ground, mem, rows, msg_u8,
                      then=(bytes(wire.COMMAND_SIZE), 0, 0, np.zeros((1, 9)), 0))  # each step's types
        pace = cfg.speed > 0
        wall_step = plant.config.Ts / cfg.speed if pace else 0.0
        perf = time.perf_counter
        stop_at = 0 if bounds_status(state) else -1
        plant.measure(sample)  # the sample of step 0; each cycle measures the next one (and signs it)
        self.key.sign_in_place(msg)
        cpu_start = time.process_time()
        t_start = perf()
        t_pace = t_start
        k = n = 0
        noise, row, rows_left = take_noise_rows()
        pending_eff, efficiencies_due = self.faults.pending, self.faults.due  # queued in place
        send_sensors = self._sensor_sender()
        try:
            for k in self._steps():
                if pending_eff:
                    plant.k = self._k = k
                    efficiencies_due()
                put(msg)
                if send_sensors is not None:
                    send_sensors(k)
                if not rows_left:
                    noise, row, rows_left = take_noise_rows()
                while True:
                    m = recv()
                    buf = m.payload.to_bytes()
                    fault = take_fault()  # one sent with this command came before it
                    if fault is not None:
                        plant.k = self._k = k
                        fault_in(fault)
                    status = cycle(buf, k, n, noise, row)
                    if status >= 0:
                        break
                    if status == STALE_COMMAND:
                        self.stale += 1
                    elif status == REFUSED_COMMAND:
                        self._refused(buf, m, k)
                    elif status == BAD_TAG_COMMAND:
                        self._bad_tag(m)
                    else:
                        plant.k = self._k = k  # for what the message does (faults, reports)
                        other(buf, m)
                row += 1
                rows_left -= 1
                if pace:
                    t_pace += wall_step
                    lag = t_pace - perf()
                    if lag > 0:
                        time.sleep(lag)
                    elif lag < -0.05:
                        t_pace = perf()  # after a pause: no catch-up burst
                n += 1
                if n == block:
                    rec.n, n = n, 0
                    self._publish_truth()
                if k == stop_at:
                    self._diverged(self._stop_status, k)
                    break
                if status and stop_at < 0:
                    stop_at, self._stop_status = k + 1, status
        finally:
            plant.k = self._k = k
            plant.give_back_noise(rows_left)
            self._loop_ended(k, n, t_start, cpu_start)
        plant.k = self._k = self.steps_done
        self._flush_truth()

    def _fly_realtime(self) -> None:
        plant, rec, cfg = self.plant, self.recorder, self.cfg
        Ts = plant.config.Ts
        msg, sample = self._sample_buffer()
        self._sample_msg = msg
        set_k = wire.HEADER_K.pack_into
        put = self.pub_sample.put
        take_commands, hold_or_cut = self._take_commands, self._hold_or_cut
        rows, block = rec.rows, rec.block
        perf = time.perf_counter
        sleep = time.sleep
        held = np.zeros(wire.N_COMMAND)
        held_bytes = memoryview(held).cast("B")
        zero = np.zeros(wire.N_COMMAND)
        cycle = bound(plant_cycle, plant.memory, bool(cfg.ground), rows, sample,
                      then=(held, 0, 0, np.zeros((1, 9)), 0))  # each step's types
        sign = bound(mac.sign, np.frombuffer(msg, np.uint8), self.key.words)
        take_noise_rows = plant.take_noise_rows
        pending_eff, efficiencies_due = self.faults.pending, self.faults.due
        latest_k = -1
        stop_at = 0 if bounds_status(plant.state) else -1
        plant.measure(sample)  # the sample of step 0; each cycle measures the next one
        noise, row, rows_left = take_noise_rows()
        cpu_start = time.process_time()
        t_start = perf()
        t0 = t_start
        last_heard = t_start
        self._cut = False
        next_tick = t_start + 0.05
        k = n = 0
        send_sensors = self._sensor_sender()
        max_lag = round(cfg.max_lag / Ts) if cfg.max_lag else 2**62
        hold_time = cfg.hold_time
        if cfg.max_lag:
            self.inbox.tick_period = WAIT_TICK  # what bounds a wait past the hold time
        try:
            for k in self._steps():
                plant.k = self._k = k
                if pending_eff:
                    efficiencies_due()
                set_k(msg, wire.OFF_K, k)
                sign()
                put(msg)
                if send_sensors is not None:
                    send_sensors(k)
                if not rows_left:
                    noise, row, rows_left = take_noise_rows()
                deadline = t0 + (k + 1) * Ts
                now = perf()
                if deadline > now:
                    sleep(deadline - now)
                elif now - deadline > 0.05:
                    self.overruns += 1
                    t0 = now - (k + 1) * Ts  # the plant itself was stalled: no catch-up burst
                heard, latest_k = take_commands(k, latest_k, held_bytes)
                now = perf()
                if heard:
                    last_heard = now
                if k - latest_k > max_lag and latest_k >= 0 and now - last_heard <= hold_time:
                    latest_k, last_heard, waited = self._await_answer(k, latest_k, last_heard, held_bytes)
                    t0 += waited  # the clock stretched: the steps after it are not a catch-up burst
                    now = perf()
                command = held if hold_or_cut(k, now - last_heard, latest_k) else zero
                if now >= next_tick:
                    next_tick = now + 0.05
                    self._tick()
                status = cycle(command, k, n, noise, row)
                row += 1
                rows_left -= 1
                n += 1
                if n == block:
                    rec.n, n = n, 0
                    self._publish_truth()
                if k == stop_at:
                    self._diverged(self._stop_status, k)
                    break
                if status and stop_at < 0:
                    stop_at, self._stop_status = k + 1, status
        finally:
            plant.k = self._k = k
            plant.give_back_noise(rows_left)
            self._loop_ended(k, n, t_start, cpu_start)
        plant.k = self._k = self.steps_done
        self._flush_truth()

    def _take_commands(self, k: int, latest_k: int, held_bytes) -> tuple[bool, int]:
        """Real time: every message waiting, without blocking. The newest command of this run
        for a step up to k goes into `held_bytes` (its payload); the rest as in lockstep.

        Returns
        -------
        heard : bool
            A command of this run came (on time or late).
        latest_k : int
            The step of the newest command held.
        """
        heard = on_time = False
        for _ in range(transport.FORWARD_CAPACITY):  # a flood of faults waits for the next step
            if (fault := self._take_fault()) is None:
                break
            self._fault_in(fault)
        take, try_recv = self._take_command, self.inbox.try_recv
        for _ in range(transport.INBOX_CAPACITY):  # at most the ring's depth: a flood cannot hold the step
            if (m := try_recv()) is None:
                break
            sync, latest_k = take(m, k, latest_k, held_bytes)
            if sync is not None:
                heard = True
                on_time = on_time or sync == step_sync.EXPECTED
        if not on_time:
            self.missing += 1
        return heard, latest_k

    def _take_command(self, m, k: int, latest_k: int, held_bytes) -> tuple[int | None, int]:
        """Real time: one message of the hot ring at step k (`_take_commands`, `_await_answer`):
        (its sync if it is a command of this run for a step up to k newer than the one held, else
        None; the step of the newest command held, whose payload is in `held_bytes`)."""
        buf = m.payload.to_bytes()
        sync = step_sync.message_sync(buf, wire.MsgType.COMMAND, wire.COMMAND_SIZE, self.run_id, k, self.key.words)
        if sync == step_sync.NOT_THIS_TYPE:
            self._other(buf, m)
        elif sync == step_sync.BAD_TAG:
            self._bad_tag(m)
        elif sync == step_sync.FOREIGN:
            self.stale += 1
        elif sync > 0 or sync == step_sync.INVALID or sync == step_sync.FUTURE:
            self._refused(buf, m, k)  # a step not sampled yet cannot be answered
        else:
            if sync != step_sync.EXPECTED:
                self.late += 1
            kc = wire.HEADER_K.unpack_from(buf, wire.OFF_K)[0]
            if kc > latest_k:  # the newest command is the one to hold, and the autopilot's progress
                latest_k = kc
                held_bytes[:] = memoryview(buf)[wire.OFF_PAYLOAD:]
                return sync, latest_k
            # not newer than the one held (a repeat of an older answer): counted late, not heard,
            # or an autopilot answering the plant's retransmits with it would keep the plant
            # waiting past the hold time (`_await_answer`)
        return None, latest_k

    def _await_answer(self, k: int, latest_k: int, last_heard: float, held_bytes) -> tuple[int, float, float]:
        """Real time, step k, the newest command held (of step `latest_k`) more than `max_lag`
        behind: wait for a newer one, blocked on the hot ring (its ticks, WAIT_TICK, wake it),
        the sample of step k sent again every WAIT_RETRANSMIT_S (a lost answer is answered
        again: the autopilot repeats the command of a step it answered); ends when a command
        within `max_lag` came or the autopilot has been silent `hold_time` (wall: `_hold_or_cut`
        then cuts the thrust, as without the wait). Returns (latest_k, last_heard, the wall
        seconds waited).

        Why (issue 22): starved of CPU (a loaded host: the plant's and the autopilot's threads
        waited 80 % of the wall time on the run queue at load 9; the 200k flood's sender takes a
        core of the two), the autopilot fell 23-32 steps behind and more, and a free-running plant
        flew those steps on its last command: a delay past the cascade's 30 ms margin, and the
        hover fell. PX4's SITL flies lockstep for this reason, Gazebo lowers its real-time factor:
        here the plant's clock stretches while the autopilot is behind but alive, and a stopped one
        is cut after the hold time as before."""
        perf, recv, take = time.perf_counter, self.inbox.recv, self._take_command
        max_lag = round(self.cfg.max_lag / self.plant.config.Ts)
        hold = self.cfg.hold_time
        start = perf()
        next_retransmit = start + WAIT_RETRANSMIT_S
        while k - latest_k > max_lag:
            now = perf()
            if now - last_heard > hold:
                break
            if now >= next_retransmit:
                next_retransmit = now + WAIT_RETRANSMIT_S
                self.pub_sample.put(self._retransmit_bytes())
                self.retransmits += 1
            sync, latest_k = take(recv(), k, latest_k, held_bytes)
            if sync is not None:
                last_heard = perf()
        waited = perf() - start
        self.waits += 1
        self.waited_s += waited
        return latest_k, last_heard, waited

    def _hold_or_cut(self, k: int, silent: float, latest_k: int) -> bool:
        """Real time: whether step k applies the held command (True) or zero thrust: a
        controller silent for more than `hold_time` [s, wall] with no command for step k
        gets its thrust cut until it speaks again; both changes are said and published. Not
        before its first answer: the held command is zero until then (nothing to cut), and a
        cut said then would only raise the autopilot's stall alarm at the start of the run.

        With `max_lag` the plant's clock stretches while it waits for the controller, so the
        silence must pass the hold time on both clocks: wall seconds and simulated ones (the
        steps since the newest command). A stopped controller is cut after the hold time of wall
        time (the wait ends there) and as much simulated (the plant then runs on it); a starved
        one that answers now and then is waited for, never cut at a simulated instant (the 200k
        flood at load 8-9: silences of 0.1-0.35 s wall, the plant 231 steps on in 5.4 s)."""
        hold = self.cfg.hold_time
        simulated = (k - latest_k) * self.plant.config.Ts
        cut = silent > hold and 0 <= latest_k < k and (not self.cfg.max_lag or simulated > hold)
        if cut != self._cut:
            self._cut = cut
            t = k * self.plant.config.Ts
            if cut:
                clocks = f" ({silent:.3f} s wall, {simulated:.3f} s simulated)" if self.cfg.max_lag else ""
                text = (f"autopilot silent for {min(silent, simulated) if self.cfg.max_lag else silent:.3f} s "
                        f"(> hold time {hold:g} s): thrust cut at t = {t:.3f} s{clocks}")
            else:
                text = f"autopilot back at t = {t:.3f} s: commands applied again"
            self.say(text)
            self.publish_status(State.THRUST_CUT if cut else State.RUNNING, text)
        return not cut

    def _steps(self):
        """The steps to fly: n_steps of them, or without end (vehicle mode until stopped)."""
        return range(self.cfg.n_steps) if self.cfg.n_steps is not None else itertools.count()

    def _loop_ended(self, k: int, n: int, t_start: float, cpu_start: float) -> None:
        """After either loop, however it ended: keep the rows of the unfinished block, count
        the steps (k the last one begun), and take the run's wall and CPU time."""
        if n:
            self.recorder.n = n
        self.steps_done = k + 1 if self.cfg.n_steps != 0 else 0
        self.t_run_start = t_start
        self.wall_run = time.perf_counter() - t_start
        self.cpu_run = time.process_time() - cpu_start

    def _diverged(self, status: int, k: int) -> None:
        self.divergence = describe_divergence(status, k * self.plant.config.Ts)

    def _publish_truth(self) -> None:
        if self.stream is not None:
            self.block_wall.append(time.perf_counter())
        k0, rows = self.recorder.take()
        if len(rows):
            self.pub_truth.put(self.key.sign(wire.encode_truth(self.run_id, k0, rows)))

    def _flush_truth(self) -> None:
        if self.recorder.n:
            self._publish_truth()
