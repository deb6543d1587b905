"""Bound compiled kernels (`quadwire.compiled`): the same results to the bit as the dispatcher."""
import numba
import numpy as np
import pytest

from autopilot.control.flight_controller import observer_cascade_step
from autopilot.control.trajectories import BernsteinSegment, Trajectory
from gcs_tools.paper_flights import load_scenario
from quadwire import wire
from quadwire.compiled import bound, entry_point


@numba.njit(cache=False)
def _axpy(a, x, y, k):
    for i in range(len(y)):
        y[i] += a[0] * x[i] + k
    return len(y)


def test_entry_point_is_the_compiled_code():
    x, y1, y2 = np.linspace(0.1, 1.0, 7), np.ones(7), np.ones(7)
    a = np.array([np.pi])
    ep = entry_point(_axpy, a, x, y1, 3)
    assert type(ep) is not type(_axpy)  # not the dispatcher
    assert ep(a, x, y1, 3) == 7
    assert _axpy(a, x, y2, 3) == 7
    assert y1.tobytes() == y2.tobytes()
    assert y1[0] == 1.0 + np.pi * 0.1 + 3


def test_bound_runs_in_place_and_plain_functions_pass_through():
    x, y = np.arange(4.0), np.zeros(4)
    a = np.array([2.0])
    call = bound(_axpy, a, x, y, 1)
    call()
    a[0] = 10.0  # arrays are bound, not copied
    call()
    assert y.tolist() == [2.0 + 0.0, 3.0 + 10.0 + 1.0, 5.0 + 20.0 + 1.0, 7.0 + 30.0 + 1.0]

    def plain(v):
        return v + 1
    assert entry_point(plain, 1) is plain


def test_compiled_cascade_flies_the_same_commands_through_a_trajectory_change():
    # The controller shell's compiled path (`observer_cascade_step` on
    # `compiled_step_arrays()`) against `step(sample)`, through a trajectory change (a new
    # reference table: the arrays are taken again) and a command buffer bound on the way.
    sc = load_scenario("surveillance")
    plant_a, plant_b = sc.plant(seed=3), sc.plant(seed=3)
    fc_a, fc_b = sc.flight_controller("lmi"), sc.flight_controller("lmi")
    sample_a, sample_b = np.zeros(10), np.zeros(10)
    arrays = fc_b.compiled_step_arrays()
    message = bytearray(wire.COMMAND_SIZE)
    detour = Trajectory([BernsteinSegment.point_to_point(1.0, 3.0, (0.0, 0.0, 1.0), (2.0, -1.0, 3.0))])
    for k in range(3000):
        if k == 1000:
            fc_a.set_trajectory(detour, 1.0)
            fc_b.set_trajectory(detour, 1.0)
            arrays = fc_b.compiled_step_arrays()
        if k == 1500:
            fc_b.bind_command(np.frombuffer(message, "<f8", wire.N_COMMAND, wire.OFF_PAYLOAD))
        plant_a.measure(sample_a)
        plant_b.measure(sample_b)
        u_a = fc_a.step(sample_a)
        observer_cascade_step(fc_b.k, fc_b.outer_every, sample_b, arrays[0], arrays[1], fc_b.command, *arrays[2:])
        fc_b.k += 1
        u_b = fc_b.command
        assert u_a.tobytes() == u_b.tobytes(), k
        assert fc_a.setpoints.tobytes() == fc_b.setpoints.tobytes(), k
        plant_a.step(u_a)
        plant_b.step(u_b)
    assert bytes(message[wire.OFF_PAYLOAD:]) == fc_a.command.tobytes()
    assert plant_a.state.tobytes() == plant_b.state.tobytes()
    assert fc_b.setpoints[3:6] == pytest.approx([2.0, -1.0, 3.0], abs=1e-6)  # the end of the detour
    with pytest.raises(ValueError):
        fc_b.bind_command(np.zeros(9))


def test_observer_cascade_step_is_the_flight_controllers_step():
    sc = load_scenario("lemniscate")
    plant = sc.plant(seed=5)
    fc_a, fc_b = sc.flight_controller("lmi"), sc.flight_controller("lmi")
    sample = np.zeros(10)
    command_b = np.zeros(4)
    arrays = fc_b.compiled_step_arrays()
    for k in range(2500):
        plant.measure(sample)
        u = fc_a.step(sample)
        observer_cascade_step(k, fc_b.outer_every, sample, arrays[0], arrays[1], command_b, *arrays[2:])
        assert u.tobytes() == command_b.tobytes(), k
        plant.step(u)
    assert sc.flight_controller("ekf_lqr").compiled_step_arrays() is None


def test_the_controllers_answer_cycle_answers_only_samples_of_its_run():
    # The controller shell's compiled answer: the header checks, the command of the cascade
    # step to the bit, the answer's header set to the sample's run and step.
    from autopilot.shells.fc_shell import _answer_cycle
    from quadwire import mac, wire
    from quadwire.step_sync import FOREIGN, NOT_THIS_TYPE, REPEAT, STALE
    sc = load_scenario("surveillance")
    fc_a, fc_b = sc.flight_controller("lmi"), sc.flight_controller("lmi")
    answer = bytearray(wire.encode_command(0, 0, np.zeros(4)))
    sample = np.zeros(10)
    fixed = (np.frombuffer(answer, np.uint8), sample, mac.NO_KEY, fc_b.outer_every, *fc_b.compiled_step_arrays())
    values = np.linspace(0.0, 0.9, 10)
    untouched = bytes(answer)
    for msg, expected, run_id, want in [
        (wire.encode_sample(7, 5, values)[:-1], 5, 7, NOT_THIS_TYPE),
        (bytes([wire.WIRE_VERSION + 1]) + wire.encode_sample(7, 5, values)[1:], 5, 7, NOT_THIS_TYPE),
        (wire.encode_command(7, 5, np.zeros(4)), 5, 7, NOT_THIS_TYPE),
        (wire.encode_sample(8, 5, values), 5, 7, FOREIGN),
        (wire.encode_sample(0, 5, values), 5, 0, FOREIGN),
        (wire.encode_sample(7, 4, values), 5, 7, REPEAT),
        (wire.encode_sample(7, 3, values), 5, 7, STALE),
    ]:
        assert _answer_cycle(*fixed, msg, expected, run_id, 0) == want
        assert bytes(answer) == untouched and not sample.any()
    assert _answer_cycle(*fixed, wire.encode_sample(2**32 - 1, 8, values), 5, 2**32 - 1, 0) == 3
    assert wire.HEADER_RUN_K.unpack_from(answer, wire.OFF_RUN) == (2**32 - 1, 8)
    assert sample.tobytes() == values.tobytes()
    assert bytes(answer[wire.OFF_PAYLOAD:]) == fc_a.step(values).tobytes()


def test_the_compiled_cascade_predicts_through_a_stall_as_the_flight_controller_does():
    """An 80-step gap in the samples' time (an autopilot stall, the plant holding the command)
    with rotor limits: the shell's compiled path (`observer_cascade_step`) catches up exactly as
    `FlightController.step` (`autopilot.control.inner_loop.missed_steps`); a controller told not to
    (its last sample time forgotten) answers the resumed sample otherwise."""
    from quadwire.airframe import TABLE2
    sc = load_scenario("lemniscate")
    plant = sc.plant(seed=5)
    fc_a, fc_b, fc_c = (sc.flight_controller("lmi") for _ in range(3))
    for fc in (fc_a, fc_b, fc_c):
        fc.inner.set_rotor_limits(TABLE2, 1000.0)
    sample = np.zeros(10)
    command_b = np.zeros(4)
    arrays = fc_b.compiled_step_arrays()
    k_b, u = 0, fc_a.command
    for k in range(1500):
        plant.measure(sample)
        if 700 <= k < 780:          # the stall: the plant holds the last command
            plant.step(u)
            continue
        if k == 780:
            fc_c.inner.kernel_arrays()[3][0]["t_last"] = np.nan
        u = fc_a.step(sample)
        u_c = fc_c.step(sample).copy()
        observer_cascade_step(k_b, fc_b.outer_every, sample, arrays[0], arrays[1], command_b, *arrays[2:])
        k_b += 1
        assert u.tobytes() == command_b.tobytes(), k
        assert (u_c.tobytes() == u.tobytes()) == (k < 780), k
        plant.step(u)


def test_kept_argument_types_are_numbas_and_the_vehicle_binds_faster():
    """`_typeof` (an array's type kept by dtype, ndim, layout and read-only flag) is
    `numba.typeof` for the vehicle fused loop's bind (16 arrays, four of them structured, in a
    named tuple) and for the layouts a kept type must tell apart; binding again costs a
    fraction of typing the records (issue 23: 14 ms a bind under load before)."""
    import collections
    import time

    from mavlink_helpers import Driver

    from gcs_tools import vehicle_loop
    from quadwire import compiled

    d = Driver()
    d.run(0.1)
    sim, fc = d.sim, d.sim.vehicle.controller.fc
    bind = vehicle_loop._bind(sim, fc, fc.cascade_arrays())
    record = np.zeros(3, np.dtype([("a", "<f8"), ("b", "<i4")]))
    aligned = np.zeros(3, np.dtype([("a", "<f8"), ("b", "<i4")], align=True))
    frozen = np.zeros(4)
    frozen.flags.writeable = False
    grid = np.zeros((3, 4))
    Pair = collections.namedtuple("Pair", "x y")
    examples = [bind.parts, bind.inner_args, record, record[::2], aligned, frozen, grid, grid.T, grid[:, 1:],
                np.zeros((1, 1)), Pair(grid, 3), (grid, 1.5, True), 2**63, 0, np.float32(1.0)]
    for a in examples:
        assert compiled._typeof(a) == numba.typeof(a), a
        assert compiled._typeof(a) == numba.typeof(a), a   # kept, and still the same
    assert numba.typeof(record) != numba.typeof(aligned)
    assert numba.typeof(grid.T) != numba.typeof(grid) != numba.typeof(grid[:, 1:])
    t0 = time.perf_counter()
    for _ in range(10):
        vehicle_loop._bind(sim, fc, fc.cascade_arrays())
    kept = (time.perf_counter() - t0) / 10
    t0 = time.perf_counter()
    for _ in range(10):
        numba.typeof((bind.parts, bind.inner_args))
    typed = (time.perf_counter() - t0) / 10
    print(f"bind {kept * 1e3:.2f} ms; typing its arguments by numba {typed * 1e3:.2f} ms")
    assert kept < 0.5 * typed
