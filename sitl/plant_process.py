"""The plant process: the simulated quadrotor of `sitl.plant` behind Zenoh.

Each 1 ms step k it publishes the sensor sample of step k (`sitl/sample`) and applies the
command that answers it (`fc/command`). Two clocks:

lockstep
    step k+1 happens only after the command answering step k arrived: as fast as possible,
    or paced to a speed factor (1 = real time, 10 = ten times faster). The trajectory is
    the in-process runner's (`gcs_tools.simulate.simulate`) to the bit, whatever the pacing,
    the machine load or a pause of either process. A sample left unanswered for
    `retransmit` seconds is sent again (the controller answers a repeat with the command it
    already computed); the plant says it is waiting every `wait_report` seconds.
real time
    steps on the wall clock; applies the latest command it has, counts the commands that
    came after their step's deadline (late) and the steps whose command did not come in time
    (missing). It runs at most `max_lag` ahead of the newest command it has, else waits for
    one (its clock stretched). A controller silent for longer than `hold_time` (wall and, with
    `max_lag`, simulated) gets its last command held, then the thrust cut (all four command
    entries zero) until it speaks again.

Faults (`sitl/fault`) act from their t_on (simulation time), or from the next step when
marked immediate. Ground truth goes out on `sitl/truth` in blocks of `truth_every` rows.

Two things to fly:

paper flight (`serve` with a paper flight's plant, from `gcs_tools.split_paper_flight`)
    the scenario's plant (initial state, fault, no ground), for its duration: the paper's
    flights, bit-identical with the in-process runner in lockstep.
vehicle (`sitl plant`)
    the MAVLink vehicle's plant, as `gcs_tools.standalone` builds it: on the ground at rest at the
    origin, flat ground (`sitl.ground`) applied after every step, rotor limits at
    ``--omega-max`` (1000 rad/s, so motor faults act; ``--no-rotor-limits`` is the paper's
    plant mode), running until stopped (or for ``--duration``).

Start: a handshake (the plant offers a run id until the controller echoes it in a READY
status), because Zenoh 1.x drops puts made in the first ~0.6 s of a session. End: a DONE
status, held until the controller acknowledges it (at most 1 s).

Exit status: 0 done, 4 diverged, 130 interrupted (SIGINT/SIGTERM), 2 usage, 1 error.
"""
from __future__ import annotations

import argparse
import gc
import math
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from quadwire import cli, mac, plant_options, routing, step_sync, transport, wire
from quadwire.plant_config import PlantConfigError
from quadwire.transport import Interrupted
from quadwire.wire import Clock, PlantMode, Source, State
from sitl.cycle import (
    FaultSchedule,
    FlightRecorder,
    RowStream,
    read_rows,
    rows_to_arrays,
    warm_up,
)
from sitl.plant import VEHICLE_OMEGA_MAX, Plant, vehicle_plant
from sitl.plant_args import add_plant_arguments  # noqa: F401  (re-exported: `sitl plant`'s options)
from sitl.plant_loops import FlightLoops
from sitl.sensors import SensorModel, vehicle_sensors

__all__ = ["VEHICLE_OMEGA_MAX", "PlantRunConfig", "PlantShell", "add_plant_arguments", "build_parser",
           "main", "serve", "vehicle_plant", "vehicle_sensors"]

EXIT_DONE, EXIT_ERROR, EXIT_USAGE, EXIT_DIVERGED, EXIT_INTERRUPTED = 0, 1, 2, 4, 130

@dataclass(frozen=True)
class PlantRunConfig:
    """How the plant process runs (wall-clock parameters are about the other process).

    Attributes
    ----------
    n_steps : int or None
        Steps to fly (None: until stopped).
    clock : Clock
        LOCKSTEP or REALTIME.
    speed : float
        Lockstep pacing factor (0: as fast as possible). Real time is 1.
    hold_time : float
        Real time: wall seconds a silent controller's last command is held before the
        thrust is cut [s].
    max_lag : float
        Real time: simulation seconds the plant may run ahead of the newest command it has;
        further ahead it waits for one (`FlightLoops._await_answer`: its clock stretched, the
        wait bounded by `hold_time`, after which the silent controller's thrust is cut as
        before). 0: free-running, however far behind the controller is.
    wait_report : float
        Wall seconds between "still waiting" reports [s].
    retransmit : float
        Lockstep: wall seconds before an unanswered sample is sent again [s].
    truth_every : int
        Rows per ground-truth message.
    await_truth : bool
        Start only once something subscribes to the ground truth (loggers, tests).
    status_every : float
        Wall seconds between RUNNING status messages [s].
    ground : bool
        Apply `sitl.ground.ground_contact` after every step (vehicle mode).
    mode : PlantMode
        What the plant flies (a field of its status, read by the controller's handshake).
    what : str
        The same for people: the handshake's text after `wire.PLANT_OFFER`.
    """

    n_steps: int | None
    clock: Clock = Clock.REALTIME
    speed: float = 1.0
    hold_time: float = 0.1
    max_lag: float = 0.003
    wait_report: float = 3.0
    retransmit: float = 0.25
    truth_every: int = 100
    await_truth: bool = False
    status_every: float = 0.5
    ground: bool = False
    mode: PlantMode = PlantMode.UNKNOWN
    what: str = ""

    def __post_init__(self):
        if self.clock not in (Clock.LOCKSTEP, Clock.REALTIME):
            raise ValueError("clock must be LOCKSTEP or REALTIME")
        if not 0 <= self.max_lag < math.inf:
            raise ValueError("max_lag must be >= 0 (0: free-running)")
        if self.speed < 0 or not math.isfinite(self.speed):
            raise ValueError("speed must be >= 0 (0: as fast as possible)")
        if not 1 <= self.truth_every <= wire.TRUTH_MAX_ROWS:
            raise ValueError(f"truth_every must be in [1, {wire.TRUTH_MAX_ROWS}]")


# --------------------------------------------------------------------------- the shell

class PlantShell(FlightLoops, routing.InboxRouting):
    """Steps a `Plant` against a flight controller on the other side of Zenoh.

    Parameters
    ----------
    session : zenoh.Session
    keys : wire.Keys
    plant : Plant
    config : PlantRunConfig
    log_path : str, optional
        Write the flight (arrays of `FlightLog`, plus run figures) to this .npz file.
    out : callable
        Where report lines go (default: print to stdout).
    key : quadwire.mac.BusKey, optional
        The run key: every message sent is signed, every one received checked (None:
        unauthenticated).
    sensors : sitl.sensors.SensorModel, optional
        The plant's raw sensors, published each step on `sitl/sensors` (SENSORS) after the
        sample; SENSOR_FAULTs act on them (None: no raw sensors, the paper's plant).
    """

    HOT_TYPE = wire.MsgType.COMMAND
    """What the hot key carries (`quadwire.routing.InboxRouting`): the controller's answers."""

    def __init__(self, session, keys: wire.Keys, plant: Plant, config: PlantRunConfig,
                 log_path: str | None = None, out=None, key: mac.BusKey | None = None,
                 sensors: SensorModel | None = None):
        self.session = session
        self.sensors = sensors
        self.key = key or mac.BusKey(None)
        self._fault_nonces: set[int] = set()
        """Nonces of the FAULTs applied in this run (authenticated: a replay is refused)."""
        self.keys = keys
        self.plant = plant
        self.cfg = config
        self.log_path = log_path
        self.out = out or transport.say_line
        self.run_id = int.from_bytes(os.urandom(4), "little") or 1
        self.lockstep = config.clock == Clock.LOCKSTEP
        self.state = State.STARTING
        self._state_text = ""
        self.bad = wire.BadMessages()
        self.late = self.missing = self.retransmits = self.stale = self.overruns = 0
        self.waits, self.waited_s = 0, 0.0
        """Real time: steps the plant waited at for the autopilot (`max_lag`), and the wall time it waited [s]."""
        self.fc_alive = False
        self.fc_seen = False
        self.fc_done = False
        self.fc_ready = False
        self.fc_state = None
        self.faults = FaultSchedule(plant)
        self._wait_k = -1
        self._wait_since = 0.0
        self._wait_reported = 0.0
        self._last_status = 0.0
        self._sample_msg = b""
        self._retx_this_step = 0
        self._cut = False
        """Real time: the thrust is cut (the controller was silent past hold_time)."""
        self._stop_status = 0
        self._k = 0
        self.t_run_start = 0.0
        """time.perf_counter() (CLOCK_MONOTONIC, the same in every process) when the flight began [s]."""
        self.block_wall = []
        """time.perf_counter() at the end of each block of truth rows (with a log) [s]."""
        self.wall_run = 0.0
        self.cpu_run = 0.0
        """CPU time of this process (all its threads, Zenoh's included) during the flight [s]."""
        self.steps_done = 0
        self.divergence = ""

        self.pub_sample = transport.control_publisher(session, keys.sample)
        self.pub_truth = transport.data_publisher(session, keys.truth)
        self.pub_status = transport.data_publisher(session, keys.plant_status)
        self.pub_sensors = transport.data_publisher(session, keys.sensors) if sensors is not None else None
        # Inbox first, forwarders after: a controller that hears our handshake has our
        # command subscription declared already (declarations travel in order).
        self.inbox = transport.Inbox(session, keys.command)
        self._take_fault = self.inbox.forward(keys.fault, wire.MsgType.FAULT)
        """The next FAULT waiting, or None: both loops look at every step, before it is
        integrated (a fault sent with a command arrives before it, on the same link)."""
        self._take_sensor_fault = self.inbox.forward(keys.sensor_fault, wire.MsgType.SENSOR_FAULT)
        """The next SENSOR_FAULT waiting, or None (taken at every step, as FAULTs)."""
        self.inbox.forward(keys.fc_status, wire.MsgType.STATUS)
        self._fc_status_k = -1
        """Step of the newest autopilot status taken in this run (`step_sync.status_fresh`)."""
        self.inbox.watch_liveliness(keys.fc_alive)
        self.token = session.liveliness().declare_token(keys.plant_alive)
        self.routes = {wire.MsgType.STATUS: lambda buf: self._fc_status(wire.decode_status(buf)),
                       wire.MsgType.FAULT: self._fault, wire.MsgType.SENSOR_FAULT: self._sensor_fault,
                       wire.MsgType.COMMAND: self._stale_command}
        self.stream = RowStream(stream_path(log_path)) if log_path else None
        """The flight streamed to disk as it is flown (`sitl.cycle.RowStream`): bounded memory,
        a SIGKILL loses at most the unfinished block; `write_log` turns it into the .npz."""
        self.recorder = FlightRecorder(config.truth_every, keep=False, initial_state=plant.state,
                                       stream=self.stream)

    # ----------------------------------------------------------------- reporting

    def say(self, line: str) -> None:
        self.out(line)

    def publish_status(self, state: State | None = None, text: str = "") -> None:
        """Publish the plant's STATUS; a periodic one (`state` None) repeats the text of the
        last change of state, so a reader that first hears a THRUST_CUT periodically still
        learns why."""
        if state is not None:
            self.state = state
            self._state_text = text
        else:
            text = text or self._state_text
        pc = self.plant.config
        self.pub_status.put(self.key.sign(wire.encode_status(wire.Status(
            Source.PLANT, self.state, self.run_id, self._k, self._k * pc.Ts,
            self.cfg.clock, self.cfg.speed if self.lockstep else 1.0, self.late, self.missing,
            self.bad.total, self.retransmits, self.cfg.n_steps or 0, text, self.cfg.mode, pc.Ts,
            pc.omega_max, pc.rotor_limits, self.cfg.ground,
            pc.to_json() if self.state == State.HANDSHAKE else "", self.sensors is not None))))
        self._last_status = time.perf_counter()

    # ----------------------------------------------------------------- messages other than commands

    def _fault_in(self, buf) -> None:
        """A FAULT taken at a step (`_take_fault`); an unsigned one only counted after the first
        (`routing.InboxRouting._take_routed`: a flood on the fault key costs its tag checks)."""
        self._take_routed(buf, self.keys.fault)

    def _fault(self, buf) -> None:
        """A FAULT (signed): applied if it is addressed to this run (or to any, run 0)."""
        run, fault = wire.decode_fault(buf)
        if run in (0, self.run_id):
            self._check_fault_nonce(buf)
            self.say(self.faults.apply(fault))
        else:
            self.say(f"ignored a fault addressed to run {run:08x} (this is run {self.run_id:08x})")

    def _stale_command(self, buf) -> None:
        """A COMMAND for another step than the awaited one (validated, then counted)."""
        wire.decode_command(buf)
        self.stale += 1

    def _peer_alive(self) -> None:
        self.fc_alive = self.fc_seen = True

    def _peer_lost(self) -> None:
        if self.fc_alive and self.state in (State.RUNNING, State.THRUST_CUT):
            self.say(self._autopilot_lost_text())
        self.fc_alive = False

    def _sensor_fault(self, buf) -> None:
        """A SENSOR_FAULT: the sensor model's failure set from the next step (or its t_on)."""
        run, fault = wire.decode_sensor_fault(buf)
        if run not in (0, self.run_id):
            self.say(f"ignored a sensor fault addressed to run {run:08x} (this is run {self.run_id:08x})")
            return
        if self.sensors is None:
            raise wire.WireError("content", "SENSOR_FAULT for a plant without sensors")
        self._check_fault_nonce(buf)
        try:
            if fault.satellites is not None:   # SIM_GPS_USED: the receiver's satellites, from the next step
                self.say(self.sensors.set_satellites(fault.satellites))
                return
            self.say(self.sensors.inject(fault.unit, fault.failure, self._k, None if fault.immediate else fault.t_on))
        except ValueError as e:
            raise wire.WireError("content", f"SENSOR_FAULT refused: {e}") from None

    def _autopilot_lost_text(self) -> str:
        """What the plant says, and does, when the autopilot's liveliness token vanishes in flight
        (its process died, or a token of another session on the key went): the rule of its
        clock, the same as for an autopilot that went silent (only its commands count)."""
        t = self._k * self.plant.config.Ts
        rule = ("the simulation holds at this step until a command answers it" if self.lockstep else
                f"its last command is held {self.cfg.hold_time:g} s, then the thrust cut until it speaks again")
        return f"autopilot lost (its liveliness token vanished) at t = {t:.3f} s, step {self._k}: {rule}"

    def _check_fault_nonce(self, buf) -> None:
        """Authenticated: each FAULT nonce (its k) acts once a run; WireError("replay") else."""
        if not self.key.authenticated:
            return
        nonce = wire.HEADER_K.unpack_from(buf, wire.OFF_K)[0]
        if nonce in self._fault_nonces:
            raise wire.WireError("replay", f"FAULT with nonce {nonce:#x}, applied already in this run")
        self._fault_nonces.add(nonce)

    def _refused(self, buf, msg, k: int) -> None:
        """A COMMAND of this run that fails the trust checks (`step_sync`): dropped, counted,
        reported once per kind; never applied, never held."""
        kc = wire.HEADER_K.unpack_from(buf, wire.OFF_K)[0]
        if kc > k:
            e = wire.WireError("future", f"COMMAND for step {kc}, not sampled yet (step {k})")
        else:
            e = wire.WireError("invalid", f"COMMAND for step {kc} with a value that is not finite or beyond "
                                          f"{step_sync.VALUE_LIMIT:g}")
        self._note_bad(self.inbox.origin(msg), e)

    def _fc_status(self, st: wire.Status) -> None:
        """An autopilot status: one of another run (its STARTING, before the handshake) only
        says it is there; one of this run acts only if fresh (`step_sync.status_fresh`: no
        older than the newest taken, within STATUS_WINDOW steps of this step), else
        WireError("stale")."""
        if st.source != Source.FC:
            return
        self.fc_seen = True
        if st.run != self.run_id:
            return
        if not step_sync.status_fresh(st.k, self._k, self._fc_status_k):
            raise wire.WireError("stale", f"STATUS {st.state.name} of step {st.k}: not fresh at step "
                                          f"{self._k} (newest taken: {self._fc_status_k})")
        self._fc_status_k = st.k
        if st.state == State.READY and st.run == self.run_id:
            self.fc_ready = True
        elif st.state == State.DONE and st.run == self.run_id:
            self.fc_done = True
        if st.state != self.fc_state and st.state in (State.FAILSAFE, State.ERROR, State.STOPPED):
            self.say(f"autopilot reports {st.state.name}: {st.text}")
        self.fc_state = st.state

    def _tick(self) -> None:
        self._drain()
        now = time.perf_counter()
        if self.inbox.refused and (line := self.inbox.report_refused()):
            self.say(line)
        if self.state == State.RUNNING and self.lockstep:
            if self._wait_k != self._k:
                self._wait_k, self._wait_since, self._wait_reported = self._k, now, now
                self._retx_this_step = 0
            else:
                waited = now - self._wait_since
                if waited >= self.cfg.retransmit * (1 + self._retx_this_step):
                    self.pub_sample.put(self._retransmit_bytes())
                    self.retransmits += 1
                    self._retx_this_step += 1
                if now - self._wait_reported >= self.cfg.wait_report:
                    self._wait_reported = now
                    who = "alive" if self.fc_alive else "gone"
                    text = (f"lockstep: waiting {waited:.1f} s for the command answering step "
                            f"{self._k} (t = {self._k * self.plant.config.Ts:.3f} s); autopilot {who}")
                    self.say(text)
                    self.publish_status(State.WAITING, text)
                    self.state, self._state_text = State.RUNNING, ""
                    return
        if now - self._last_status >= self.cfg.status_every and self.state in (State.RUNNING, State.THRUST_CUT):
            self.publish_status()

    def _retransmit_bytes(self) -> bytes:
        b = bytearray(self._sample_msg)
        wire.HEADER_FLAGS.pack_into(b, wire.OFF_FLAGS, wire.SAMPLE_RETRANSMIT)
        self.key.sign_in_place(b)
        return bytes(b)

    # ----------------------------------------------------------------- handshake

    def handshake(self) -> None:
        """Offer the run until the controller echoes it (and, if asked, a truth subscriber is there)."""
        self.inbox.start_ticker(0.05)
        start = last_offer = last_report = time.perf_counter()
        offer = wire.PLANT_OFFER + (f": {self.cfg.what}" if self.cfg.what else "")
        self.publish_status(State.HANDSHAKE, offer)
        while not (self.fc_ready and (not self.cfg.await_truth or self.pub_truth.matching_status.matching)):
            msg = self.inbox.recv()
            buf = msg.payload.to_bytes()
            if len(buf) == wire.COMMAND_SIZE and buf[wire.OFF_TYPE] == wire.MsgType.COMMAND:
                continue  # a controller answering an earlier run
            self._other(buf, msg)
            now = time.perf_counter()
            if now - last_offer >= 0.1:
                last_offer = now
                self.publish_status(State.HANDSHAKE, offer)
            if now - last_report >= self.cfg.wait_report:
                last_report = now
                self.say(f"waiting {now - start:.0f} s for the autopilot"
                         + (" and a ground-truth subscriber" if self.cfg.await_truth else ""))
        self.say(f"autopilot ready after {time.perf_counter() - start:.2f} s; "
                 f"run {self.run_id:08x}, {self._describe_clock()}, "
                 + (f"{self.cfg.n_steps} steps" if self.cfg.n_steps is not None else "until stopped"))

    def _describe_clock(self) -> str:
        if not self.lockstep and self.cfg.max_lag:
            return f"real time (at most {self.cfg.max_lag * 1e3:g} ms ahead of the autopilot's answers)"
        if not self.lockstep:
            return "real time (free-running)"
        return "lockstep, as fast as possible" if self.cfg.speed == 0 else f"lockstep at {self.cfg.speed:g}x"

    # ----------------------------------------------------------------- the loops

    def run(self) -> int:
        """Handshake, fly, report; returns the exit status."""
        code = EXIT_DONE
        try:
            self.handshake()
            self.publish_status(State.RUNNING)
            gc.collect()
            gc.freeze()
            gc.disable()
            try:
                if self.lockstep:
                    self._fly_lockstep()
                else:
                    self._fly_realtime()
            finally:
                gc.enable()
            if self.divergence:
                code = EXIT_DIVERGED
                self.say(f"flight diverged: {self.divergence}")
            self._finish(State.DONE, self._summary())
        except Interrupted as e:
            code = EXIT_INTERRUPTED
            self._flush_truth()
            self._finish(State.STOPPED, f"interrupted ({e}) at step {self._k}", wait_ack=False)
        if self.log_path:
            self.write_log()
        return code

    # ----------------------------------------------------------------- the end

    def _summary(self) -> str:
        Ts = self.plant.config.Ts
        sim = self.steps_done * Ts
        rate = self.steps_done / self.wall_run if self.wall_run > 0 else float("nan")
        text = (f"{self._describe_clock()}: {self.steps_done} steps ({sim:.3f} s simulated) in "
                f"{self.wall_run:.3f} s wall: {sim / self.wall_run if self.wall_run > 0 else float('nan'):.2f}x "
                f"real time, {rate:.0f} steps/s")
        if self.lockstep:
            text += f"; retransmits {self.retransmits}"
        else:
            text += f"; late {self.late}, missing {self.missing}, overruns {self.overruns}"
            if self.cfg.max_lag:
                text += f", waited for the autopilot {self.waits} times ({self.waited_s:.3f} s)"
        cpu = f"; plant CPU {self.cpu_run / self.steps_done * 1e6:.1f} us/step" if self.steps_done else ""
        return text + f"; bad messages {self.bad.total}" + cpu

    def _finish(self, state: State, text: str, wait_ack: bool = True) -> None:
        self.say(text)
        self.publish_status(state, text)
        if wait_ack and self.fc_alive:
            end = time.perf_counter() + 1.0
            while not self.fc_done and time.perf_counter() < end:
                m = self.inbox.try_recv()
                if m is None:
                    self._drain()
                    time.sleep(0.005)
                    continue
                buf = m.payload.to_bytes()
                if not (len(buf) == wire.COMMAND_SIZE and buf[wire.OFF_TYPE] == wire.MsgType.COMMAND):
                    self._other(buf, m)

    def write_log(self) -> None:
        """The streamed rows and the run's figures as the .npz (written aside, then renamed:
        a kill while writing leaves the stream, `stream_path(log)`, which `read_log` reads)."""
        self.stream.close()
        arrays = rows_to_arrays(read_rows(self.stream.path))
        part = self.log_path + ".part"
        with open(part, "wb") as f:
            np.savez(f, **arrays, clock=int(self.cfg.clock), speed=self.cfg.speed,
                     t_start=self.t_run_start, block_wall=np.array(self.block_wall), wall_s=self.wall_run,
                     cpu_s=self.cpu_run, steps=self.steps_done, late=self.late, missing=self.missing,
                     retransmits=self.retransmits, overruns=self.overruns, bad_messages=self.bad.total,
                     waits=self.waits, waited_s=self.waited_s,
                     diverged=bool(self.divergence), divergence=self.divergence, run_id=self.run_id)
        os.replace(part, self.log_path)
        os.unlink(self.stream.path)

    def close(self) -> None:
        self.inbox.close()
        self.token.undeclare()
        if self.stream is not None:
            self.stream.close()


def stream_path(log_path: str) -> str:
    """Where the flight of `--log FILE` streams while it is flown (FILE.rows)."""
    return log_path + ".rows"


def read_log(log_path: str) -> dict:
    """A `--log` flight however the plant ended: the .npz if it was written, else the rows
    streamed so far (`gcs_tools.simulate.FlightLog` names; no run figures)."""
    if os.path.exists(log_path):
        with np.load(log_path) as f:
            return {k: f[k] for k in f.files}
    return rows_to_arrays(read_rows(stream_path(log_path)))


# --------------------------------------------------------------------------- command line

def clock_from_args(args) -> tuple[Clock, float]:
    if args.speed is not None:
        if not args.speed > 0:
            raise SystemExit("--speed must be positive")
        return Clock.LOCKSTEP, float(args.speed)
    if args.lockstep:
        return Clock.LOCKSTEP, 0.0
    return Clock.REALTIME, 1.0


def build_parser(prog: str = "sitl plant") -> argparse.ArgumentParser:
    p = cli.ArgumentParser(prog=prog, description="The plant half of the split SITL: the simulated "
                                "quadrotor, publishing a sensor sample per 1 ms step over Zenoh.")
    add_plant_arguments(p)
    p.add_argument("--wait-report", type=cli.number(0.1, 3600, unit="s"), default=3.0, metavar="S",
                   help="say what it waits for every S wall seconds (default 3)")
    p.add_argument("--cpu", type=cli.cpu, default=None, help="pin this process to one CPU")
    transport.add_zenoh_arguments(p)
    return p


def main(argv=None) -> int:
    """`sitl plant`: the vehicle's plant (on the ground, rotor limits) served over Zenoh."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config = plant_options.config_from_args(args)
    except PlantConfigError as e:
        parser.error(str(e))
    plant = vehicle_plant(args.seed, config)
    sensors = vehicle_sensors(plant, args.seed) if not args.no_sensors else None
    sensors_s = ", raw sensors" if sensors is not None else ""
    return serve(args, plant, None, PlantMode.VEHICLE,
                 f"vehicle mode ({config.describe()}{sensors_s}, ground at z = 0)", ground=True, sensors=sensors)


def serve(args, plant: Plant, n_steps: int | None, mode: PlantMode, what: str, ground: bool,
          sensors: SensorModel | None = None) -> int:
    """Serve `plant` over Zenoh with the options of `build_parser` until the flight ends.

    Parameters
    ----------
    plant : Plant
        The plant to fly (a paper flight's host builds its own, `gcs_tools.split_paper_flight`).
    n_steps : int or None
        Steps to fly (None: until stopped); `args.duration` overrides it.
    mode : PlantMode
        What the plant flies: the handshake's `mode` field (with the plant's rotor limits,
        omega_max and Ts, from `plant.config`).
    what : str
        The start-up line's description, also the handshake's text.
    ground : bool
        Rest the vehicle on flat ground at z = 0 after each step.
    sensors : SensorModel, optional
        Raw sensors to publish (`PlantShell`).
    """
    if args.cpu is not None:
        transport.pin_to_cpu(args.cpu)
    transport.use_one_zenoh_thread()
    warm_up(plant, args.truth_every)
    if sensors is not None:
        sensors.warm_up()
    Ts = plant.config.Ts
    if args.duration is not None:
        n_steps = int(round(args.duration / Ts))
    clock, speed = clock_from_args(args)
    cfg = PlantRunConfig(n_steps=n_steps, clock=clock, speed=speed, hold_time=args.hold_time, max_lag=args.max_lag,
                         wait_report=args.wait_report, retransmit=args.retransmit,
                         truth_every=args.truth_every, await_truth=args.await_truth,
                         ground=ground, mode=PlantMode(mode), what=what)
    keys = wire.Keys(args.vehicle)
    bus_key = transport.bus_key_from_args(args, "plant")
    endpoints = transport.endpoints_from_args(args, transport.plant_endpoints(args.port))
    conf = transport.make_config(endpoints, args.zenoh_config)
    transport.raise_on_interrupt()
    try:
        transport.prepare_listen(endpoints)
        with transport.shell_session(conf, "plant") as session:
            shell = PlantShell(session, keys, plant, cfg, log_path=args.log, key=bus_key, sensors=sensors)
            transport.say_line(f"plant: {what}, seed {args.seed}, vehicle {args.vehicle}, "
                     f"listening on {', '.join(endpoints.listen) or '(config file)'}, "
                     + ("messages signed and checked (run key)" if bus_key.authenticated else "bus UNAUTHENTICATED")
                     + (f", pinned to CPU {args.cpu}" if args.cpu is not None else ""))
            try:
                return shell.run()
            finally:
                shell.close()
    except Interrupted as e:
        transport.say_line(f"plant: interrupted ({e}) before the flight")
        return EXIT_INTERRUPTED
    except transport.SessionError as e:
        transport.say_line(f"plant: error: {e}")
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
