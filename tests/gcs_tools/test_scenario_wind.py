"""The shipped wind scenarios (issue 21): hover in 5 m/s mean wind with moderate Dryden turbulence,
both controllers, against the issue's target (position within 1 m, tilt within 25 deg), and the
sweep over wind speed. The default vehicle does not meet the target: with PX4 SIH's drag
(1 N/(m/s) per kg) a 5 m/s wind needs a steady tilt of atan(5/9.81) = 27 deg, and the tilt limit
MPC_TILTMAX_AIR is 30 deg, which turbulence gusts (sigma_u 3 m/s at 5 m for W20 = 30 kt) exceed.
Measured, seeds 0-3: LMI 12.1 / 6.2 / 9.9 / 24.4 m, EKF-LQR 12.2 / 6.2 / 10.0 / 24.8 m off the point,
the tilt 30.9-31.1 deg (LMI) and 30.9-51.7 deg (EKF-LQR), no failsafe; in mean wind alone the
position holds to 0.008 / 0.009 m, the tilt peaks at 30.6 / 44.3 deg leaving the ground; with
MPC_TILTMAX_AIR = 45 (PX4's default) and light turbulence it holds to 0.24 / 0.25 m at 38 / 67 deg).
The target test is strict-xfail: it says so the day it passes."""
from pathlib import Path

import pytest

from gcs_tools.scenario_tests.runner import RunSpec, expand, run_one, shipped_files

WIND = Path(shipped_files()[0]).parent / "wind"


def _run(name, **point):
    r = run_one(RunSpec(str(WIND / f"{name}.yaml"), tuple(sorted(point.items()))))
    return r, {c["name"]: c for c in r["checks"]}


@pytest.mark.parametrize("controller", ["lmi", "ekf_lqr"])
def test_hover_in_wind_flies_without_failsafe_and_drifts_downwind(controller):
    _r, c = _run("hover_wind", controller=controller)
    assert c["failsafe"]["passed"] and c["timeline"]["passed"]
    assert c["position_hold"]["value"] < 50.0  # pushed off by the gusts, not blown away


@pytest.mark.xfail(strict=True, reason="SIH drag at 5 m/s needs 27 deg of tilt; turbulence exceeds the 30 deg "
                                       "limit: 6-25 m / 31-52 deg measured (see the module docstring)")
@pytest.mark.parametrize("controller", ["lmi", "ekf_lqr"])
def test_hover_in_wind_meets_the_issue_target(controller):
    r, _c = _run("hover_wind", controller=controller)
    assert r["passed"]


def test_the_wind_sweep_is_shipped_and_expands():
    specs = expand([WIND / "wind_sweep.yaml"])
    assert len(specs) == 10
    assert {dict(s.point)["params.SIM_WIND_SPD"] for s in specs} == {0, 2.5, 5, 7.5, 10}
