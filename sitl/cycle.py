"""The plant's step, the one order every plant runner follows, and what goes with it.

One step k of the split plant (`sitl.plant_process`, both clocks): apply the command
answering step k and integrate one Ts (`Plant.step`'s kernel), rest the vehicle on the ground
(vehicle mode, `sitl.ground`), record the step (`FlightRecorder`: ground truth, sample,
command), check the new state's bounds (`sitl.plant.bounds_status`), and measure the sample
of step k+1 (`Plant.measure`'s kernel). `plant_cycle` is that order, compiled;
`command_cycle` is the lockstep step in one compiled call: the COMMAND message checked
(`quadwire.step_sync`) and read in place, `plant_cycle`, the next SAMPLE's k set. The
in-process runner (`gcs_tools.simulate`) calls the same kernels in the same order through
`Plant.measure` and `Plant.step`, which is why the split run reproduces it to the bit.

Also here: the fault schedule (`FaultSchedule`: FAULT messages into the plant's additive
fault and per-rotor efficiencies, each from its time) and `warm_up`. Pure: no zenoh, no clock.
"""
from __future__ import annotations

import numba
import numpy as np

from quadwire import log_row, mac, step_sync, wire
from quadwire.faults import ActuatorFault
from quadwire.log_row import ROW_COMMAND, ROW_OMEGA_D, ROW_SAMPLE, ROW_STATE, ROW_T, ROW_WRENCH
from quadwire.signals import STATE_FIELDS, X_Z
from sitl.ground import ground_contact
from sitl.plant import Plant, _measure, _plant_step, bounds_status

N_STATE = len(STATE_FIELDS)
# numba's cache (cache=True) checks only the file a kernel is defined in: the kernels here
# compile in sitl.plant's PLANT_MEMORY record and its _plant_step, so a change of those (the
# environment block, issue 21) must touch this file, or its cached kernels go stale.

# A recorder block's columns are the plant's prefix of the one step-row layout (`quadwire.log_row`,
# ROW_*): the TRUTH_FIELDS first (so a block slice is a TRUTH message), then the sample and the command.
N_COLS = log_row.PLANT_WIDTH

NOT_A_COMMAND, STALE_COMMAND, REFUSED_COMMAND, BAD_TAG_COMMAND = -2, -1, -3, -4
"""`command_cycle` results other than a bounds status (>= 0): nothing was done (REFUSED: a
command of this run with a value not finite or beyond `step_sync.VALUE_LIMIT`, or for a step
more than `step_sync.WINDOW` ahead: a forged or broken message; BAD_TAG: a COMMAND whose
authentication tag is not its tag under the run key)."""


@numba.njit(cache=True)
def record(i, t, sample, command, wrench, omega_d, state_after, block):
    """Row i of the block gets the step's time, sample, command, acting wrench and omega_d;
    row i+1 the state after the step (the state of the next step, before its command acts).

    Returns `bounds_status(state_after)` (the in-process runner's test, applied one step
    earlier because the state is known one step earlier)."""
    block[i, ROW_T] = t
    for j in range(wire.N_COMMAND):
        block[i, ROW_WRENCH + j] = wrench[j]
    block[i, ROW_OMEGA_D] = omega_d
    for j in range(wire.N_SENSOR):
        block[i, ROW_SAMPLE + j] = sample[j]
    for j in range(wire.N_COMMAND):
        block[i, ROW_COMMAND + j] = command[j]
    for j in range(N_STATE):
        block[i + 1, ROW_STATE + j] = state_after[j]
    return bounds_status(state_after)


@numba.njit(cache=True)
def plant_cycle(mem, ground, rows, sample, command, k, n, noise, noise_row):
    """The plant's step k, in the one order: apply `command`, integrate one Ts, rest on the
    ground if `ground`, record row n of `rows` (`record`), measure the sample of step k+1
    (noise row `noise_row` of `noise`) into `sample`.

    `mem` is `Plant.memory` (the plant's every vector, one PLANT_MEMORY record); the plant's `k` is the caller's to
    keep. The same kernels as `Plant.step` then `Plant.measure`. Returns the bounds status of
    the state after the step.
    """
    p = mem[0]
    x = p.state
    omega_d = _plant_step(mem, command, k)
    if ground and x[X_Z] <= 0.0:
        ground_contact(x)
    Ts = p.Ts
    status = record(n, k * Ts, sample, command, p.wrench, omega_d, x, rows)
    _measure(x, (k + 1) * Ts, noise, noise_row, p.sigma, sample)
    return status


@numba.njit(cache=True)
def command_cycle(run, key, ground, mem, rows, sample_msg, command_msg, k, n, noise, noise_row):
    """The plant's whole step k of a lockstep flight, in one compiled call.

    If `command_msg` is the COMMAND answering step k of run `run`, signed under `key`
    (`step_sync.header_sync` EXPECTED; uint64[2], empty: unauthenticated), runs `plant_cycle`
    with its command read in place, measuring into the SAMPLE message `sample_msg` (uint8
    view), sets that message's k to k+1 and signs it (`quadwire.mac.sign`). One call instead
    of three, two copies and the header checks in Python saves ~3.5 us a step (a ping-pong
    round trip is ~30). Little-endian host, as the wire.

    Returns `plant_cycle`'s bounds status (>= 0); STALE_COMMAND for a command of another
    step or run, REFUSED_COMMAND for one that fails the checks (`step_sync.INVALID`,
    `step_sync.FUTURE`), BAD_TAG_COMMAND for one not signed under `key`, NOT_A_COMMAND for
    any other message (nothing done).
    """
    head = np.frombuffer(command_msg, np.uint8)
    sync = step_sync.header_sync(head, wire.MsgType.COMMAND.value, wire.COMMAND_SIZE, run, k, key)
    if sync == step_sync.NOT_THIS_TYPE:
        return NOT_A_COMMAND
    if sync == step_sync.BAD_TAG:
        return BAD_TAG_COMMAND
    if sync != step_sync.EXPECTED:
        if sync == step_sync.INVALID or sync == step_sync.FUTURE:
            return REFUSED_COMMAND
        return STALE_COMMAND
    command = head[wire.OFF_PAYLOAD:wire.COMMAND_SIZE].view(np.float64)
    sample = sample_msg[wire.OFF_PAYLOAD:wire.SAMPLE_SIZE].view(np.float64)
    status = plant_cycle(mem, ground, rows, sample, command, k, n, noise, noise_row)
    sample_msg[wire.OFF_K:wire.OFF_K + wire.SIZE_K].view(np.uint64)[0] = k + 1
    mac.sign(sample_msg, key)
    return status


class FlightRecorder:
    """Blocks of rows: the ground truth (`wire.TRUTH_FIELDS`), then the sample and the
    command of each step (columns ROW_*). One compiled call per step, after the plant stepped;
    the block has one spare row that carries the next state over to the next block.

    With `keep` (a log is wanted) each completed block is copied into preallocated log
    chunks of CHUNK_BLOCKS blocks: the block the loop writes stays in cache, the copy is
    one sequential burst per block, nothing is allocated in the loop. Without, the block
    is only reused (a real-time run may be long).
    """

    CHUNK_BLOCKS = 100

    def __init__(self, block: int, keep: bool, initial_state, stream: RowStream | None = None):
        self.block = block
        self.keep = keep
        self.stream = stream
        """With a `RowStream`, every completed block is appended to it (the log on disk)."""
        self.rows = np.zeros((block + 1, N_COLS))
        self.rows[0, ROW_STATE:ROW_STATE + N_STATE] = initial_state
        self.k0 = 0
        self.n = 0
        self._full = []  # chunks done (keep)
        self._chunk = self._new_chunk() if keep else None
        self._at = 0  # next free row of the chunk

    def _new_chunk(self) -> np.ndarray:
        chunk = np.empty((self.CHUNK_BLOCKS * self.block, N_COLS))
        chunk.fill(0.0)  # touch the pages now, not one by one in the loop
        return chunk

    def record(self, t, sample, command, wrench, omega_d, state_after) -> int:
        """Record the step just taken; returns the bounds status of the state after it."""
        status = record(self.n, t, sample, command, wrench, omega_d, state_after, self.rows)
        self.n += 1
        return status

    @property
    def full(self) -> bool:
        return self.n == self.block

    def take(self) -> tuple[int, np.ndarray]:
        """(k0, truth rows) of the completed rows; starts the next block (and, streaming,
        appends the rows to the stream first)."""
        k0, n = self.k0, self.n
        if self.stream is not None:
            self.stream.write(self.rows[:n])
        if self.keep:
            if self._at + n > len(self._chunk):
                self._full.append(self._chunk[:self._at])
                self._chunk, self._at = self._new_chunk(), 0
            kept = self._chunk[self._at:self._at + n]
            kept[:] = self.rows[:n]
            self._at += n
            truth = kept[:, :wire.N_TRUTH]
        else:
            truth = self.rows[:n, :wire.N_TRUTH].copy()
        state = slice(ROW_STATE, ROW_STATE + N_STATE)
        self.rows[0, state] = self.rows[n, state]
        self.k0 += n
        self.n = 0
        return k0, truth

    def arrays(self) -> dict:
        """The whole flight (its completed blocks), in `gcs_tools.simulate.FlightLog` names."""
        rows = np.concatenate(self._full + [self._chunk[:self._at]]) if self.keep else np.zeros((0, N_COLS))
        return dict(t=rows[:, ROW_T].copy(), state=rows[:, ROW_STATE:ROW_STATE + N_STATE].copy(),
                    sample=rows[:, ROW_SAMPLE:ROW_COMMAND].copy(),
                    command=rows[:, ROW_COMMAND:N_COLS].copy(),
                    wrench=rows[:, ROW_WRENCH:ROW_WRENCH + wire.N_COMMAND].copy(),
                    omega_d=rows[:, ROW_OMEGA_D].copy())


LOG_MAGIC = b"QPROWS1\n"
"""First bytes of a streamed flight log (`RowStream`)."""


class RowStream:
    """The flight streamed to disk as it is flown: bounded memory, nothing lost but the
    unfinished block when the process is killed.

    File layout: LOG_MAGIC, then a little-endian u32 column count and a u32 length L of the
    column names (UTF-8 JSON list), the names, zero padding to a multiple of 8 bytes, then
    rows of float64 (recorder columns ROW_*) appended one block at a time with one `os.write`
    (in the kernel's page cache at once: a SIGKILL of the process loses nothing written; the
    disk gets it at the kernel's pace). `read_rows` reads any prefix of such a file.
    """

    NAMES = ("t",) + tuple(f"state{i}" for i in range(N_STATE)) + ("F_t", "tau_phi", "tau_theta", "tau_psi",
                                                                   "omega_d") \
        + tuple(f"sample{i}" for i in range(wire.N_SENSOR)) + tuple(f"command{i}" for i in range(wire.N_COMMAND))

    def __init__(self, path: str):
        import json
        import os
        import struct

        self.path = path
        names = json.dumps(list(self.NAMES)).encode()
        head = LOG_MAGIC + struct.pack("<II", N_COLS, len(names)) + names
        head += b"\0" * (-len(head) % 8)
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.write(self._fd, head)
        self.rows_written = 0

    def write(self, rows: np.ndarray) -> None:
        import os
        data = memoryview(np.ascontiguousarray(rows)).cast("B")
        while data:
            n = os.write(self._fd, data)
            data = data[n:]
        self.rows_written += len(rows)

    def close(self) -> None:
        import os
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def read_rows(path: str) -> np.ndarray:
    """The complete rows of a `RowStream` file (a torn last row is left out), (n, N_COLS)."""
    import struct

    with open(path, "rb") as f:
        data = f.read()
    if not data.startswith(LOG_MAGIC):
        raise ValueError(f"{path}: not a quadpilot row stream")
    n_cols, n_names = struct.unpack_from("<II", data, len(LOG_MAGIC))
    start = len(LOG_MAGIC) + 8 + n_names
    start += -start % 8
    n = (len(data) - start) // (8 * n_cols)
    return np.frombuffer(data, "<f8", n * n_cols, start).reshape(n, n_cols)


def rows_to_arrays(rows: np.ndarray) -> dict:
    """Recorder rows in `gcs_tools.simulate.FlightLog` names (as `FlightRecorder.arrays`)."""
    return dict(t=rows[:, ROW_T].copy(), state=rows[:, ROW_STATE:ROW_STATE + N_STATE].copy(),
                sample=rows[:, ROW_SAMPLE:ROW_COMMAND].copy(),
                command=rows[:, ROW_COMMAND:N_COLS].copy(),
                wrench=rows[:, ROW_WRENCH:ROW_WRENCH + wire.N_COMMAND].copy(),
                omega_d=rows[:, ROW_OMEGA_D].copy())


class FaultSchedule:
    """FAULT messages into the plant: the additive fault replaced at once (it acts from its
    t_on, the plant's kernel compares), rotor efficiencies set when their time comes (`due`).

    Parameters
    ----------
    plant : Plant
        Its `k` must be the current step when `apply` or `due` is called.
    """

    def __init__(self, plant: Plant):
        self.plant = plant
        self.pending: list[tuple[float, tuple]] = []
        """(t_on, efficiencies) not yet due, sorted by t_on; empty most of the time (the
        shells test it before calling `due`)."""

    def apply(self, fault: wire.FaultCommand) -> str:
        """Set the additive fault (replacing the previous one) and schedule efficiencies;
        returns the line that reports it."""
        plant = self.plant
        t_now = plant.t
        t_on = t_now if fault.immediate else fault.t_on
        if fault.additive:
            plant.set_fault(ActuatorFault(t_on, fault.d_thrust, fault.d_tau_phi, fault.d_tau_theta, fault.d_tau_psi))
        if fault.efficiency is not None:
            self.pending.append((t_on, tuple(fault.efficiency)))
            self.pending.sort(key=lambda p: p[0])
            # Due already: from the step about to be integrated (the one the additive part
            # acts from too), not one later.
            self.due()
        late = "" if fault.immediate or t_on >= t_now else f" (arrived late, at t = {t_now:.3f} s: acting now)"
        what = [f"dF_t = {fault.d_thrust:g} N, dtau = ({fault.d_tau_phi:g}, {fault.d_tau_theta:g}, "
                f"{fault.d_tau_psi:g}) N m"] if fault.additive else []
        if fault.efficiency is not None:
            what.append(f"efficiency = {fault.efficiency}")
        return f"fault: {', '.join(what) or 'nothing'} from t = {t_on:.3f} s{late}"

    def due(self) -> None:
        """Set the efficiencies whose time has come (at the plant's current step)."""
        t = self.plant.t
        while self.pending and self.pending[0][0] <= t:
            _t_on, eff = self.pending.pop(0)
            self.plant.efficiency[:] = eff


def warm_up(plant: Plant, block: int) -> None:
    """Run the compiled kernels once on throwaway copies, with the argument types of the
    shell's calls, so that loading them (a few hundred ms) does not fall inside the flight;
    the plant itself is not touched."""
    twin = Plant(plant.params, plant.config, plant.fault, seed=0, initial_state=plant.state)
    sample = twin.new_sample()
    twin.measure(sample)
    command = np.frombuffer(np.array([plant.params.hover_thrust, 0.0, 0.0, 0.0]).tobytes(), "<f8")
    twin.step(command)  # read-only, as decoded from the wire
    twin.step(command.copy())
    msg = bytearray(wire.SAMPLE_SIZE)
    view = np.frombuffer(msg, "<f8", wire.N_SENSOR, wire.OFF_PAYLOAD)  # as the shell measures
    twin.measure(view)
    rec = FlightRecorder(block, keep=False, initial_state=twin.state)
    rec.record(0.0, view, command, twin.wrench, twin.omega_d, twin.state)
    rec.record(0.0, view, command.copy(), twin.wrench, twin.omega_d, twin.state)
    command_msg = wire.encode_command(1, 0, command)
    noise, row = twin.take_noise()
    msg_u8 = np.frombuffer(msg, np.uint8)
    for key in (mac.NO_KEY, mac.key_words(bytes(mac.KEY_SIZE))):
        command_cycle(1, key, True, twin.memory, rec.rows, msg_u8, command_msg, 0, 0, noise, row)
        command_cycle(1, key, True, twin.memory, rec.rows, msg_u8, b"", 0, 0, noise, row)
    mac.sign(msg_u8, mac.key_words(bytes(mac.KEY_SIZE)))
    plant_cycle(twin.memory, True, rec.rows, view, command.copy(), 0, 0, noise, row)
