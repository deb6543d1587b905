"""Every command-line value checked before anything starts: a usage error exits 2 with one line
naming the option, the value and the allowed range (issue 13, break 6).

A few cases per command run the real command (`sitl up`, `sitl plant`, `autopilot`, the
one-process SITL); the full table of option kinds runs through the same parsers in-process.
"""
from __future__ import annotations

import subprocess
import sys

import pytest

from autopilot.shells import fc_process
from gcs_tools import launcher, standalone
from sitl import plant_process

BAD = [  # (option, value, what the one line must say)
    ("--truth-every", "0", "not in [1, 4096]"),
    ("--truth-every", "5000", "not in [1, 4096]"),
    ("--speed", "0", "not in (0, 1000]"),
    ("--speed", "-1", "not in (0, 1000]"),
    ("--speed", "nan", "not in (0, 1000]"),
    ("--speed", "inf", "not in (0, 1000]"),
    ("--speed", "fast", "is not a number"),
    ("--duration", "-1", "not in (0, 1e+07] s"),
    ("--duration", "0", "not in (0, 1e+07] s"),
    ("--hold-time", "-1", "not in (0, 10] s"),
    ("--hold-time", "nan", "not in (0, 10] s"),
    ("--omega-max", "-1", "not in (0, 100000] rad/s"),
    ("--position-noise-var", "-1", "not in [0, 1000] m^2"),
    ("--angle-noise-var", "nan", "not in [0, 1000] rad^2"),
    ("--retransmit", "0", "not in [0.01, 60] s"),
    ("--seed", "-3", "not in [0, 4294967295]"),
    ("--port", "99999", "not in [1, 65534]"),
    ("--port", "0", "not in [1, 65534]"),
    ("--vehicle", "a/b", "must be 1-64 characters"),
    ("--zenoh-config", "/nonexistent/z.json5", "is not a readable file"),
    ("--log", "/nonexistent/dir/x.npz", "is not a file path in a writable directory"),
    ("--cpu", "999", "is not one of the CPUs allowed here"),
]
FC_BAD = [
    ("--sample-timeout", "nan", "not in [0.01, 60] s"),
    ("--sample-timeout", "0", "not in [0.01, 60] s"),
    ("--poll-ms", "nan", "not in [1, 1000] ms"),
    ("--poll-ms", "0", "not in [1, 1000] ms"),
    ("--gcs", "nonsense", "is not HOST:PORT"),
    ("--api", "127.0.0.1:99999", "is not HOST:PORT"),
    ("--bind", "localhost-ish", "is not an IP address"),
    ("--tcp", "70000", "not in [1, 65535]"),
    ("--params", "/nonexistent/params.txt", "is not a readable file"),
    ("--param", "NAV_DLL_ACT", "is not NAME=VALUE"),
    ("--param", "X=nan", "is not NAME=VALUE"),
    ("--listen", "nonsense", "is not a Zenoh locator"),
]


def _one_line_error(capsys, parse, argv, option, expect):
    with pytest.raises(SystemExit) as e:
        parse(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert f"argument {option}" in lines[0] and expect in lines[0], lines[0]


@pytest.mark.parametrize("option,value,expect", BAD)
def test_plant_options_are_checked(capsys, option, value, expect):
    _one_line_error(capsys, plant_process.build_parser().parse_args, [option, value], option, expect)


@pytest.mark.parametrize("option,value,expect", BAD + FC_BAD)
def test_sitl_up_options_are_checked(capsys, option, value, expect):
    if option == "--listen":
        pytest.skip("--listen is an option of the processes, not of sitl up")
    _one_line_error(capsys, lambda a: launcher.build_parser().parse_args(["up", *a]), [option, value], option, expect)


@pytest.mark.parametrize("option,value,expect", FC_BAD + [b for b in BAD if b[0] in (
    "--port", "--vehicle", "--zenoh-config", "--cpu")])
def test_autopilot_options_are_checked(capsys, option, value, expect):
    _one_line_error(capsys, fc_process.build_parser().parse_args, [option, value], option, expect)


@pytest.mark.parametrize("option,value,expect", [
    ("--speed", "-1", "not in [0, 1000]"), ("--speed", "nan", "not in [0, 1000]"),
    ("--speed", "inf", "not in [0, 1000]"), ("--omega-max", "-1", "not in (0, 100000]"),
    ("--duration", "-1", "not in (0, 1e+07]"), ("--gcs", "nonsense", "is not HOST:PORT"),
    ("--params", "/nonexistent/p", "is not a readable file"), ("--tcp", "99999", "not in [1, 65535]")])
def test_standalone_options_are_checked(capsys, option, value, expect):
    _one_line_error(capsys, standalone._parse_args, [option, value], option, expect)


def test_good_values_pass():
    a = launcher.build_parser().parse_args(["up", "--speed", "5", "--truth-every", "1", "--port", "7450",
                                            "--gcs", "", "--api", "127.0.0.1:14540", "--poll-ms", "1",
                                            "--sample-timeout", "0.5", "--hold-time", "0.1"])
    assert a.speed == 5.0 and a.truth_every == 1 and a.gcs == "" and a.poll_ms == 1.0


def _run(*argv, timeout=60):
    return subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("argv,needle", [
    (["-m", "gcs_tools.launcher", "up", "--truth-every", "0"], "argument --truth-every: 0 is not in [1, 4096]"),
    (["-m", "gcs_tools.launcher", "up", "--speed", "0"], "argument --speed: 0 is not in (0, 1000]"),
    (["-m", "gcs_tools.launcher", "up", "--port", "99999"], "argument --port: 99999 is not in [1, 65534]"),
    (["-m", "gcs_tools.launcher", "up", "--params", "/nonexistent/p"], "argument --params"),
    (["-m", "sitl.plant_process", "--speed", "inf"], "argument --speed: inf is not in (0, 1000]"),
    (["-m", "autopilot.shells.fc_process", "--poll-ms", "nan"], "argument --poll-ms: nan is not in [1, 1000] ms"),
    (["-m", "gcs_tools.standalone", "--gcs", "nonsense"], "argument --gcs: 'nonsense' is not HOST:PORT"),
])
def test_real_commands_exit_2_with_one_line(argv, needle):
    r = _run(*argv)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert r.stdout == ""  # nothing started


def test_sitl_up_refuses_a_bad_parameter_before_starting_anything(tmp_path):
    f = tmp_path / "p.txt"
    f.write_text("COM_DL_LOSS_T 1\n")
    r = _run("-m", "gcs_tools.launcher", "up", "--param", "COM_DL_LOSS_T=1")
    assert r.returncode == 2 and "COM_DL_LOSS_T: 1 outside [5, 300] s" in r.stderr and "[plant]" not in r.stdout
