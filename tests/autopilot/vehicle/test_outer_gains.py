"""The outer gains as PX4's parameters (issue 20): MPC_XY_P and MPC_Z_P, the horizontal and the
vertical position P gains, act in flight at once (as PX4's parameter update), each on its own
axes; a set the cascade check finds unstable, or one that does not fly, is refused; QP_POS_P (the
one gain of before) is refused naming them. Lockstep, socket-free (`mavlink_helpers.Driver`)."""
from __future__ import annotations

import numpy as np
import pytest
from mavlink_helpers import Driver, M, hover

from autopilot import parameters as P
from autopilot.control.gains import VEHICLE_GAINS
from autopilot.mavlink.params import decode_value, encode_value
from autopilot.parameters import INT32, ParameterRegistry, SetStatus
from gcs_tools.fault_delay import TUNING_1

STEP = np.array([0.2, 0.0, 0.1])
"""Hold-point step [m] (x, y, z; small: the tilt stays near 7 deg, far from MPC_TILTMAX_AIR)."""


def _param_set(d: Driver, name: str, value: float):
    replies = d.send(M.MAVLink_param_set_message(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32))
    values = [m.param_value for m in replies if m.get_type() == "PARAM_VALUE"]
    texts = [m.text for m in replies if m.get_type() == "STATUSTEXT"]
    return values[0], texts


def _step_response(params: dict | None = None) -> np.ndarray:
    """Hover, set `params` in flight, step the hold point by STEP; displacement [m] every 10 ms for 4 s."""
    d = Driver({"QP_CTRL": 0})
    hover(d, 3.0)
    d.run(1.0)
    for name, value in (params or {}).items():
        echoed, texts = _param_set(d, name, value)
        assert echoed == pytest.approx(value) and not texts
    start = np.array(d.vehicle.status.position)
    d.vehicle.controller.fc.hold(tuple(start + STEP))
    out = []
    for _ in range(400):
        d.run(0.01)
        out.append(np.array(d.vehicle.status.position) - start)
    return np.array(out)


@pytest.fixture(scope="module")
def responses():
    return {"default": _step_response(), "xy": _step_response({"MPC_XY_P": 1.5}),
            "z": _step_response({"MPC_Z_P": 1.0})}


def _effects(responses):
    """Largest change [m] of the x and the z response by each parameter change."""
    a = responses["default"]
    return {(key, axis): float(np.max(np.abs(responses[key][:, axis] - a[:, axis])))
            for key in ("xy", "z") for axis in (0, 2)}


def test_mpc_xy_p_changes_the_horizontal_response_and_not_the_vertical(responses):
    a, b = responses["default"], responses["xy"]
    effect = _effects(responses)
    print({k: round(v, 5) for k, v in effect.items()})
    # a slower horizontal loop: at 0.5 s the default is past half the step, 1.5 1/s well short
    assert a[49, 0] / STEP[0] - b[49, 0] / STEP[0] > 0.2
    assert effect["xy", 0] > 0.3 * STEP[0]
    # on z, a tenth of what MPC_Z_P does there (what is left: the tilt's cos, a second-order
    # coupling of the nonlinear plant: 5.6 mm on this 0.1 m step)
    assert effect["xy", 2] < 0.1 * effect["z", 2]


def test_mpc_z_p_changes_the_vertical_response_and_not_the_horizontal(responses):
    effect = _effects(responses)
    assert effect["z", 2] > 0.3 * STEP[2]
    assert effect["z", 0] < 0.1 * effect["xy", 0]


def test_defaults_are_the_vehicle_gains_to_the_bit():
    g = VEHICLE_GAINS["lmi"]
    reg = ParameterRegistry()
    assert (reg[P.QP_VEL_P], reg[P.MPC_XY_P], reg[P.MPC_Z_P], reg[P.QP_POS_I]) == (g.k_p1, g.k_p2, g.k_p2_z, g.k_i2)


def test_an_unstable_set_is_refused_per_axis_and_a_stable_one_acts_in_flight():
    d = Driver({**TUNING_1, "QP_CTRL": 0})   # the figures are QP_TUNING 1's LMI loop's
    hover(d, 3.0)
    fc = d.vehicle.controller.fc
    # 12 1/s horizontally: the x/y loops are unstable with the LMI loop's lag (test_cascade)
    value, texts = _param_set(d, "MPC_XY_P", 12.0)
    assert value == pytest.approx(VEHICLE_GAINS["lmi"].k_p2) and fc.gains.k_p2 == VEHICLE_GAINS["lmi"].k_p2
    assert "cascade unstable" in " ".join(texts)
    # the same gain vertically is stable, and flies from the next step on
    value, texts = _param_set(d, "MPC_Z_P", 12.0)
    assert value == 12.0 and not texts and fc.gains.k_p2_z == 12.0 and fc.gains.k_p2 == VEHICLE_GAINS["lmi"].k_p2
    assert d.vehicle.controller.fc is fc                 # retuned in place, not rebuilt
    d.run(2.0)
    assert d.vehicle.landed_state == M.MAV_LANDED_STATE_IN_AIR
    # k_i2 changes bumplessly: the integral's share of the velocity set-point stays
    before = fc.gains.k_i2 * fc._pi[0:3].copy()
    fc.retune(type(fc.gains)(fc.gains.k_p1, fc.gains.k_p2, 2.0 * fc.gains.k_i2, fc.gains.k_p2_z))
    assert np.allclose(fc.gains.k_i2 * fc._pi[0:3], before, rtol=1e-15, atol=0.0)


def test_gains_that_would_not_fly_are_refused_and_qp_pos_p_names_its_successors(tmp_path):
    d = Driver({"QP_CTRL": 0, "QP_TUNING": 0})
    params = d.vehicle.params
    r = params.set(P.MPC_XY_P, 2.0)
    assert r.status is SetStatus.REFUSED and "QP_GAINS 1" in r.message and params[P.MPC_XY_P] != 2.0
    assert params.set(P.QP_GAINS, 1).ok and params.set(P.MPC_XY_P, 2.0).ok
    # QP_POS_P, retired: a file naming it is refused with what replaces it (not dropped, not mapped)
    old = tmp_path / "old.params"
    old.write_text("QP_POS_P 2.5\nMPC_XY_CRUISE 4.0\n")
    refused = ParameterRegistry().load(old)
    assert len(refused) == 1 and refused[0].status is SetStatus.UNKNOWN
    assert "MPC_XY_P (horizontal) and MPC_Z_P (vertical)" in refused[0].message
    replies = d.send(M.MAVLink_param_set_message(1, 1, b"QP_POS_P", 2.5, M.MAV_PARAM_TYPE_REAL32))
    assert [m.get_type() for m in replies][0] == "PARAM_ERROR"
    assert any("MPC_XY_P" in getattr(m, "full_text", m.text) for m in replies if m.get_type() == "STATUSTEXT")


def test_a_file_is_checked_whole_against_the_cascade(tmp_path):
    """A file's gains are judged as the set it makes: MPC_XY_P 11 alone is stable (marginal) with
    the vehicle's LMI loop, QP_POS_I 3 alone too, both together are not: both are refused,
    nothing of them set (line by line, the first would have been set and the second refused)."""
    d = Driver({**TUNING_1, "QP_CTRL": 0})
    params = d.vehicle.params
    assert params.check(P.MPC_XY_P, 11.0).ok and params.check(P.QP_POS_I, 3.0).ok
    both = tmp_path / "both.params"
    both.write_text("MPC_XY_P 11.0\nQP_POS_I 3.0\nMPC_XY_CRUISE 4.0\n")
    refused = params.load(both)
    assert [r.status for r in refused] == [SetStatus.REFUSED] * 2
    assert "cascade unstable" in refused[0].message
    assert params[P.MPC_XY_P] == VEHICLE_GAINS["lmi"].k_p2 and params[P.MPC_XY_CRUISE] == 4.0
    one = tmp_path / "one.params"
    one.write_text("MPC_XY_P 11.0\n")
    assert params.load(one) == [] and d.vehicle.controller.fc.gains.k_p2 == 11.0


def test_every_registry_refuses_a_gain_that_would_not_fly(tmp_path):
    """Without a vehicle too (`sitl up --params`, overrides): under QP_TUNING 0 with QP_GAINS 0
    the gain parameters are refused; overrides are judged together, in any order."""
    with pytest.raises(ValueError, match="QP_GAINS 1"):
        ParameterRegistry(overrides={"MPC_XY_P": 2.0, "QP_TUNING": 0})
    reg = ParameterRegistry(overrides={"MPC_XY_P": 2.0, "QP_GAINS": 1, "QP_TUNING": 0})
    assert reg[P.MPC_XY_P] == 2.0
    f = tmp_path / "paper.params"
    f.write_text("QP_TUNING 0\nMPC_Z_P 2.0\n")
    fresh = ParameterRegistry()
    # the gain would not fly, and the switch would leave it unflown: both refused
    assert [r.status for r in fresh.load(f)] == [SetStatus.REFUSED] * 2
    assert fresh[P.MPC_Z_P] == VEHICLE_GAINS["lmi"].k_p2_z


def _param_set_int(d: Driver, name: str, value: int):
    raw = encode_value(value, INT32)
    replies = d.send(M.MAVLink_param_set_message(1, 1, name.encode(), raw, M.MAV_PARAM_TYPE_INT32))
    values = [decode_value(m.param_value, m.param_type) for m in replies if m.get_type() == "PARAM_VALUE"]
    texts = [m.text for m in replies if m.get_type() == "STATUSTEXT"]
    return values, texts


def test_a_switch_that_would_leave_a_set_gain_unflown_is_refused():
    """QP_TUNING 0 or QP_GAINS 0 (the paper's outer gains) while MPC_XY_P or MPC_Z_P holds a value
    of its own would leave that value set and no longer flown: the switch is refused (PARAM_VALUE
    with the old value, STATUSTEXT naming the gain and what to do), as a gain set that would not
    fly is; with the gains at their defaults, or QP_GAINS 1, it is accepted."""
    d = Driver({"QP_CTRL": 0})
    params = d.vehicle.params
    tuning = params[P.QP_TUNING]                                 # the vehicle's (1 or more)
    assert _param_set(d, "MPC_XY_P", 2.0) == (2.0, [])          # flown
    values, texts = _param_set_int(d, "QP_TUNING", 0)
    assert values == [float(tuning)] and params[P.QP_TUNING] == tuning
    reason = " ".join("".join(texts).split())
    assert reason.startswith("param refused: QP_TUNING 0 refused: the paper's outer gains would leave "
                             "MPC_XY_P 2 unflown")
    assert "set QP_GAINS 1 to fly it, or set it to the default" in reason
    assert _param_set_int(d, "QP_GAINS", 1) == ([1.0], [])
    assert _param_set_int(d, "QP_TUNING", 0) == ([0.0], [])   # QP_GAINS 1: MPC_XY_P flies
    values, texts = _param_set_int(d, "QP_GAINS", 0)
    assert values == [1.0] and "MPC_XY_P 2 unflown" in " ".join("".join(texts).split())
    r = params.set(P.MPC_Z_P, 1.5)
    assert r.ok
    r = params.set(P.QP_GAINS, 0)
    assert r.status is SetStatus.REFUSED and "MPC_XY_P 2, MPC_Z_P 1.5 unflown" in r.message
    assert "set QP_GAINS 1 to fly them, or set them to the default" in r.message
    # back to the defaults: the switch is accepted, and a gain set then refused (it would not fly)
    assert params.set(P.MPC_XY_P, VEHICLE_GAINS["lmi"].k_p2).ok
    assert params.set(P.MPC_Z_P, VEHICLE_GAINS["lmi"].k_p2_z).ok
    assert params.set(P.QP_GAINS, 0).ok and params[P.QP_TUNING] == 0
    assert params.set(P.MPC_XY_P, 2.0).status is SetStatus.REFUSED
    # a file judged whole: the switch and the gains' defaults together pass, the switch alone not
    fresh = ParameterRegistry(overrides={"MPC_Z_P": 1.5})
    assert fresh.set_many({"QP_TUNING": 0}) and fresh[P.QP_TUNING] == tuning
    assert fresh.set_many({"QP_TUNING": 0, "MPC_Z_P": VEHICLE_GAINS["lmi"].k_p2_z}) == [] and fresh[P.QP_TUNING] == 0
