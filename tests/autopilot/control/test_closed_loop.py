"""The paper's closed loop in process: the acceptance numbers of issue 2.

Retuned gains come from the shipped cache (`gcs_tools/tuned/`), exactly as `gcs paper`
uses them; the flights are the paper's scenarios with seed 0.
"""
import numpy as np
import pytest

from autopilot.control.cascade import check_cascade
from gcs_tools import paper
from gcs_tools.metrics import table3
from gcs_tools.paper_flights import load_scenario
from gcs_tools.simulate import simulate

CONTROLLERS = ("lmi", "ekf_lqr")


def never_tune(line):
    raise AssertionError(f"retuned gains are not shipped in gcs_tools/tuned/ (run `gcs paper`): {line}")


def retuned_gains(scenario, controller):
    return paper.retuned_gains(scenario, controller, progress=never_tune)


@pytest.fixture(scope="module")
def flights():
    """Table 3 rows of the eight retuned flights: {(scenario, with_fault, controller): row}."""
    rows = {}
    for name in ("surveillance", "lemniscate"):
        scenario = load_scenario(name)
        for controller in CONTROLLERS:
            gains = retuned_gains(scenario, controller)
            for with_fault in (True, False):
                fc = scenario.flight_controller(controller, gains=gains)
                log = simulate(scenario.plant(seed=0, with_fault=with_fault), fc, scenario.n_steps())
                rows[(name, with_fault, controller)] = table3(log, scenario.trajectory())
    return rows


def test_all_eight_retuned_flights_stay_bounded(flights):
    assert len(flights) == 8
    for key, row in flights.items():
        assert not row["diverged"], (key, row.get("divergence"))
        assert max(row["max_e_x"], row["max_e_y"], row["max_e_z"]) < 5.0, key


def test_lmi_surveillance_with_fault_within_half_a_metre(flights):
    row = flights[("surveillance", True, "lmi")]
    assert max(row["max_e_x"], row["max_e_y"], row["max_e_z"]) <= 0.5, row


def test_lmi_lemniscate_without_fault_within_20_cm(flights):
    # The paper: 0.18 m.
    row = flights[("lemniscate", False, "lmi")]
    assert max(row["max_e_x"], row["max_e_y"], row["max_e_z"]) <= 0.2, row


def test_surveillance_rms_is_the_path_not_the_error(flights):
    # (32 m, 32 m, 20 m) over 65 s: RMS about 25.2 / 25.2 / 15.9 m for any good tracker.
    for controller in CONTROLLERS:
        row = flights[("surveillance", False, controller)]
        assert row["rms_x"] == pytest.approx(25.2, abs=0.2)
        assert row["rms_y"] == pytest.approx(25.2, abs=0.2)
        assert row["rms_z"] == pytest.approx(15.9, abs=0.2)


@pytest.mark.parametrize("name", ["surveillance", "lemniscate"])
def test_paper_gains_flagged_and_flights_show_it(name):
    scenario = load_scenario(name)
    inner = scenario.inner_factory("lmi")()
    gains = scenario.gains("lmi")
    report = check_cascade(inner.linearization(), inner.K, gains)
    assert report.verdict == "unstable", report.describe()
    fc = scenario.flight_controller("lmi", gains=gains)
    log = simulate(scenario.plant(seed=0, with_fault=False), fc, scenario.n_steps())
    row = table3(log, scenario.trajectory())
    assert log.diverged or max(row["max_e_x"], row["max_e_y"]) > 5.0, row


def test_same_seed_same_arrays_to_the_bit():
    scenario = load_scenario("surveillance")
    logs = []
    for _ in range(2):
        for controller in CONTROLLERS:
            fc = scenario.flight_controller(controller, gains=retuned_gains(scenario, controller))
            logs.append(simulate(scenario.plant(seed=42), fc, 25000))
    for a, b in ((logs[0], logs[2]), (logs[1], logs[3])):
        for field in ("state", "sample", "command", "setpoints", "wrench", "omega_d", "estimate"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), field
    other = simulate(scenario.plant(seed=43), scenario.flight_controller(
        "lmi", gains=retuned_gains(scenario, "lmi")), 25000)
    assert not np.array_equal(other.state, logs[0].state)
