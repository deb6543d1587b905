"""The bare flight-controller shell's step matching over real Zenoh sessions (issue 22): which
samples it answers after a jump ahead and after a backlog, in real time and in lockstep.

This test plays the plant in its own session: a signed HANDSHAKE, then signed SAMPLEs; the
`FcShell` runs in a thread with a paper flight's LMI controller and answers on `fc/command`.
A stall of the shell is made with its own report line (its `out` blocks on the plant's
THRUST_CUT text until the test lets it go), so the samples sent meanwhile wait in its ring,
as after a SIGSTOP."""
from __future__ import annotations

import contextlib
import os
import threading
import time

import numpy as np
import pytest

from autopilot.shells.fc_shell import FcShell
from gcs_tools.paper_flights import load_scenario
from quadwire import mac, transport, wire
from quadwire.wire import Clock, Source, State

RUN = 0x5EED
HOVER = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
"""A sample near the surveillance flight's start (t set per step)."""


class Plant:
    """The test's plant: its session, publishers, the COMMANDs heard (step, wall time)."""

    def __init__(self, session, keys: wire.Keys, key: mac.BusKey):
        self.key, self.heard = key, []
        self.pub_sample = transport.control_publisher(session, keys.sample)
        self.pub_status = transport.data_publisher(session, keys.plant_status)
        self._subs = [session.declare_subscriber(keys.command, self._command),
                      session.declare_subscriber(keys.fc_status, self._fc_status)]
        self.ready = threading.Event()

    def _command(self, m) -> None:
        buf = m.payload.to_bytes()
        if self.key.check(buf):
            self.heard.append(wire.HEADER_RUN_K.unpack_from(buf, wire.OFF_RUN)[1])

    def _fc_status(self, m) -> None:
        if wire.decode_status(m.payload.to_bytes()).state == State.READY:
            self.ready.set()

    def status(self, state: State, clock: Clock, k: int = 0, text: str = "") -> None:
        self.pub_status.put(self.key.sign(wire.encode_status(wire.Status(
            Source.PLANT, state, RUN, k, k * 1e-3, clock, Ts=1e-3, text=text))))

    def sample(self, k: int) -> None:
        values = np.array(HOVER)
        values[0] = k * 1e-3
        self.pub_sample.put(self.key.sign(wire.encode_sample(RUN, k, values)))

    def answers_after(self, n: int, until: float = 1.0, want=None) -> list[int]:
        """The steps answered after the first n, waiting up to `until` s (wall) for `want` among them."""
        end = time.perf_counter() + until
        while time.perf_counter() < end and (want is None or want not in self.heard[n:]):
            time.sleep(0.005)
        time.sleep(0.05)  # anything answered after it
        return self.heard[n:]


def _shell(kind: str, session, keys: wire.Keys, key: mac.BusKey, out):
    """The bare shell with the surveillance flight's LMI controller, or the MAVLink vehicle (on
    the ground, no MAVLink link) built on it."""
    if kind == "fc":
        return FcShell(session, keys, load_scenario("surveillance").flight_controller("lmi"), out=out, key=key)
    from autopilot.parameters import ParameterRegistry
    from autopilot.shells.mavlink_endpoint import MavlinkEndpoint
    from autopilot.shells.vehicle_shell import VehicleShell
    from autopilot.vehicle.vehicle import Vehicle

    return VehicleShell(session, keys, Vehicle(ParameterRegistry()), MavlinkEndpoint([]), out=out, key=key)


@contextlib.contextmanager
def flying(clock: Clock, kind: str = "fc"):
    """(plant, shell, the shell's stall gate): a shell (`_shell`) flying run RUN of the test's
    plant in `clock`, steps 0-4 answered; the shell's report lines block on the plant's
    THRUST_CUT text while the gate is closed (cleared)."""
    port = transport.free_port_pair()
    a = transport.open_session(transport.make_config(transport.Endpoints(listen=(f"tcp/127.0.0.1:{port}",))))
    b = transport.open_session(transport.make_config(transport.Endpoints(connect=(f"tcp/127.0.0.1:{port}",))))
    key, keys = mac.BusKey(os.urandom(mac.KEY_SIZE)), wire.Keys("steps")
    gate, said = threading.Event(), []
    gate.set()

    def out(line: str) -> None:
        said.append(line)
        if "stall here" in line:
            gate.wait(5.0)

    shell = _shell(kind, b, keys, key, out)
    shell.said = said
    thread = threading.Thread(target=shell.run, daemon=True)
    plant = Plant(a, keys, key)
    try:
        thread.start()
        for _ in range(600):  # offered until the shell is ready, as the plant does (30 s: a cold numba cache)
            plant.status(State.HANDSHAKE, clock, text=wire.PLANT_OFFER)
            if plant.ready.wait(0.05):
                break
        assert plant.ready.is_set(), said
        for k in range(5):
            plant.sample(k)
            plant.answers_after(k, want=k)
        assert plant.heard == [0, 1, 2, 3, 4], said
        yield plant, shell, gate
    finally:
        gate.set()
        shell.exit_code = 0
        shell.inbox.wake()
        thread.join(2.0)
        shell.close()
        b.close()
        a.close()


@pytest.mark.parametrize("kind", ["fc", "vehicle"])
def test_a_jump_to_a_plausible_future_sample_answers_that_sample(kind):
    """Real time, the shell at step 5, the plant's SAMPLE(250) (past the window, within what its
    clock allows 0.35 s after the handshake): the real-time plant waits at its newest sample for
    its answer (sending it again every 20 ms), so that very sample is answered, the 245 steps
    before it counted missing; the step after it is expected next. (It used to move on to step
    251 and answer the plant's retransmits of 250 with its answer of step 4: the plant waited a
    hold time for nothing; the vehicle shares the rule, `FcShell._refused`.)"""
    with flying(Clock.REALTIME, kind) as (plant, shell, _gate):
        time.sleep(0.05)
        plant.sample(250)
        assert plant.answers_after(5, want=250) == [250], shell.said
        assert (shell.missing, shell.expected, shell.realtime_jumps) == (245, 251, 1)
        plant.sample(251)
        assert plant.answers_after(6, want=251) == [251]


def test_a_lockstep_resynchronisation_answers_the_sample_it_resynchronised_on():
    """Lockstep, the shell at step 5, samples 100-109 (RESYNC_AFTER consecutive ones beyond the
    window): the tenth is the one a live plant sent last and waits at (a lockstep plant sends
    the next only after its answer), so it is answered; SAMPLE(110) after it too."""
    with flying(Clock.LOCKSTEP) as (plant, shell, _gate):
        for k in range(100, 110):
            plant.sample(k)
        assert plant.answers_after(5, want=109) == [109], shell.said
        assert (shell.missing, shell.expected) == (104, 110)
        plant.sample(110)
        assert plant.answers_after(6, want=110) == [110]


@pytest.mark.parametrize("clock, kind", [(Clock.REALTIME, "fc"), (Clock.LOCKSTEP, "fc"), (Clock.REALTIME, "vehicle")],
                         ids=["realtime-fc", "lockstep-fc", "realtime-vehicle"])
def test_after_a_stall_real_time_answers_the_newest_sample_and_lockstep_each_in_order(clock, kind):
    """The shell stalled (its report line blocked) while samples 5-64 came: in real time it
    answers only the newest, SAMPLE(64), the 59 before it counted missing (answering each in
    turn kept it 60 steps behind its plant, as VehicleShell was before session 21); in lockstep
    every sample is answered, in order (the lockstep flights stay those of the one-process
    host). The vehicle has done so since session 21 (`_on_to_newest`, which both now share)."""
    with flying(clock, kind) as (plant, shell, gate):
        gate.clear()
        plant.status(State.THRUST_CUT, clock, 5, "stall here")
        time.sleep(0.1)  # the shell took the status and blocks
        for k in range(5, 65):
            plant.sample(k)
            time.sleep(0.0005)
        time.sleep(0.05)
        gate.set()
        got = plant.answers_after(5, want=64)
        if clock == Clock.REALTIME:
            assert got == [64], shell.said
            assert (shell.missing, shell.expected) == (59, 65)
            # the controller stepped once on the 60, its clock on to the outer step of 60 among the skipped
            assert kind == "vehicle" or shell.fc.k == 61
        else:  # stepped 60 times; the burst of 60 answers in a few ms may lose some on its way here
            assert shell.fc.k == 65 and got[-1] == 64 and got == sorted(set(got)), shell.said
            assert (shell.missing, shell.expected) == (0, 65)


def test_the_outer_loops_keep_to_the_plants_time_after_skipped_samples():
    """A real-time answer after n skipped samples (`FcShell._on_to_newest`, a jump) stepped the
    controller once, its step count (`FlightController.k`, whose multiples of outer_every run the
    outer loops) up by one: answering every other sample, the outer loops ran every 20 ms of the
    plant's time, and never if the skips fell on their steps. `FlightController.skip(n)` counts
    the skipped steps; if an outer step was among them, the next sample runs the outer loops."""
    fc = load_scenario("surveillance").flight_controller("lmi")
    sample = np.array(HOVER)
    for k in range(5):
        sample[0] = k * 1e-3
        fc.step(sample)
    held = fc.setpoints.copy()
    fc.skip(7)  # steps 5-11 not answered: the outer step of 10 among them
    sample[0], sample[4] = 12e-3, 1.0  # 1 m off in x: the outer loops answer it
    fc.step(sample)
    assert not np.array_equal(fc.setpoints, held)
    assert fc.k == 11  # on to 10, the outer step's, then stepped
    fc.skip(3)  # 11-13: no outer step among them
    held = fc.setpoints.copy()
    sample[0], sample[4] = 15e-3, 2.0
    fc.step(sample)
    assert np.array_equal(fc.setpoints, held) and fc.k == 15
    fc.skip(0)  # lockstep: nothing
    assert fc.k == 15
