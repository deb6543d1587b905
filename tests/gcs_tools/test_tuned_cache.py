"""The shipped tuned-gain cache (`gcs_tools/tuned/`) holds every gain set `gcs paper` asks for.

A key that drifts with the numerical libraries (the EKF-LQR key once hashed K to 12 decimals, and
a fresh install re-tuned all eight EKF-LQR sets for minutes) fails here instead of in a user's run.
"""
import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from gcs_tools import paper, tuning
from gcs_tools.paper_flights import PAPER_SCENARIOS, load_scenario


def _refuse_tuning(line):
    raise AssertionError(f"not in the shipped cache gcs_tools/tuned/: {line}")


@pytest.fixture
def shipped_only(monkeypatch, tmp_path):
    """Only the shipped folder counts: an empty user cache."""
    monkeypatch.setattr(tuning, "USER_CACHE", tmp_path / "user-cache")


@pytest.mark.parametrize("name,controller,omega_d_source,gain_set", list(itertools.product(
    PAPER_SCENARIOS, paper.CONTROLLERS, paper.OMEGA_D_MODES, ("fault_free_gains", "retuned_gains"))))
def test_every_gain_set_of_gcs_paper_is_shipped(shipped_only, name, controller, omega_d_source, gain_set):
    result = paper.tuned(load_scenario(name), controller, gain_set, omega_d_source, progress=_refuse_tuning)
    assert all(np.isfinite(result.gains.as_tuple()))


def test_ekf_lqr_key_ignores_the_last_bits_of_k():
    inner = load_scenario("surveillance").inner_factory("ekf_lqr", "acting")()
    fields = {f: getattr(inner, f) for f in ("name", "q_x", "q_d", "sigma_omega", "noise_variance", "omega_d_source")}
    key = paper.inner_key(inner)
    assert paper.inner_key(SimpleNamespace(K=inner.K.copy(), **fields)) == key
    assert paper.inner_key(SimpleNamespace(K=inner.K * (1.0 + 1e-13), **fields)) == key
    assert paper.inner_key(SimpleNamespace(K=inner.K * (1.0 + 1e-6), **fields)) != key
