"""Assemble the folders of PX4's MAVSDK tests that tools/px4_mavsdk_tests.py runs against `sitl up`.

    python tools/px4_tests/assemble.py SRC_DIR DEST_DIR            # e.g. /work/px4_fetch /work
    python tools/px4_tests/assemble.py SRC_DIR DEST_DIR --no-check  # other versions, at your risk

SRC_DIR holds PX4's files (PX4-Autopilot ``test/mavsdk_tests``), fetched from the stored index in
the versions that README.md lists: they are not ours and are not in the project. Each is checked
against its character count (the index holds several versions of most files). DEST_DIR gets

* ``px4_mavsdk_tests_new/``: the multicopter tests, their testers and helpers, with our additions
  appended to ``autopilot_tester.py`` and ``pytest.ini`` and our placeholder testers;
* ``px4_geofence_tests/``: the same and PX4's geofence tests, the geofence tester, PX4's loiter
  tester (instead of the placeholder) and the geofence geometry, with the geofence additions
  appended to ``autopilot_tester.py`` and ``conftest.py``.

PX4's text is copied unchanged; every addition is marked "quadpilot reconstruction" and appended
(so PX4's line numbers stay PX4's), and one already in a file is not appended again. A folder is
rebuilt whole each time (a folder that this script did not make is not replaced), so running it
twice gives the same folders.
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ADDITIONS = HERE / "additions"
PLACEHOLDERS = HERE / "placeholders"
MARK = "quadpilot reconstruction"
STAMP = ".quadpilot-assembled"
"""A file in each assembled folder: it tells this script that it may replace the folder."""

MAIN_FOLDER = "px4_mavsdk_tests_new"
GEOFENCE_FOLDER = "px4_geofence_tests"

# PX4's files (stored path test/mavsdk_tests/NAME) and the character count of the version used.
MAIN_FILES = {
    "autopilot_tester.py": 55300,
    "autopilot_tester_follow_me.py": 13914,
    "autopilot_tester_rtl.py": 12735,
    "conftest.py": 4005,
    "geometry.py": 3114,
    "multicopter_mission_geofence_avoid.plan": 5168,
    "pytest.ini": 860,
    "requirements.txt": 21,
    "takeoff_checks.py": 5929,
    "test_command_int.py": 1397,
    "test_mavlink_battery_status.py": 3737,
    "test_mavlink_param_validation.py": 10020,
    "test_mission_raw_items.py": 3841,
    "test_multicopter_basics.py": 1358,
    "test_multicopter_failsafe.py": 4004,
    "test_multicopter_failure_injection.py": 6953,
    "test_multicopter_follow_me.py": 1451,
    "test_multicopter_home.py": 1726,
    "test_multicopter_manual.py": 2281,
    "test_multicopter_mission.py": 1423,
    "test_multicopter_mission_do_jump.py": 1215,
    "test_multicopter_offboard.py": 1660,
    "test_multicopter_rtl.py": 2229,
    "test_multicopter_rtl_with_geofence.py": 1462,
    "test_param_ftp.py": 4366,
}
GEOFENCE_FILES = {
    "autopilot_tester_geofence.py": 11783,
    "autopilot_tester_loiter.py": 13289,
    "geofence_geometry.py": 3306,
    "test_fence_levels.py": 7684,
    "test_fence_upload.py": 4072,
    "test_multicopter_contingency_geofence.py": 5715,
    "test_multicopter_emergency_geofence.py": 10208,
}

# What each folder appends to which PX4 file, in order (methods inside the tester class first,
# then the module's constant after it).
MAIN_APPENDS = {
    "autopilot_tester.py": ("autopilot_tester.methods.append", "autopilot_tester.constants.append"),
    "pytest.ini": ("pytest.ini.append",),
}
GEOFENCE_APPENDS = {
    "autopilot_tester.py": ("autopilot_tester.methods.append", "autopilot_tester.geofence.append",
                            "autopilot_tester.constants.append"),
    "pytest.ini": ("pytest.ini.append",),
    "conftest.py": ("conftest.geofence.append",),
}
MAIN_PLACEHOLDERS = ("autopilot_tester_calibration.py", "autopilot_tester_flow.py",
                     "autopilot_tester_loiter.py", "autopilot_tester_pusher_failure.py",
                     "autopilot_tester_vision_target.py")
GEOFENCE_PLACEHOLDERS = tuple(name for name in MAIN_PLACEHOLDERS if name not in GEOFENCE_FILES)


def read(path: Path) -> str:
    """A file's text as stored: UTF-8, line endings untouched."""
    with open(path, encoding="utf-8", newline="") as f:
        return f.read()


def check_sources(src: Path, names: dict[str, int]) -> list[str]:
    """What is missing from `src` or is not the version used (by its character count)."""
    problems = []
    for name, chars in sorted(names.items()):
        path = src / name
        if not path.is_file():
            problems.append(f"{name}: missing")
        elif len(read(path)) != chars:
            problems.append(f"{name}: {len(read(path))} characters, the version used has {chars}")
    return problems


def with_additions(text: str, pieces: tuple[str, ...]) -> str:
    """`text` with each piece appended, unless the piece's first marked line is already in it."""
    for piece in pieces:
        addition = read(ADDITIONS / piece)
        key = next(line.strip() for line in addition.splitlines() if MARK in line)
        if key in text:
            continue
        if text and not text.endswith("\n"):
            text += "\n"
        text += addition
    return text


def folder_files(src: Path, names: dict[str, int], appends: dict[str, tuple[str, ...]],
                 placeholders: tuple[str, ...]) -> dict[str, str]:
    """Name -> text of every file of one assembled folder."""
    files = {name: with_additions(read(src / name), appends.get(name, ())) for name in names}
    for name in placeholders:
        files[name] = read(PLACEHOLDERS / name)
    return files


def write_folder(dest: Path, files: dict[str, str], src: Path) -> None:
    """Replace `dest` by a folder of exactly `files` (built beside it, then moved)."""
    if dest.resolve() == src.resolve():
        raise SystemExit(f"{dest} is the source folder")
    if dest.exists() and any(dest.iterdir()) and not (dest / STAMP).is_file():
        raise SystemExit(f"{dest} exists and was not made by this script; move it away first")
    tmp = dest.with_name(dest.name + ".assembling")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name, text in files.items():
        with open(tmp / name, "w", encoding="utf-8", newline="") as f:
            f.write(text)
    (tmp / STAMP).write_text(f"assembled by tools/px4_tests/assemble.py from {src}\n")
    shutil.rmtree(dest, ignore_errors=True)
    tmp.rename(dest)


def assemble(src: Path, dest: Path, check: bool = True) -> list[str]:
    """Write DEST/px4_mavsdk_tests_new and DEST/px4_geofence_tests from `src`; the problems
    with `src` (nothing is written when there are any and `check` is true)."""
    problems = check_sources(src, MAIN_FILES | GEOFENCE_FILES)
    if check and problems:
        return problems
    missing = [p for p in problems if p.endswith(": missing")]
    if missing:
        return missing
    write_folder(dest / MAIN_FOLDER, folder_files(src, MAIN_FILES, MAIN_APPENDS, MAIN_PLACEHOLDERS), src)
    write_folder(dest / GEOFENCE_FOLDER,
                 folder_files(src, MAIN_FILES | GEOFENCE_FILES, GEOFENCE_APPENDS, GEOFENCE_PLACEHOLDERS), src)
    return []


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", type=Path, help="PX4's fetched files (test/mavsdk_tests, the versions of README.md)")
    ap.add_argument("dest", type=Path, help=f"where {MAIN_FOLDER}/ and {GEOFENCE_FOLDER}/ are written")
    ap.add_argument("--no-check", action="store_true", help="accept other versions (character counts)")
    args = ap.parse_args(argv)
    problems = assemble(args.src, args.dest, check=not args.no_check)
    for problem in problems:
        print(problem, file=sys.stderr)
    if problems:
        return 1
    for folder in (MAIN_FOLDER, GEOFENCE_FOLDER):
        count = sum(1 for p in (args.dest / folder).iterdir() if p.name != STAMP)
        print(f"{args.dest / folder}: {count} files")
    return 0


if __name__ == "__main__":
    sys.exit(main())
