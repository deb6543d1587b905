"""Scenario files (issue 11): the schema, its error messages (field, line, what was expected),
that nothing runs when a file is bad, the shipped files, sweeps and the planned path."""
from __future__ import annotations

import math
import subprocess
import sys
import textwrap

import pytest

from gcs_tools.scenario_tests.engine import mission_items, planned_path
from gcs_tools.scenario_tests.runner import expand, shipped_files
from gcs_tools.scenario_tests.schema import (
    ScenarioFileError,
    apply_sweep_point,
    load_file,
    parse_text,
    sweep_points,
)

GOOD = textwrap.dedent("""\
    name: good
    duration: 30
    mission:
      items:
        - takeoff: {alt: 5}
        - waypoint: {north: 10, east: 0, alt: 5}
        - land
    timeline:
      - {at: 1.0, do: arm}
      - {at: 1.1, do: mission}
      - {name: f, when: {reached: 1}, after: 2, do: {fault: {additive: {thrust: -1, tau_theta: -0.1, at: 20}}}}
    checks:
      items_reached: all
      path_deviation: {max_m: 0.5}
      failsafe: none
    sweep:
      seed: [0, 1]
      controller: [lmi, ekf_lqr]
      fault_scale: [0.5, 1.0]
    """)


def errors_of(text: str) -> list[str]:
    with pytest.raises(ScenarioFileError) as exc:
        parse_text(text, "bad.yaml")
    return exc.value.errors


def test_good_file_parses_with_defaults():
    sc = parse_text(GOOD, "good.yaml")
    assert sc.name == "good" and sc.duration == 30.0
    assert sc.vehicle.controller == "lmi" and sc.plant.rotor_limits is True
    assert [it.kind for it in sc.mission.items] == ["takeoff", "waypoint", "land"]
    assert sc.timeline[0].do.kind == "arm" and sc.timeline[2].when.reached == 1
    assert sc.checks.statustext.worst == "ERROR"          # the default check: nothing at ERROR or worse
    assert sc.parameters()["QP_CTRL"] == 0 and sc.parameters()["QP_HOME_ALT"] == 488.0


def test_misspelled_mode_names_field_line_and_expected():
    bad = GOOD.replace("do: mission}", "do: {mode: AUTO.MISION}}")
    (err,) = errors_of(bad)
    assert err.startswith("bad.yaml:10: timeline[1].do.mode: expected a PX4 mode name")
    assert "'AUTO.MISION'" in err


def test_wrong_type_and_range_name_field_and_line():
    bad = GOOD.replace("max_m: 0.5", "max_m: -2").replace("duration: 30", "duration: thirty")
    errs = errors_of(bad)
    assert any(e.startswith("bad.yaml:2: duration: expected a number, got 'thirty'") for e in errs), errs
    assert any(e.startswith("bad.yaml:14: checks.path_deviation.max_m: expected greater than 0") and "got -2" in e
               for e in errs), errs


def test_unknown_field_and_missing_field():
    errs = errors_of(GOOD.replace("  path_deviation:", "  path_deviaton:"))
    assert errs == ["bad.yaml:14: checks.path_deviaton: unknown field (not one of the schema's; see SCENARIOS.md)"]
    errs = errors_of(GOOD.replace("duration: 30\n", ""))
    assert errs == ["bad.yaml:1: duration: required field missing"]


def test_one_of_rules_and_cross_references():
    errs = errors_of(GOOD.replace("- land", "- {land: {}, rtl: {}}"))
    assert len(errs) == 1 and "mission.items[2]" in errs[0] and "exactly one of" in errs[0]
    errs = errors_of(GOOD.replace("{at: 1.0, do: arm}", "{at: 1.0, when: {reached: 0}, do: arm}"))
    assert "timeline[0]" in errs[0] and "either 'at'" in errs[0]
    errs = errors_of(GOOD.replace("failsafe: none", "failsafe: {expect: gcs_lost, after_event: nope}"))
    assert "'nope' is not an event name" in errs[0]
    errs = errors_of(GOOD.replace("do: arm}", "do: jump}"))
    assert "timeline[0].do" in errs[0] and "expected one of arm, disarm" in errs[0]


def test_yaml_syntax_error_has_its_line():
    errs = errors_of("name: x\nduration: [1, 2\n")
    assert errs[0].startswith("bad.yaml:3: not valid YAML")


def test_malformed_file_fails_before_anything_runs(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text(GOOD.replace("sweep:", "x_sweep:").split("x_sweep:")[0])
    bad = tmp_path / "bad.yaml"
    bad.write_text(GOOD.replace("east: 0, alt: 5}", "east: 0, alt: -5}"))
    out = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "scenario", "run", str(good), str(bad), "-q"],
                         capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert out.returncode == 2
    assert f"{bad}:6: mission.items[1].waypoint.alt: expected greater than 0, got -5" in out.stderr
    assert "nothing was run" in out.stderr and "PASS" not in out.stdout + out.stderr


def test_mission_file_beside_the_scenario(tmp_path):
    (tmp_path / "m.waypoints").write_text("QGC WPL 110\n0\t0\t3\t22\t0\t0\t0\t0\t0\t0\t5\t1\n"
                                          "1\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1\n")
    f = tmp_path / "s.yaml"
    f.write_text("name: s\nduration: 20\nmission: {file: m.waypoints}\n")
    sc = load_file(f)
    items = mission_items(sc, tmp_path)
    assert [it.command for it in items] == [22, 21]
    f.write_text("name: s\nduration: 20\nmission: {file: missing.plan}\n")
    with pytest.raises(ScenarioFileError, match=r"s.yaml:3: mission.file: no such file"):
        load_file(f)


def test_every_shipped_file_validates():
    files = shipped_files()
    names = {f.stem for f in files}
    assert {"takeoff_hover_land", "square", "offboard_box", "gcs_loss_mission", "motor_failure",
            "paper_surveillance_fault", "paper_surveillance_no_fault", "paper_lemniscate_fault",
            "paper_lemniscate_no_fault", "mid_mission_fault"} <= names
    for f in files:
        sc = load_file(f)
        assert sc.name == f.stem
    gcs_loss = load_file(next(f for f in files if f.stem == "gcs_loss_mission"))
    assert gcs_loss.vehicle.params["NAV_DLL_ACT"] == 2      # explicit, not the default (PX4's 0)


def test_sweep_is_the_product_of_its_axes():
    sc = parse_text(GOOD)
    points = sweep_points(sc.sweep)
    assert len(points) == 2 * 2 * 2
    assert points[0] == {"controller": "lmi", "fault_scale": 0.5, "seed": 0}
    assert points[1]["seed"] == 1          # the seed fastest
    p = apply_sweep_point(sc, {"controller": "ekf_lqr", "fault_scale": 0.5, "seed": 1})
    assert p.name == "good[controller=ekf_lqr,fault_scale=0.5,seed=1]"
    assert p.seed == 1 and p.vehicle.controller == "ekf_lqr" and p.sweep is None
    assert p.timeline[2].do.fault.additive.thrust == -0.5 and p.timeline[2].do.fault.additive.tau_theta == -0.05
    p = apply_sweep_point(sc, {"fault_at": 33.0})
    assert p.timeline[2].do.fault.additive.at == 33.0


def test_expand_runs_every_sweep_point(tmp_path):
    f = tmp_path / "good.yaml"
    f.write_text(GOOD)
    assert len(expand([f])) == 8 and len(expand([f], sweeps=False)) == 1


def test_planned_path_of_square_and_lemniscate():
    sc = parse_text(textwrap.dedent("""\
        name: p
        duration: 10
        mission:
          items:
            - takeoff: {alt: 10}
            - waypoint: {north: 20, east: 0, alt: 10}
            - lemniscate: {half_width: 2}
            - rtl
        """))
    pts = planned_path(sc, mission_items(sc))
    assert pts[0] == (0.0, 0.0, 0.0) and pts[1] == (0.0, 0.0, -10.0)
    n, e, d = pts[2]
    assert n == pytest.approx(20.0, abs=1e-6) and e == pytest.approx(0.0, abs=1e-6) and d == -10.0
    lem = pts[3:123]
    # eq. (19) from the item's start: x (east) in [-n_a, n_a] about centre e - n_a, back at the start
    assert min(p[1] for p in lem) == pytest.approx(-4.0, abs=1e-3)
    assert max(abs(p[0] - 20.0) for p in lem) == pytest.approx(2 * math.sqrt(2) / 4, rel=1e-2)
    # Back at the start to a micrometre (the figure's end point is sin/cos of 2 pi from the item's
    # start: 1.5e-9 m off with numpy 2.4's trigonometry, 0 with earlier ones).
    assert lem[-1] == pytest.approx((20.0, 0.0, -10.0), abs=1e-6)
    assert pts[-3:] == [(20.0, 0.0, -10.0), (0.0, 0.0, -10.0), (0.0, 0.0, 0.0)] or pts[-1] == (0.0, 0.0, 0.0)


def test_the_scenarios_md_example_is_a_valid_file():
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "SCENARIOS.md").read_text()
    example = text.split("## A complete example", 1)[1].split("```yaml\n", 1)[1].split("```", 1)[0]
    sc = parse_text(example, "SCENARIOS.md")
    assert sc.name == "survey_with_fault" and len(sweep_points(sc.sweep)) == 6
    assert [it.kind for it in sc.mission.items] == ["takeoff", "waypoint", "waypoint", "land"]
