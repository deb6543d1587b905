"""tools/px4_tests/assemble.py on a tiny stand-in for PX4's files: our additions land once, in
the right folder, as valid Python; a second run gives the same folders; PX4's text is kept.

The stand-in files are not PX4's (those are not in the project); the additions are the real ones.
"""
import importlib.util
from pathlib import Path

import iniconfig

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("px4_assemble", ROOT / "tools" / "px4_tests" / "assemble.py")
assemble = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(assemble)

# The names of PX4's autopilot_tester.py that the additions use, and a class to append to.
TESTER = ("import math\nimport threading\nfrom typing import Any, List\n\nFlightMode = object\n"
          "MissionRawError = Exception\nMANUAL_CONTROL_RATE_HZ = 50\n\n\n"
          "class AutopilotTester:\n\n    def arm(self) -> None:\n        pass\n")
INI = "[pytest]\nmarkers =\n    multicopter: multicopter tests\n"
KEYS = {  # the first marked line of each addition
    "methods": "# quadpilot reconstruction: the rest of this file is not PX4's text",
    "geofence": "# quadpilot reconstruction: the methods below are called by PX4's geofence tests",
    "constant": "# quadpilot reconstruction: MAV_RESULT_TEMPORARILY_REJECTED",
    "fixture": "# quadpilot reconstruction: the tester_geofence fixture",
}


def _stand_in(src: Path) -> None:
    src.mkdir()
    for name in assemble.MAIN_FILES | assemble.GEOFENCE_FILES:
        text = {"autopilot_tester.py": TESTER, "pytest.ini": INI}.get(name, f"# PX4's {name}\n")
        (src / name).write_text(text)


def _tree(folder: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(folder.iterdir())}


def test_additions_land_once_in_their_folders(tmp_path):
    src, dest = tmp_path / "px4", tmp_path / "out"
    _stand_in(src)
    assert assemble.assemble(src, dest, check=False) == []
    main, geofence = _tree(dest / assemble.MAIN_FOLDER), _tree(dest / assemble.GEOFENCE_FOLDER)

    assert set(main) == set(assemble.MAIN_FILES) | set(assemble.MAIN_PLACEHOLDERS) | {assemble.STAMP}
    assert len(main) - 1 == 30 and len(geofence) - 1 == 36
    # PX4's loiter tester replaces the placeholder in the geofence folder only.
    assert geofence["autopilot_tester_loiter.py"] == "# PX4's autopilot_tester_loiter.py\n"
    assert "placeholder" in main["autopilot_tester_loiter.py"]

    counts = {folder: {key: text.count(line) for key, line in KEYS.items()}
              for folder, text in (("main", main["autopilot_tester.py"] + main["conftest.py"]),
                                   ("geofence", geofence["autopilot_tester.py"] + geofence["conftest.py"]))}
    assert counts == {"main": {"methods": 1, "geofence": 0, "constant": 1, "fixture": 0},
                      "geofence": {"methods": 1, "geofence": 1, "constant": 1, "fixture": 1}}
    for tester in (main["autopilot_tester.py"], geofence["autopilot_tester.py"]):
        assert tester.startswith(TESTER)                  # PX4's text first, unchanged
        namespace: dict = {}
        exec(compile(tester, "autopilot_tester.py", "exec"), namespace)
        # The methods went into the class, the constant after it.
        assert {"arm", "get_param_int", "send_manual_control_input", "start_recording_takeoff",
                "stop_recording_takeoff"} <= set(vars(namespace["AutopilotTester"]))
        assert namespace["MAV_RESULT_TEMPORARILY_REJECTED"] == 1
    geofence_methods = {"arm_and_take_off", "keep_manual_control_alive", "upload_fence_items",
                        "download_fence_items", "keep_sticks_centered_for", "check_flight_mode_for",
                        "observe_event"}
    exec(compile(geofence["autopilot_tester.py"], "autopilot_tester.py", "exec"), namespace := {})
    assert geofence_methods <= set(vars(namespace["AutopilotTester"]))

    # The marker reaches pytest's markers; the comment line beside it does not.
    (tmp_path / "pytest.ini").write_text(main["pytest.ini"])
    markers = iniconfig.IniConfig(tmp_path / "pytest.ini")["pytest"]["markers"].splitlines()
    assert markers == ["multicopter: multicopter tests",
                       "sih_blind_descent: SIH blind descent tests (test_multicopter_failsafe.py)"]


def test_a_second_run_and_an_assembled_source_change_nothing(tmp_path):
    src, dest = tmp_path / "px4", tmp_path / "out"
    _stand_in(src)
    assemble.assemble(src, dest, check=False)
    first = {f: _tree(dest / f) for f in (assemble.MAIN_FOLDER, assemble.GEOFENCE_FOLDER)}
    assemble.assemble(src, dest, check=False)
    assert {f: _tree(dest / f) for f in first} == first
    # A source that already has the additions (an assembled folder) does not get them twice.
    again = tmp_path / "again"
    assert assemble.assemble(dest / assemble.GEOFENCE_FOLDER, again, check=False) == []
    assert _tree(again / assemble.GEOFENCE_FOLDER)["autopilot_tester.py"] \
        == first[assemble.GEOFENCE_FOLDER]["autopilot_tester.py"]


def test_other_versions_are_refused_and_nothing_is_written(tmp_path):
    src, dest = tmp_path / "px4", tmp_path / "out"
    _stand_in(src)
    (src / "test_fence_upload.py").unlink()
    problems = assemble.assemble(src, dest)
    assert "test_fence_upload.py: missing" in problems
    assert f"autopilot_tester.py: {len(TESTER)} characters, the version used has 55300" in problems
    assert len(problems) == len(assemble.MAIN_FILES) + len(assemble.GEOFENCE_FILES)
    assert not dest.exists()
    # A folder this script did not make is not replaced.
    (src / "test_fence_upload.py").write_text("# PX4's\n")
    (dest / assemble.MAIN_FOLDER).mkdir(parents=True)
    (dest / assemble.MAIN_FOLDER / "mine.txt").write_text("keep")
    try:
        assemble.assemble(src, dest, check=False)
    except SystemExit as e:
        assert "was not made by this script" in str(e)
    else:
        raise AssertionError("an unknown folder was replaced")
    assert (dest / assemble.MAIN_FOLDER / "mine.txt").read_text() == "keep"
