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
    # The paper's flights keep the paper's tuning and measurements whatever the vehicle's
    # defaults (issue 21: the default flies on the EKF, QP_NAV_SRC 1): both set explicitly.
    paper = [load_file(f) for f in files if f.stem.startswith("paper_")]
    assert len(paper) == 4
    for sc in paper:
        assert sc.vehicle.params["QP_TUNING"] == 0 and sc.vehicle.params["QP_NAV_SRC"] == 0, sc.name
        assert sc.environment == {}, sc.name          # still air, no drag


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
    text = (Path(__file__).resolve().parents[2] / "SCENARIOS.md").read_text()
    example = text.split("## A complete example", 1)[1].split("```yaml\n", 1)[1].split("```", 1)[0]
    sc = parse_text(example, "SCENARIOS.md")
    assert sc.name == "survey_with_fault" and len(sweep_points(sc.sweep)) == 6
    assert [it.kind for it in sc.mission.items] == ["takeoff", "waypoint", "waypoint", "land"]


# ------------------------------------------------------------------------------------- issue 25
LAYERED = textwrap.dedent("""\
    name: layered
    duration: 30
    mission:
      items:
        - takeoff: {alt: 5}
        - change_speed: 2
        - waypoint: {north: 10, east: 0, alt: 5}
        - land
    timeline:
      - {at: 1.0, do: arm}
      - {name: go, at: 1.1, do: mission}
      - {name: go, when: {event: cut}, do: hold}
      - {when: {reached: 1}, do: rtl}
      - {at: 31, do: land}
      - {when: {arrived: true}, do: land}
    checks:
      items_reached: [0, 1, 2]
      path_deviation: {max_m: -1}
      failsafe: {expect: gcs_lost, after_event: nope}
    """)


def test_every_error_of_a_file_in_one_pass_with_its_line():
    """Field errors and cross-references together, each at its own line, in line order, in the
    project's words (no pydantic class names)."""
    errs = errors_of(LAYERED)
    assert errs == [
        "bad.yaml:6: mission.items[1].change_speed: expected a mapping (speed), got 2",
        "bad.yaml:12: timeline[2].name: event name 'go' is used twice (first at timeline[1])",
        "bad.yaml:12: timeline[2].when.event: unknown event 'cut' (known: go)",
        "bad.yaml:13: timeline[3].when.reached: item 1 is a change_speed (a DO item): PX4 reports no "
        "MISSION_ITEM_REACHED for it: the event can never fire",
        "bad.yaml:14: timeline[4].at: at 31 s is after the duration (30 s): the event can never fire",
        "bad.yaml:15: timeline[5].when.arrived: arrived needs a goto action in the timeline: the event can never fire",
        "bad.yaml:17: checks.items_reached[1]: item 1 is a change_speed (a DO item): PX4 reports no "
        "MISSION_ITEM_REACHED for it",
        "bad.yaml:18: checks.path_deviation.max_m: expected greater than 0, got -1",
        "bad.yaml:19: checks.failsafe.after_event: 'nope' is not an event name (known: go)",
    ], "\n".join(errs)
    assert not any("instance of" in e or "Input should" in e or "(file)" in e for e in errs)


def test_what_can_never_fire_is_refused_before_anything_flies():
    errs = errors_of("name: x\nduration: 20\ntimeline:\n  - {at: 1, do: arm}\n  - {when: {reached: 0}, do: land}\n"
                     "  - {when: {since_arming: 25}, do: land}\n  - {at: 15, after: 6, do: rtl}\n")
    assert errs == ["bad.yaml:5: timeline[1].when.reached: needs a mission (there is none): the event "
                    "can never fire",
                    "bad.yaml:6: timeline[2].when.since_arming: since_arming 25 s is after the duration (20 s): the "
                    "event can never fire",
                    "bad.yaml:7: timeline[3].at: at 15 s + after 6 s is after the duration (20 s): the event can "
                    "never fire"]
    errs = errors_of(GOOD.replace("{reached: 1}", "{reached: 3}"))
    assert errs == ["bad.yaml:11: timeline[2].when.reached: the mission has no item 3 (items 0-2): the "
                    "event can never fire"]
    # optional changes whether a run fails, not what can never fire
    assert errors_of(GOOD.replace("{reached: 1}, after: 2,", "{reached: 7}, optional: true,"))


def test_cross_references_of_a_scenario_built_in_code_are_checked_too():
    from gcs_tools.scenario_tests.schema import Scenario
    with pytest.raises(ValueError, match=r"timeline\[0\]\.when\.event: unknown event 'x'"):
        Scenario.model_validate({"name": "c", "duration": 10, "timeline": [{"when": {"event": "x"}, "do": "arm"}]})


def test_new_conditions_plans_and_checks_parse():
    sc = parse_text(textwrap.dedent("""\
        name: n
        duration: 60
        points: {pad: {north: 3, east: 4}}
        offboard:
          setpoints:
            - {t: 0, north: 0, east: 0, alt: 5}
            - {t: 5, v_north: 1.5, yaw_rate_deg_s: 30}
            - {t: 9, v_east: 1, a_east: 0.5}
        timeline:
          - {at: 0.5, do: offboard}
          - {name: up, when: {takeoff_done: true}, do: {goto: {north: 3, east: 4, alt: 5}}}
          - {when: {arrived: true, speed_below: 0.2, near: {point: pad, within_m: 6}}, do: hold}
          - {name: brake, when: {near: {north: 1, east: 1, within_m: 0.5}}, optional: true, do: hold}
          - {when: {landed: true}, do: disarm}
        checks:
          mode_changes: {only: [OFFBOARD, AUTO.LOITER], after_event: up}
          braking: {after_event: brake, max_distance_m: 3}
          final_position: {point: pad, within_m: 0.5}
          altitude_overshoot: {max_m: 0.3}
        """))
    sp = sc.offboard.setpoints
    assert sp[0].position == (0, 0, 5) and sp[0].velocity is None
    assert sp[1].velocity == (1.5, 0.0, 0.0) and sp[2].acceleration == (0.0, 0.5, 0.0)
    assert sc.timeline[3].optional and not sc.timeline[1].optional
    assert sc.checks.mode_changes.only == ["OFFBOARD", "AUTO.LOITER"] and sc.checks.braking.settle_s == 5.0
    assert parse_text("name: m\nduration: 9\nchecks: {mode_changes: none}\n").checks.mode_changes.none
    errs = errors_of("name: m\nduration: 9\noffboard:\n  setpoints:\n    - {t: 0, north: 1, alt: 3}\n"
                     "    - {t: 1, yaw_deg: 90}\nchecks:\n  final_position: {point: nowhere, within_m: 1}\n"
                     "  braking: {after_event: up, max_distance_m: 1}\n")
    assert errs == ["bad.yaml:5: offboard.setpoints[0]: a position target has all of north, east and alt",
                    "bad.yaml:6: offboard.setpoints[1]: a setpoint is a position (north, east, alt), a velocity "
                    "(v_north, v_east, v_up) or an acceleration (a_north, a_east, a_up)",
                    "bad.yaml:8: checks.final_position.point: unknown point 'nowhere' (points: none)",
                    "bad.yaml:9: checks.braking.after_event: 'up' is not an event name (known: no named events)"]


def test_setpoint_type_masks():
    """The type_mask of each kind of setpoint: what it does not give is ignored (MAVLink's bits)."""
    from gcs_tools.scenario_tests.ground import M, setpoint_message
    from gcs_tools.scenario_tests.schema import Setpoint
    pos = setpoint_message(Setpoint(t=0, north=1, east=2, alt=3), 1000, 1)
    assert pos.type_mask == 0b0000_1111_1111_1000 and (pos.x, pos.y, pos.z) == (1, 2, -3)
    vel = setpoint_message(Setpoint(t=0, v_north=1.5, v_up=0.5, yaw_rate_deg_s=90), 1000, 1)
    assert vel.type_mask == (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
                             | M.POSITION_TARGET_TYPEMASK_Z_IGNORE | 0b111 << 6 | 1 << 9
                             | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
    assert (vel.vx, vel.vy, vel.vz) == (1.5, 0.0, -0.5) and vel.yaw_rate == pytest.approx(math.pi / 2)
    acc = setpoint_message(Setpoint(t=0, v_east=1, a_east=0.5, yaw_deg=180), 1000, 1)
    assert acc.type_mask == 0b111 | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE and acc.afy == 0.5
    assert acc.yaw == pytest.approx(math.pi)


def test_loiter_time_altitude_and_the_items_px4_reports():
    from gcs_tools.scenario_tests.engine import reported_items
    sc = parse_text(textwrap.dedent("""\
        name: l
        duration: 60
        mission:
          items:
            - takeoff: {alt: 8}
            - change_speed: {speed: 4}
            - loiter_time: {seconds: 2}
            - waypoint: {north: 10, east: 0, alt: 8}
            - loiter_time: {seconds: 4, alt: 12}
            - land
        checks: {items_reached: all}
        """))
    items = mission_items(sc)
    # without an altitude, the altitude it is at (0 was the ground); with one, that altitude
    assert [it.z for it in items if it.command == 19] == [8.0, 12.0]
    assert reported_items(items) == [0, 2, 3, 4, 5]          # DO_CHANGE_SPEED (178) is never reported
    pts = planned_path(sc, items)
    assert pts[-3][2] == -12.0 and pts[-3][0] == pytest.approx(10.0, abs=1e-6)


def test_every_scenarios_md_example_is_a_valid_file_and_lists_every_field():
    """Every yaml block of SCENARIOS.md validates; every condition, action, check, item and
    setpoint field of the schema has its line there."""
    from pathlib import Path

    from gcs_tools.scenario_tests.schema import Action, Checks, MissionItem, Setpoint, When
    text = (Path(__file__).resolve().parents[2] / "SCENARIOS.md").read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```yaml\n")[1:]]
    assert len(blocks) >= 4
    names = [parse_text(b, "SCENARIOS.md").name for b in blocks]
    assert {"goto_brake_hold", "mission_speed_loiter", "offboard_velocity"} <= set(names)
    for model in (When, Action, Checks, MissionItem):
        for field in model.model_fields:
            assert f"`{field}" in text or f"{{{field}:" in text, (model.__name__, field)
    for field in Setpoint.model_fields:
        assert field in text, field


def test_plant_heading_and_sim_gps_used_reach_the_plant_config():
    """``plant: {heading_deg}`` and the SIM_GPS_USED parameter set the plant's start (heading,
    satellites used); the defaults are the vehicle's (East, 10 satellites)."""
    sc = parse_text("name: h\nduration: 5\nplant: {heading_deg: 135}\nvehicle: {params: {SIM_GPS_USED: 0}}\n")
    c = sc.plant_config()
    assert (c.heading_deg, c.gnss_satellites) == (135.0, 0)
    c = parse_text("name: h\nduration: 5\n").plant_config()
    assert (c.heading_deg, c.gnss_satellites) == (90.0, 10)
    with pytest.raises(ScenarioFileError):
        parse_text("name: h\nduration: 5\nplant: {heading_deg: 400}\n")
