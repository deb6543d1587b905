"""Fast start-up (issue 23 item 4): the CLIs' parsers import nothing heavy; the frame maps
compile when a flight host asks, not at import, and are frozen afterwards."""
import json
import subprocess
import sys

from autopilot import frames
from autopilot.control.outer_loop import PAPER_GAINS
from gcs_tools import cli

HEAVY = ("numba", "scipy", "numpy", "pymavlink", "zenoh", "pydantic", "gcs_tools.demo", "gcs_tools.launcher",
         "autopilot.shells.fc_process")


def test_presets_are_the_paper_gain_sets():
    assert cli.PRESETS == tuple(sorted(PAPER_GAINS))


def test_gcs_help_imports_nothing_heavy():
    code = ("import sys, json; from gcs_tools.cli import build_parser; build_parser().format_help(); "
            f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert json.loads(out) == []


def test_frames_import_compiles_nothing():
    code = ("import json; from autopilot import frames; "
            "print(json.dumps([len(d.signatures) for d, _ in frames._SIGNATURES]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    counts = json.loads(out)
    assert len(counts) >= 10 and set(counts) == {0}   # every scalar map declared, none compiled


def test_compiled_signatures_are_frozen_and_take_ints_as_floats():
    frames.compile_signatures()
    assert frames.wrap_pi(4) == frames.wrap_pi(4.0)
    assert frames.enu_to_ned(1, 2, 3) == (2.0, 1.0, -3.0)
    assert all(not d._can_compile and len(d.nopython_signatures) >= 1 for d, _ in frames._SIGNATURES)
    assert all(any(all(str(a) == "float64" for a in s.args) for s in d.nopython_signatures)
               for d, _ in frames._SIGNATURES)


def test_sitl_up_parses_its_options_without_numba_scipy_or_either_process():
    """`sitl up`'s launcher stands between the user and both processes: it parses and checks
    the command line (parameters included) without the heavy imports the processes need."""
    heavy = ("numba", "scipy", "autopilot.shells.fc_process", "sitl.plant_process", "autopilot.vehicle.vehicle",
             "autopilot.control.outer_loop")
    code = ("import sys, json; from gcs_tools.launcher import build_parser, world_config; "
            "world_config(build_parser().parse_args(['up', '--param', 'MPC_XY_VEL_MAX=5', '--wind-speed', '3'])); "
            f"print(json.dumps([m for m in {list(heavy)!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == []


def test_sitl_up_spawns_and_supervises_the_vehicle_without_numpy_pymavlink_or_the_shells():
    """`sitl up`'s launcher runs beside both processes on a 2-core host: what it imports before
    the spawn delays both, what it imports after competes with them for the CPU (issue 23 item 4:
    the vehicle shell's import for one constant, 0.5-0.6 s of numba and scipy, beside the
    autopilot's own start). Its whole start-up path, the supervision of a vehicle included,
    imports neither numpy nor pymavlink nor the shells (pymavlink only when it tells the ground
    stations of a dead autopilot)."""
    heavy = ("numba", "scipy", "numpy", "pymavlink", "autopilot.shells.vehicle_shell", "autopilot.shells.fc_shell",
             "autopilot.shells.mavlink_endpoint")
    code = ("import sys, json; from gcs_tools import launcher as L; "
            "args = L.build_parser().parse_args(['up', '--param', 'MAV_SYS_ID=3', '--no-log']); "
            "plant, fc, cpu = L.child_commands(args); "
            "linger, on_lost, on_frozen = L._vehicle_supervision(args, print); "
            f"print(json.dumps([linger, [m for m in {list(heavy)!r} if m in sys.modules]]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    linger, imported = json.loads(out.strip().splitlines()[-1])
    assert imported == []
    from autopilot.shells.vehicle_shell import PLANT_LOST_LINGER
    assert linger == PLANT_LOST_LINGER == 3.0


def test_sitl_up_starts_its_processes_with_one_blas_thread_unless_told_otherwise():
    """As the test suite's vehicles (tests/conftest.py): the 1 kHz processes do small matrices
    only, and OpenBLAS's pools (numpy's and scipy's, one thread a core each) were idle threads
    in both; a user's explicit setting is kept."""
    from gcs_tools import launcher

    env = launcher.child_env({"PATH": "/bin"})
    assert env["OPENBLAS_NUM_THREADS"] == env["OMP_NUM_THREADS"] == "1" and env["PYTHONUNBUFFERED"] == "1"
    assert env["PATH"] == "/bin"
    assert launcher.child_env({"OPENBLAS_NUM_THREADS": "2"})["OPENBLAS_NUM_THREADS"] == "2"
