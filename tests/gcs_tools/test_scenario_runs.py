"""Scenario runs (issue 11): `gcs scenario run --all` passes; broken copies fail with their numbers;
two embedded runs give identical logs; JUnit XML; an interrupted sweep resumes."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from gcs_tools.scenario_tests.embedded import EmbeddedBackend
from gcs_tools.scenario_tests.engine import run_scenario
from gcs_tools.scenario_tests.runner import shipped_files
from gcs_tools.scenario_tests.schema import load_file

SHIPPED = {f.stem: f for f in shipped_files()}


def gcs(*args, cwd, timeout=600):
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", "scenario", "run", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd)


def test_all_shipped_scenarios_pass_in_parallel_with_junit(tmp_path):
    out = gcs("--all", "--jobs", "2", "--junit", str(tmp_path / "junit.xml"), cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    n = len(SHIPPED) + 1                     # mid_mission_fault is a sweep over both controllers
    assert f"{n} of {n} passed" in out.stdout
    for stem in SHIPPED:
        assert re.search(rf"^{stem}\S*\s+embedded\s+PASS", out.stdout, re.M), stem
    suite = ET.parse(tmp_path / "junit.xml").getroot()
    assert suite.tag == "testsuite" and suite.get("tests") == str(n)
    assert suite.get("failures") == "0" and suite.get("errors") == "0"
    cases = suite.findall("testcase")
    assert {c.get("classname") for c in cases} == {f"scenarios.{s}" for s in SHIPPED}
    assert all(float(c.get("time")) > 0 for c in cases)
    # every check's value, limit and verdict as properties (issue 25), e.g. the mission with a
    # DO_CHANGE_SPEED item: `items_reached: all` passes with the navigation items PX4 reports
    props = {c.get("name"): {p.get("name"): p.get("value") for p in c.iter("property")} for c in cases}
    msl = props["mission_speed_loiter [embedded]"]
    assert msl["items_reached.value"] == "0 2 3 4 5" and msl["items_reached.passed"] == "true"
    assert msl["time_to_item.limit"] == "24" and 15 < float(msl["time_to_item.value"]) < 24
    assert float(props["square [embedded]"]["max_tilt.value"]) < float(props["square [embedded]"]["max_tilt.limit"])
    for name, p in props.items():
        assert p["timeline.passed"] == "true", name
        checks = {k.rsplit(".", 1)[0] for k in p}
        assert all(f"{c}.value" in p and f"{c}.limit" in p for c in checks), name
    assert not (tmp_path / "out").exists()   # --all writes no sweep files unless asked


def _broken(tmp_path: Path, stem: str, old: str, new: str, name: str) -> Path:
    text = SHIPPED[stem].read_text()
    assert old in text
    p = tmp_path / f"{name}.yaml"
    p.write_text(text.replace(old, new).replace(f"name: {stem}", f"name: {name}"))
    return p


def _edit(path: Path, *replacements: tuple[str, str]) -> None:
    text = path.read_text()
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new)
    path.write_text(text)


def test_broken_copies_fail_with_their_numbers(tmp_path):
    tight = _broken(tmp_path, "square", "path_deviation: {max_m: 1.36}", "path_deviation: {max_m: 0.02}",
                    "square_too_tight")
    short = _broken(tmp_path, "takeoff_hover_land", "duration: 40", "duration: 12", "never_lands")
    out = gcs(str(tight), str(short), "--jobs", "2", "-q", "--junit", str(tmp_path / "j.xml"), cwd=tmp_path)
    assert out.returncode == 1, out.stdout + out.stderr
    assert "0 of 2 passed" in out.stdout
    m = re.search(r"path_deviation: max distance to the planned path (\d+\.\d+) m at t = (\d+\.\d+) s \(> 0.02 m\)",
                  out.stdout)
    assert m, out.stdout
    assert 0.05 < float(m.group(1)) < 1.36 and 0 < float(m.group(2)) < 150
    # the loiter holds at the take-off's altitude (it is reached at once), the landing never comes
    m = re.search(r"items_reached: reached \[0, 1\] \(at (\d+\.\d+), (\d+\.\d+) s\), expected \[0, 1, 2\]: "
                  r"item 2 never reached", out.stdout)
    assert m, out.stdout
    assert 5 < float(m.group(1)) < float(m.group(2)) < 12
    assert re.search(r"landed_disarmed: not landed and disarmed by the end \(t = 12.00 s; limit 26 s\)", out.stdout)
    fails = {c.get("name"): c.find("failure") for c in ET.parse(tmp_path / "j.xml").getroot().findall("testcase")}
    assert fails["square_too_tight [embedded]"].get("message").startswith("path_deviation: max distance")
    assert "item 2 never reached" in fails["never_lands [embedded]"].text


@pytest.mark.slow
def test_broken_copies_of_the_new_checks_fail_with_their_numbers(tmp_path):
    """Issue 25: each new condition, plan and check in a copy of its shipped scenario that must fail."""
    limits = _broken(tmp_path, "goto_brake_hold", "max_distance_m: 18.7, max_overshoot_m: 0.47",
                     "max_distance_m: 1.0, max_overshoot_m: 0.1", "brake_too_tight")
    _edit(limits, ("only: [AUTO.TAKEOFF, AUTO.LOITER, AUTO.LAND]", "only: [AUTO.LOITER, AUTO.LAND]"),
          ("{point: pad, within_m: 0.5}", "{point: pad, within_m: 0.005}"),
          ("altitude_overshoot: {max_m: 0.55}", "altitude_overshoot: {max_m: 0.05}"))
    off_path = _broken(tmp_path, "goto_brake_hold", "mid: {north: 10, east: 0, alt: 6}",
                       "mid: {north: 10, east: 5, alt: 6}", "never_brakes")
    mission = _broken(tmp_path, "mission_speed_loiter", "time_to_item: {item: 2, max_s: 24}",
                      "time_to_item: {item: 2, max_s: 15}", "mission_too_slow")
    _edit(mission, ("optional: true, ", ""),
          ("mode_changes: {none: true, after_event: start}", "mode_changes: {none: true, after_event: guard}"),
          ("loiter_time: {seconds: 4, alt: 12}", "loiter_time: {seconds: 4, alt: 14}"),
          ("altitude_overshoot: {max_m: 0.51}", "altitude_overshoot: {max_m: 0.51, target_m: 12}"))
    velocity = _broken(tmp_path, "offboard_velocity", "{t: 10, v_north: 2, yaw_rate_deg_s: 20}",
                       "{t: 10, v_north: 1.5, yaw_rate_deg_s: 20}", "velocity_elsewhere")
    out = gcs(str(limits), str(off_path), str(mission), str(velocity), "--jobs", "2", "-q", cwd=tmp_path)
    assert out.returncode == 1, out.stdout + out.stderr
    assert "0 of 4 passed" in out.stdout, out.stdout
    text = out.stdout

    def number(pattern: str) -> list[float]:
        m = re.search(pattern, text)
        assert m, (pattern, text)
        return [float(x) for x in m.groups()]

    # braking: the numbers, against the tightened limits
    # From 5 m/s (MPC_XY_CRUISE since #20): 12.5 m and no overshoot (2.0 m and 0.31 m from 1.8 m/s before)
    d, over = number(r"braking: from \d\.\d+ m/s at t = \d+\.\d+ s: braking distance (\d+\.\d+) m \(> 1 m\), "
                     r"overshoot (\d\.\d+) m at t = \d+\.\d+ s \(<= 0.1 m\)")
    assert 8.0 < d < 18.7 and over < 0.1
    assert re.search(r"mode_changes: mode AUTO.TAKEOFF at t = 2.01 s is not in \['AUTO.LOITER', 'AUTO.LAND'\]", text)
    (fp,) = number(r"final_position: final position (\d\.\d+) m from point pad at t = \d+\.\d+ s .*> 0.005 m\)")
    assert 0.005 < fp < 0.5  # 0.011 m with the 5 m/s cruise and jerk-limited legs (#20; 0.127 m in #26, 0.2-0.5 before)
    (alt,) = number(r"altitude_overshoot: highest altitude 6\.\d+ m at t = \d+\.\d+ s: (\d\.\d+) m above the "
                    r"target 6 m \(> 0.05 m\)")
    assert 0.1 < alt < 0.55
    # a condition that never holds: the event and every one waiting on it never fire, and say so
    assert re.search(r"timeline: event brake never fired \(near: \{within_m: 1, point: mid\}, event: go\); "
                     r"event stopped never fired \(speed_below: 0.2, event: brake, after: 3\); event there never "
                     r"fired \(arrived: true, speed_below: 0.2, event: stopped\); event down never fired "
                     r"\(landed: true\)", text), text
    assert "braking: event brake never fired" in text
    # the mission: a guard no longer optional, a check waiting on it, the loiter climbing higher
    assert "timeline: event guard never fired (altitude_above: 30)" in text
    assert "mode_changes: event guard never happened: no window to check" in text
    (dt,) = number(r"time_to_item: item 2 reached at t = \d+\.\d+ s, (\d+\.\d+) s after the mission's start "
                   r"\(> 15 s\)")
    assert 15 < dt < 24
    # the loiter's altitude is flown: 2 m above the 12 m the check still expects
    (alt,) = number(r"altitude_overshoot: highest altitude 14\.\d+ m at t = \d+\.\d+ s: (\d\.\d+) m above the "
                    r"target 12 m \(> 0.51 m\)")
    assert 2.0 < alt < 2.5
    assert re.search(r"path_deviation: max distance to the planned path \d\.\d+ m", text) is None  # still passes
    # the velocity plan: 0.5 m/s slower for 5 s lands about 2.5 m short of the point
    (fp,) = number(r"final_position: final position (\d+\.\d+) m from point end at t = \d+\.\d+ s")
    assert 1.5 < fp < 3.5


def test_an_event_that_never_fired_fails_the_run_unless_optional():
    from gcs_tools.scenario_tests.schema import parse_text
    text = SHIPPED["takeoff_hover_land"].read_text().replace(
        "  - {at: 1.1, do: mission}\n",
        "  - {at: 1.1, do: mission}\n  - {name: cut, when: {reached: 1, altitude_above: 50}, do: {link: cut}}\n")
    r = run_scenario(parse_text(text), EmbeddedBackend)
    assert not r.passed
    (fail,) = r.failures()
    assert fail == "timeline: event cut never fired (reached: 1, altitude_above: 50)"
    timeline = next(c for c in r.checks if c["name"] == "timeline")
    assert (timeline["value"], timeline["limit"]) == (2, 3)
    r = run_scenario(parse_text(text.replace("do: {link: cut}", "optional: true, do: {link: cut}")), EmbeddedBackend)
    assert r.passed, r.failures()
    assert next(c for c in r.checks if c["name"] == "timeline")["detail"] == "2 of 3 events fired (1 optional)"


def test_two_embedded_runs_give_identical_logs(tmp_path):
    sc = load_file(SHIPPED["offboard_box"])
    a = run_scenario(sc, EmbeddedBackend, log_path=tmp_path / "a.tlog")
    b = run_scenario(sc, EmbeddedBackend, log_path=tmp_path / "b.tlog")
    assert a.passed and b.passed
    log_a, log_b = (tmp_path / "a.tlog").read_bytes(), (tmp_path / "b.tlog").read_bytes()
    assert len(log_a) > 100_000 and log_a == log_b and a.digest == b.digest
    assert a.values == b.values and a.events == b.events and a.texts == b.texts
    other = run_scenario(sc.model_copy(update={"seed": 7}), EmbeddedBackend)
    assert other.digest != a.digest          # the log is the flight: another noise seed, other bytes


@pytest.mark.slow
def test_interrupted_sweep_resumes(tmp_path):
    text = SHIPPED["takeoff_hover_land"].read_text() + "sweep:\n  seed: [0, 1, 2]\n"
    f = tmp_path / "thl_sweep.yaml"
    f.write_text(text)
    res = tmp_path / "r.jsonl"
    out = gcs(str(f), "--results", str(res), "--jobs", "2", "-q", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = res.read_text().splitlines()
    assert len(lines) == 3 and all(json.loads(x)["passed"] for x in lines)
    assert (tmp_path / "thl_sweep_sweep.png").stat().st_size > 5000
    res.write_text(lines[0] + "\n" + lines[1][: len(lines[1]) // 2])   # interrupted mid-write
    out = gcs(str(f), "--results", str(res), "--resume", "--jobs", "1", "-q", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "2 runs in" in out.stdout and f"(1 from {res})" in out.stdout
    assert "3 of 3 passed" in out.stdout
    seeds = sorted(json.loads(x)["point"]["seed"] for x in res.read_text().splitlines() if x.startswith("{")
                   and x.endswith("}"))
    assert seeds == [0, 1, 2]


COMMANDS = """\
name: commands
duration: 60
vehicle: {controller: ekf_lqr, params: {MPC_XY_CRUISE: 3.0}}
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.05, do: {takeoff: 5}}
  - {name: up, when: {altitude_above: 4.5, mode: AUTO.LOITER}, do: {goto: {north: 6, east: 8, alt: 5}}}
  - {when: {event: up}, after: 2, do: {param: {MPC_XY_CRUISE: 1.5}}}
  - {when: {since_arming: 25}, do: land}
checks:
  landed_disarmed: {by_s: 60}
  failsafe: none
  final_position: {within_m: 10.5}
"""


def test_commands_takeoff_goto_param_land():
    from gcs_tools.scenario_tests.schema import parse_text
    r = run_scenario(parse_text(COMMANDS), EmbeddedBackend)
    assert r.passed, r.failures()
    acks = {what: result for _t, what, result in r.events if not what.startswith(("event", "stream"))}
    assert acks["takeoff 5"] == "ACCEPTED" and acks["goto 6 8 5"] == "ACCEPTED" and acks["land"] == "ACCEPTED"
    assert acks["param MPC_XY_CRUISE=3"] == "ACCEPTED" and acks["param MPC_XY_CRUISE=1.5"] == "ACCEPTED"
    assert abs(r.values["final_position"] - 10.0) < 0.3        # landed at (6, 8): 10 m from home
    t_goto = next(t for t, what, _ in r.events if what == "event up")
    assert 3.0 < t_goto < 10.0
