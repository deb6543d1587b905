"""Table 3 metrics and the cost (13)+(14) on synthetic logs with closed-form answers."""
import math

import numpy as np
import pytest

from gcs_tools.metrics import cost_J, max_rate_violation, table3
from gcs_tools.paper_flights import load_scenario
from gcs_tools.simulate import FlightLog


class _Hover:
    """Reference: the origin, always."""

    t_end = 0.0

    def sample_grid(self, t):
        z = np.zeros((len(t), 3))
        return z, z, z


def synthetic_log(n=1000, Ts=1e-3):
    t = Ts * np.arange(n)
    state = np.zeros((n, 12))
    state[:, 0] = np.sin(2 * np.pi * t)          # x: RMS 1/sqrt(2) over whole periods
    state[:, 1] = 0.5                            # y: constant
    state[:, 2] = -0.25                          # z: constant
    setpoints = np.zeros((n, 9))
    setpoints[:, 0] = 0.1                        # phi_d
    command = np.zeros((n, 4))
    command[:, 0] = 2.0                          # thrust
    return FlightLog(t=t, state=state, sample=np.zeros((n, 10)), command=command, setpoints=setpoints,
                     wrench=command.copy(), omega_d=np.zeros(n), estimate=np.zeros((n // 10, 9)))


def test_table3_closed_forms():
    row = table3(synthetic_log(), _Hover())
    assert row["max_e_x"] == pytest.approx(1.0, abs=1e-5)
    assert row["max_e_y"] == 0.5 and row["max_e_z"] == 0.25
    assert row["rms_x"] == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    assert row["rms_y"] == 0.5 and row["rms_z"] == 0.25
    assert row["diverged"] is False


def test_cost_13_closed_form():
    log = synthetic_log()
    # Per step: |e_p|^2 = sin^2 + 0.25 + 0.0625, |e_a|^2 = 0.01, |u_q|^2 = 4; N_v = 10.
    expected = (0.5 + 0.3125 + 0.01 + 4.0) / 10
    assert cost_J(log, _Hover()) == pytest.approx(expected, rel=1e-9)
    assert cost_J(log, _Hover(), kappa=0.0, beta=0.0) == pytest.approx((0.5 + 0.3125) / 10, rel=1e-9)
    assert cost_J(log, _Hover(), variant="position") == pytest.approx((0.5 + 0.3125) / 3, rel=1e-9)
    with pytest.raises(ValueError):
        cost_J(log, _Hover(), variant="speed")


def test_penalty_14_counts_only_the_excess():
    log = synthetic_log()
    log.state[:, 9] = 40.0                       # phi_dot above the bound 12 pi = 37.70
    log.state[:, 11] = -50.0                     # psi_dot below -12 pi
    bound = 12 * math.pi
    excess2 = (40.0 - bound) ** 2 + (50.0 - bound) ** 2
    base = cost_J(log, _Hover())
    assert cost_J(log, _Hover(), gamma=100.0) == pytest.approx(base + 100.0 * excess2 / 10, rel=1e-9)
    assert max_rate_violation(log, bound) == pytest.approx(50.0 - bound)
    assert max_rate_violation(log, bound, t_from=10.0) == 0.0


def test_diverged_flight_costs_infinity():
    log = synthetic_log()
    log.diverged = True
    assert cost_J(log, _Hover()) == math.inf
    assert table3(log, _Hover())["diverged"] is True


def test_scenarios_match_the_paper_text():
    s = load_scenario("surveillance")
    traj = s.trajectory()
    P, V, _ = traj.sample_grid(np.array([0.0, 1.0, 10.0, 22.0, 35.0, 65.0]))
    np.testing.assert_allclose(P[[0, 1]], 0.0)
    np.testing.assert_allclose(P[2], [0, 0, 20])
    np.testing.assert_allclose(P[4], [32, 32, 20])
    np.testing.assert_allclose(P[5], [32, 32, 0])
    np.testing.assert_allclose(V[[1, 2, 4, 5]], 0.0, atol=1e-12)
    assert (s.fault.t_on, s.fault.d_thrust, s.fault.d_tau_theta, s.fault.d_tau_psi) == (22.0, -6.0, -10.0, -13.0)
    assert s.angle_noise_var == pytest.approx(math.pi / 9 * 1e-4)
    assert s.n_steps() == 65000
    lem = load_scenario("lemniscate")
    assert (lem.fault.d_thrust, lem.fault.d_tau_theta, lem.fault.d_tau_psi) == (-3.0, -1.0, -2.0)
    assert lem.angle_noise_var == pytest.approx(math.pi / 9 * 1e-5)
    # The chosen path reproduces Table 3's x and z RMS of the reference within 1 %.
    t = np.arange(0.0, 65.0, 1e-3)
    P, _, _ = lem.trajectory().sample_grid(t)
    rms = np.sqrt(np.mean(P ** 2, axis=0))
    assert rms[0] == pytest.approx(0.8013, rel=0.01)
    assert rms[2] == pytest.approx(2.9454, rel=0.01)


def test_unknown_scenario_is_a_clear_error():
    with pytest.raises(FileNotFoundError, match="known: lemniscate, surveillance"):
        load_scenario("moon_landing")


def test_the_drawn_envelope_keeps_every_peak_in_time_order():
    from gcs_tools.plots import envelope
    rng = np.random.default_rng(5)
    t = np.arange(65_001) * 1e-3
    y = np.sin(t) + 0.01 * rng.standard_normal(t.size)
    y[12_345], y[54_321] = 3.0, -2.0  # single-sample spikes
    te, ye = envelope(t, y, runs=1500)
    assert len(te) <= 2 * 1500 and np.all(np.diff(te) >= 0)
    assert ye.max() == 3.0 and ye.min() == -2.0 and te[np.argmax(ye)] == t[12_345]
    # every run of samples keeps its own extremes (the line covers what the full one covers)
    width = -(-t.size // 1500)
    for k in rng.integers(0, t.size // width, 50):
        run = slice(k * width, (k + 1) * width)
        inside = (te >= t[run][0]) & (te <= t[run][-1])
        assert ye[inside].max() == y[run].max() and ye[inside].min() == y[run].min()
    assert np.array_equal(envelope(t[:2000], y[:2000])[1], y[:2000])  # short series drawn whole


def _strided_log(rng, n=5000):
    """A log whose arrays are views of one row-major buffer (as `simulate` records them)."""
    rows = rng.standard_normal((n, 41)) * 30.0
    log = synthetic_log(n)
    log.state, log.omega_d = rows[:, 3:15], rows[:, 20]
    return log


@pytest.mark.parametrize("case", ["plain", "nan", "inf", "zeros", "negative", "unordered"])
def test_the_sweep_points_measures_equal_the_plain_expressions_to_the_bit(case):
    """`max_abs_rate`, `excess_of` and table3's max errors, computed column by column and on
    the last steps as a slice, give what the masked (N, 3) expressions gave, bit for bit."""
    from gcs_tools.metrics import _max_abs_difference, excess_of, max_abs_rate, rate_excess
    rng = np.random.default_rng(7)
    log, t_on, bound = _strided_log(rng), 2.2, 12 * math.pi
    if case == "nan":
        log.state[4000, 10] = np.nan
    elif case == "inf":
        log.state[3000, 9] = -np.inf
    elif case == "zeros":
        log.state[:, 9:12] = -0.0
    elif case == "negative":
        log.state[:, 9:12] = -np.abs(log.state[:, 9:12])
    elif case == "unordered":
        log.t = log.t[::-1].copy()
    mask = log.t >= t_on
    rate = max_abs_rate(log, t_on)
    plain = float(np.abs(log.state[mask, 9:12]).max())
    assert str(rate) == str(plain)  # NaN, inf and the sign of zero too
    assert str(excess_of(rate, bound)) == str(float(rate_excess(log, bound)[mask].max()))
    assert max_abs_rate(log, 1e9) is None and excess_of(None, bound) == 0.0
    ref = rng.standard_normal((len(log.t), 3))
    for i in range(3):
        assert str(_max_abs_difference(ref[:, i], log.state[:, i])) == \
            str(float(np.max(np.abs((ref - log.state[:, 0:3])[:, i]))))


@pytest.mark.parametrize("name", ["surveillance", "lemniscate"])
def test_a_flight_stopped_early_gets_the_start_of_the_kept_reference_to_the_bit(name):
    """`position_reference` hands a shorter grid the start of a longer one's samples: the same
    numbers as sampling it alone (each time's position from that time alone), tile edges of
    the matrix products included."""
    from gcs_tools import metrics
    traj, Ts, n_full = load_scenario(name).trajectory(), 1e-3, 65000
    full = synthetic_log(n_full)
    kept = metrics.position_reference(full, traj)
    for n in (1, 2, 3, 5, 8, 13, 17, 1023, 24912, 24972, 63401):
        short = synthetic_log(n)
        assert short.t.tobytes() == full.t[:n].tobytes()
        alone = traj.positions(Ts * np.arange(n))
        got = metrics.position_reference(short, traj)
        assert got.tobytes() == alone.tobytes() and np.shares_memory(got, kept) and not got.flags.writeable
