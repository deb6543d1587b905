"""Parameter registry: names, ranges, float32 storage, files."""
import math

import pytest

from autopilot.parameters import PARAMETERS, ParameterRegistry, ParamSpec, SetStatus, float32


def test_every_declared_name_fits_mavlink_and_defaults_are_in_range():
    names = [s.name for s in PARAMETERS]
    assert len(names) == len(set(names))
    assert all(1 <= len(n) <= 16 for n in names)
    for required in ("MAV_SYS_ID", "QP_CTRL", "QP_VEL_P", "MPC_XY_P", "MPC_Z_P", "QP_POS_I", "MPC_XY_CRUISE",
                     "COM_DL_LOSS_T", "COM_OF_LOSS_T", "NAV_DLL_ACT", "QP_HOME_LAT", "QP_HOME_LON",
                     "QP_HOME_ALT", "QP_SIM_SPEED", "MIS_TAKEOFF_ALT"):
        assert required in names


def test_long_names_are_rejected():
    with pytest.raises(ValueError):
        ParamSpec("THIS_NAME_IS_TOO_LONG", 1.0, 0.0, 2.0, "", "x")


def test_set_checks_range_finiteness_and_type():
    reg = ParameterRegistry()
    r = reg.set("COM_DL_LOSS_T", 5.5)
    assert r.ok and reg["COM_DL_LOSS_T"] == 5.5
    r = reg.set("COM_DL_LOSS_T", 0.5)
    assert r.status is SetStatus.OUT_OF_RANGE and r.value == 5.5 and reg["COM_DL_LOSS_T"] == 5.5
    assert reg.set("COM_DL_LOSS_T", math.nan).status is SetStatus.NOT_FINITE
    assert reg.set("NAV_DLL_ACT", 1.5).status is SetStatus.NOT_INTEGER
    assert reg.set("NO_SUCH_PARAM", 1.0).status is SetStatus.UNKNOWN
    assert reg.set("NAV_DLL_ACT", 3).ok and reg.get_int("NAV_DLL_ACT") == 3


def test_real32_values_are_stored_as_float32():
    reg = ParameterRegistry()
    r = reg.set("MPC_XY_CRUISE", 3.123456789)
    assert r.ok and reg["MPC_XY_CRUISE"] == float32(3.123456789) != 3.123456789
    # The rounded value sent back by a client is accepted at the range end (0.2).
    assert float32(0.2) != 0.2 and reg.set("MPC_XY_CRUISE", float32(0.2)).ok
    # The home's coordinates are the exception: doubles (tests/autopilot/mavlink/test_home_precision.py).
    assert reg.set("QP_HOME_LAT", 47.123456789).ok and reg["QP_HOME_LAT"] == 47.123456789


def test_listeners_see_accepted_changes_only():
    reg = ParameterRegistry()
    seen = []
    reg.on_change(lambda n, v: seen.append((n, v)))
    reg.set("MPC_XY_CRUISE", 3.0)
    reg.set("MPC_XY_CRUISE", 300.0)
    assert seen == [("MPC_XY_CRUISE", 3.0)]


def test_save_and_load_round_trip_and_qgc_format(tmp_path):
    reg = ParameterRegistry()
    reg.set("MPC_XY_CRUISE", 3.25)
    reg.set("NAV_DLL_ACT", 3)
    path = tmp_path / "p.parm"
    reg.save(path)
    other = ParameterRegistry()
    assert other.load(path) == []
    assert other["MPC_XY_CRUISE"] == 3.25 and other.get_int("NAV_DLL_ACT") == 3
    qgc = tmp_path / "q.params"
    qgc.write_text("# Onboard parameters\n# Vehicle-Id Component-Id Name Value Type\n"
                   "1\t1\tCOM_OF_LOSS_T\t2.5\t9\n1\t1\tNAV_DLL_ACT\t9\t6\n")
    refused = other.load(qgc)
    assert other["COM_OF_LOSS_T"] == 2.5
    assert len(refused) == 1 and refused[0].status is SetStatus.OUT_OF_RANGE
    bad = tmp_path / "bad.parm"
    bad.write_text("JUST_A_NAME\n")
    with pytest.raises(ValueError):
        other.load(bad)


def test_ranges_follow_px4_where_px4_has_the_parameter():
    reg = ParameterRegistry()
    # PX4 commander_params.yaml: COM_DL_LOSS_T min 5, max 300 (1 s gave false losses with a 1 Hz GCS).
    assert reg.set("COM_DL_LOSS_T", 4.9).status is SetStatus.OUT_OF_RANGE
    assert reg.set("COM_DL_LOSS_T", 5.0).ok and reg.set("COM_DL_LOSS_T", 300.0).ok
    assert reg.set("COM_DL_LOSS_T", 300.5).status is SetStatus.OUT_OF_RANGE
    # PX4 MAV_SYS_ID: 1 .. 250.
    assert reg.set("MAV_SYS_ID", 251).status is SetStatus.OUT_OF_RANGE and reg.set("MAV_SYS_ID", 250).ok


def test_param_set_with_an_unknown_param_type_is_refused_not_taken_as_a_float():
    from autopilot.mavlink.dialect import mavlink2
    from autopilot.mavlink.params import ParamProtocol

    reg = ParameterRegistry()
    proto = ParamProtocol(reg)
    before = reg["MPC_XY_CRUISE"]
    for bad_type in (0, 11, 200, mavlink2.MAV_PARAM_TYPE_REAL64, mavlink2.MAV_PARAM_TYPE_INT64):
        replies = proto.handle(mavlink2.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", 3.0, bad_type))
        assert [r.get_type() for r in replies] == ["PARAM_VALUE", "STATUSTEXT"]
        assert replies[0].param_value == pytest.approx(before) and reg["MPC_XY_CRUISE"] == before
        assert replies[1].text == f"param MPC_XY_CRUISE: type {bad_type} refused"
    replies = proto.handle(mavlink2.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", 3.0,
                                                              mavlink2.MAV_PARAM_TYPE_REAL32))
    assert [r.get_type() for r in replies] == ["PARAM_VALUE"] and reg["MPC_XY_CRUISE"] == 3.0


def test_parameters_are_read_through_their_handles_not_by_string():
    """A walk of a parameter reaches every use (issue 19): no source file names a declared
    parameter in a string literal (it reads ``params[P.NAME]``); every handle is used."""
    import io
    import re
    import tokenize
    from pathlib import Path

    from autopilot import parameters as P

    root = Path(P.__file__).resolve().parents[1]
    names = {s.name for s in P.PARAMETERS}
    by_string, used = [], set()
    for path in sorted([*root.glob("autopilot/**/*.py"), *root.glob("gcs_tools/**/*.py")]):
        if path.name == "parameters.py" and path.parent.name == "autopilot":
            continue
        src = path.read_text()
        used.update(re.findall(r"\bP\.([A-Z][A-Z0-9_]+)\b", src))
        for tok in tokenize.generate_tokens(io.StringIO(src).readline):
            if tok.type == tokenize.STRING and tok.string[1:-1] in names and tok.string[0] in "\"'":
                by_string.append(f"{path.relative_to(root)}:{tok.start[0]}: {tok.string}")
    assert by_string == []
    assert isinstance(P.MPC_XY_CRUISE, P.Param) and P.MPC_XY_CRUISE == "MPC_XY_CRUISE"
    assert P.MPC_XY_CRUISE.unit == "m/s" and P.MPC_XY_CRUISE.range == (0.2, 10.0)
    assert [n for n in used if n not in names] == []  # no handle that is not a declaration
    # SYS_AUTOSTART is read by the registry's users as a list only; a PX4 parameter fixed at
    # one value (min == max: issue 20) is declared to answer clients, and no code reads it;
    # the registry's own rules (`outer_gains_fly`) read their parameters in parameters.py.
    fixed = {s.name for s in P.PARAMETERS if s.min == s.max}
    import inspect
    used.update(re.findall(r"value_of\(([A-Z][A-Z0-9_]+)\)", inspect.getsource(P.outer_gains_fly)))
    assert sorted(names - used - fixed) == ["SYS_AUTOSTART"]


def test_the_default_vehicle_is_tuning_3():
    """TUNING_3 (QP_TUNING 3, QP_ATT_SRC 1, MPC_Z_P 5) is the default vehicle since session 20: the
    tests that fly a TUNING_3 case beside a default one keep the TUNING_3 case `slow` (the same
    flight; issue 23). Should the defaults move, this fails: bring those cases back to the default suite."""
    from gcs_tools.fault_delay import TUNING_3
    defaults = ParameterRegistry()
    assert {name: defaults[name] for name in TUNING_3} == {name: float(v) for name, v in TUNING_3.items()}
