"""The one in-process runner (gcs_tools.simulate.Runner), the one law (7) and the one cascade order."""
import numpy as np
import pytest

from autopilot.control.ekf_lqr import EkfLqr
from autopilot.control.flight_controller import cascade_step
from autopilot.control.inner_loop import control_law, python_inner_step
from gcs_tools.paper_flights import load_scenario
from gcs_tools.simulate import Runner, simulate
from gcs_tools.standalone import make_simulation
from sitl.ground import ground_contact
from sitl.plant import Plant, PlantConfig, bounds_status


def _bits(a):
    return np.ascontiguousarray(a).view(np.uint64)


def _hand_loop(plant, fc, n):
    """The runner's order written out: measure, answer, (log), plant step."""
    sample = plant.new_sample()
    states, commands, wrenches, estimates = [], [], [], []
    for k in range(n):
        plant.measure(sample)
        command = fc.step(sample)
        if k % fc.outer_every == 0:
            estimates.append(fc.inner.estimate)
        states.append(plant.state.copy())
        commands.append(command.copy())
        plant.step(command)
        wrenches.append(plant.wrench.copy())
    return np.array(states), np.array(commands), np.array(wrenches), np.array(estimates)


@pytest.mark.parametrize("controller", ["lmi", "ekf_lqr"])
def test_simulate_is_the_runners_order_to_the_bit(controller):
    sc = load_scenario("surveillance")
    n = 1500
    log = simulate(sc.plant(seed=3), sc.flight_controller(controller), n)
    states, commands, wrenches, estimates = _hand_loop(sc.plant(seed=3), sc.flight_controller(controller), n)
    assert log.n == n and not log.diverged
    assert np.array_equal(_bits(log.state), _bits(states))
    assert np.array_equal(_bits(log.command), _bits(commands))
    assert np.array_equal(_bits(log.wrench), _bits(wrenches))
    assert np.array_equal(_bits(log.estimate), _bits(estimates))
    assert np.array_equal(log.t, 1e-3 * np.arange(n))
    assert np.max(np.abs(log.command[:, 1:])) > 1e-3  # the loop did something


def test_runner_steps_and_stops_on_a_nonzero_record_status():
    plant = Plant(config=PlantConfig(angle_noise_var=0.0))
    seen = []
    hover = np.array([plant.params.hover_thrust, 0.0, 0.0, 0.0])
    runner = Runner(plant, lambda sample: (seen.append(sample[0]), hover)[1])
    assert runner.run_steps(5) == (5, 0)
    assert seen == pytest.approx([0.0, 1e-3, 2e-3, 3e-3, 4e-3]) and plant.k == 5

    def record(k, command):
        assert command is hover
        return 7 if k == 2 else 0

    # the step that reports is completed (plant stepped), then the run stops
    assert runner.run_steps(10, record) == (3, 7)
    assert plant.k == 8


def test_runner_ground_contact_keeps_an_idle_vehicle_on_the_ground():
    zero = np.zeros(4)
    for ground in (False, True):
        plant = Plant(config=PlantConfig(angle_noise_var=0.0))
        Runner(plant, lambda sample: zero, ground=ground).run_steps(200)
        if ground:
            assert plant.state[2] == 0.0 and plant.state[5] == 0.0
        else:
            assert plant.state[2] < -0.1  # free fall without the ground


def test_standalone_simulation_flies_by_the_runner():
    # Simulation.run_steps is Runner.run_steps with ground contact: the same plant and vehicle
    # stepped by hand in that order give the same state to the bit
    a = make_simulation(seed=1)
    b = make_simulation(seed=1)
    assert a.runner.ground and a.sample is a.runner.sample
    a.run_steps(300)
    sample = b.plant.new_sample()
    for _ in range(300):
        b.plant.measure(sample)
        b.plant.step(b.vehicle.step(sample))
        if b.plant.state[2] <= 0.0:
            ground_contact(b.plant.state)
    assert np.array_equal(_bits(a.plant.state), _bits(b.plant.state)) and a.t == b.t == pytest.approx(0.3)


def test_a_diverging_flight_stops_with_its_status():
    sc = load_scenario("surveillance")
    fc = sc.flight_controller("lmi")
    plant = sc.plant(seed=0)
    plant.state[9] = 2e4  # a roll rate beyond the bounds
    log = simulate(plant, fc, 100)
    assert log.diverged and log.n == 1 and "left the bounds" in log.divergence
    assert bounds_status(log.state[0]) != 0


def test_control_law_is_eq7():
    rng = np.random.default_rng(0)
    K, M = rng.standard_normal((3, 6)), rng.standard_normal((3, 3))
    law = np.hstack([K, M])
    u = np.zeros(3)
    for _ in range(5):
        z, a_d = rng.standard_normal(9), rng.standard_normal(3)
        control_law(z, a_d, law, u)
        assert np.allclose(u, M @ a_d - K @ z[:6] - z[6:], rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("controller", ["lmi", "ekf_lqr"])
def test_one_cascade_order_compiled_inner_step_equals_python_step(controller):
    # FlightController.step runs cascade_step with the inner loop's compiled kernel; the same
    # order with the loop's Python step (python_inner_step) gives the same commands to the bit
    sc = load_scenario("lemniscate")
    fast = sc.flight_controller(controller)
    ref = sc.flight_controller(controller)
    plant = sc.plant(seed=5)
    sample = plant.new_sample()
    for k in range(400):
        plant.measure(sample)
        command = fast.step(sample)
        cascade_step(k, ref.outer_every, sample, ref._outer_mem, ref._table, ref.command, ref.setpoints,
                     python_inner_step, (ref.inner,))
        assert np.array_equal(_bits(command), _bits(ref.command))
        assert np.array_equal(_bits(fast.setpoints), _bits(ref.setpoints))
        plant.step(command)


def test_ekf_filterpy_backend_runs_through_the_python_inner_step():
    step, args = EkfLqr(backend="filterpy").cascade_kernel()
    assert step is python_inner_step and isinstance(args[0], EkfLqr)
    step, args = EkfLqr().cascade_kernel()
    assert step is not python_inner_step and len(args) == 2
