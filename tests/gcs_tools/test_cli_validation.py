"""Every command-line value checked before anything starts: a usage error exits 2 with one line
naming the option, the value and the allowed range (issue 13, break 6).

A few cases per command run the real command (`sitl up`, `sitl plant`, `autopilot`, the
one-process SITL); the full table of option kinds runs through the same parsers in-process.
"""
from __future__ import annotations

import json
import socket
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
    ("--listen", "tcp/999.0.0.1:1", "is not a Zenoh locator"),
    ("--listen", "shm/plant", "PROTO one of tcp, udp, tls, quic, ws, unixsock-stream"),
    ("--listen", "unixsock-stream//tmp/" + "p" * 103, "a file path of at most 107 bytes (this one has 108)"),
    ("--listen", "unixsock-stream//tmp/qp/", "is not a unix socket locator"),
    ("--bind", "8.8.8.8", "is not an address of this machine"),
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


@pytest.mark.parametrize("option,value,expect", [b for b in BAD + FC_BAD if b[0] != "--listen"])
def test_sitl_up_options_are_checked(capsys, option, value, expect):
    """Every option `sitl up` shares with the processes (--listen is theirs alone)."""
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
    (["-m", "sitl.plant_process", "--listen", "tcp/999.0.0.1:1"], "argument --listen: 'tcp/999.0.0.1:1' is not"),
    (["-m", "autopilot.shells.fc_process", "--connect", "unixsock-stream/" + "s" * 108],
     "argument --connect: 'unixsock-stream/sss"),
    (["-m", "gcs_tools.launcher", "up", "--bind", "8.8.8.8"], "argument --bind: '8.8.8.8' is not an address"),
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


# --------------------------------------------------------------------------- issue 24, Low: one line, not a traceback

def _one_line(r, rc: int = 2, needle: str = ""):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == rc and len(lines) == 1 and needle in lines[0], (r.returncode, r.stdout[-800:], r.stderr)
    assert "Traceback" not in r.stdout + r.stderr


@pytest.mark.parametrize("text,needle", [("", "Empty config file"), ("{mode: [", "is not a Zenoh configuration"),
                                         ('{"mode": "pear"}', "unknown variant")])
def test_a_bad_or_empty_zenoh_config_is_a_usage_error(capsys, tmp_path, text, needle):
    f = tmp_path / "z.json5"
    f.write_text(text)
    for parse in (plant_process.build_parser().parse_args, fc_process.build_parser().parse_args,
                  lambda a: launcher.build_parser().parse_args(["up", *a])):
        _one_line_error(capsys, parse, ["--zenoh-config", str(f)], "--zenoh-config", needle)


def test_sitl_up_on_a_port_in_use_is_one_line():
    """The loopback port of --port held by another listener (another `sitl up`): exit 2 before
    anything starts, naming the port."""
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1] - 1
        if port < 1:
            pytest.skip("no port below the one given")
        r = _run("-m", "gcs_tools.launcher", "up", "--port", str(port), "--gcs", "", "--api", "", "--no-log")
    _one_line(r, 2, f"--port {port}: 127.0.0.1:{port + 1} is in use")
    assert "[plant]" not in r.stdout


@pytest.mark.slow
def test_a_session_that_cannot_open_is_one_line():
    """`sitl plant --listen` on an address Zenoh cannot bind (not this machine's): one line, exit 2."""
    r = _run("-m", "sitl.plant_process", "--listen", "tcp/8.8.8.8:7450", "--lockstep", "--duration", "1")
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stdout + r.stderr
    err = [ln for ln in (r.stdout + r.stderr).splitlines() if "error" in ln]
    assert len(err) == 1 and "cannot open the Zenoh session" in err[0] and ".rs:" not in err[0], err


# slow (all but the first): the same --params / --param path with another refusal (two `sitl up`
# starts a case, ~15 s under load); the registry's own refusals are tests/autopilot/test_parameters.
@pytest.mark.parametrize("entry", ["MPC_XY_VEL_MAX 1e99"] + [pytest.param(e, marks=pytest.mark.slow) for e in (
    "MPC_XY_VEL_MAX -1e99", "NO_SUCH_PARAM 1", "COM_DL_LOSS_T 1")])
def test_bad_params_file_entries_exit_2_like_param(tmp_path, entry):
    """A refused entry of --params stops `sitl up` (exit 2, one line) as the same --param does."""
    f = tmp_path / "p.params"
    f.write_text(f"# a MAVProxy file\n{entry}\n")
    name, value = entry.split()
    by_file = _run("-m", "gcs_tools.launcher", "up", "--params", str(f))
    by_param = _run("-m", "gcs_tools.launcher", "up", "--param", f"{name}={value}")
    _one_line(by_file, 2, name)
    _one_line(by_param, 2, name)


def test_standalone_refuses_a_float32_overflow():
    _one_line(_run("-m", "gcs_tools.standalone", "--param", "MPC_XY_VEL_MAX=1e99"), 2, "MPC_XY_VEL_MAX")


def _gcs(*argv):
    return _run("-m", "gcs_tools.cli", *argv, "--timeout", "0.5") if argv[0] in ("mission", "param", "telemetry") \
        else _run("-m", "gcs_tools.cli", *argv)


def test_gcs_files_that_are_directories_are_one_line(tmp_path):
    _one_line(_gcs("param", "load", str(tmp_path)), 2, "is a directory")
    _one_line(_gcs("mission", "upload", str(tmp_path)), 2, "is a directory")


def test_gcs_telemetry_negative_seconds_exits_2():
    _one_line(_gcs("telemetry", "--seconds", "-1"), 2, "argument --seconds: -1 is not in (0, 1e+06] s")


@pytest.mark.slow
def test_gcs_plot_of_a_truncated_ulg_is_one_line(tmp_path):
    """A .ulg cut inside its header, and one of a magic and garbage: one line each, exit 1."""
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(b"ULog\x01\x12\x35\x01\x00")
    _one_line(_gcs("plot", str(cut), "--out", str(tmp_path / "p")), 1, "cut inside its header")
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8) + b"\x05\x00F\xff\xfe\xfd\x00\x00")
    _one_line(_gcs("plot", str(junk), "--out", str(tmp_path / "p")), 1, "")


def _plan(items) -> str:
    return json.dumps({"fileType": "Plan", "version": 1, "mission": {"items": items}})


def test_mission_files_past_the_limits_are_one_line(tmp_path):
    """A 100,000-deep .plan, a 70,000-item .plan, a 501-item one (the vehicle holds 500): exit 2, one
    line, before any connection."""
    from gcs_tools.plan_files import parse_plan
    deep = tmp_path / "deep.plan"
    deep.write_text('{"fileType": "Plan", "mission": {"items": ' + "[" * 100_000 + "]" * 100_000 + "}}")
    _one_line(_gcs("mission", "upload", str(deep)), 2, "nested deeper than 64 levels")
    item = {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, 0, 47.4, 8.5, 10]}
    big = tmp_path / "big.plan"
    big.write_text(_plan([item] * 70_000))
    _one_line(_gcs("mission", "upload", str(big)), 2, "plan file")
    with pytest.raises(ValueError, match="501 mission items, the vehicle holds at most 500"):
        parse_plan(_plan([item] * 501))
    assert len(parse_plan(_plan([item] * 500))[0]) == 500
    with pytest.raises(ValueError, match="plan item 2: a command, frame or param is not a number"):
        parse_plan(_plan([item, dict(item, params=[0, 0, 0, 0, "x", 8.5, 10])]))
    with pytest.raises(ValueError, match="plan item 1: not an object"):
        parse_plan(_plan([3]))


BOMB = """name: bomb
a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]
b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]
c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]
d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]
e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]
f: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]
g: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]
h: &h [*g,*g,*g,*g,*g,*g,*g,*g,*g]
i: &i [*h,*h,*h,*h,*h,*h,*h,*h,*h]
"""


def test_yaml_bomb_and_deep_yaml_are_refused_fast(tmp_path):
    """The billion-laughs YAML (353 bytes, 9^9 nodes expanded) and a 100,000-deep one: refused in
    well under a second in-process (the event stream only), and by `gcs scenario run`: exit 2."""
    import time

    from gcs_tools.scenario_tests.schema import ScenarioFileError, load_file
    bomb, deep = tmp_path / "bomb.yaml", tmp_path / "deep.yaml"
    bomb.write_text(BOMB)
    deep.write_text("name: deep\nduration: " + "[" * 100_000 + "]" * 100_000 + "\n")
    for f, needle in ((bomb, "expands to more than 200000 nodes"), (deep, "nested deeper than 64 levels")):
        t0 = time.perf_counter()
        with pytest.raises(ScenarioFileError, match=needle):
            load_file(f)
        assert time.perf_counter() - t0 < 1.0
    r = _run("-m", "gcs_tools.cli", "scenario", "run", str(bomb))
    assert r.returncode == 2 and "expands to more than" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_yaml_anchors_within_limits_still_load(tmp_path):
    """An anchor used a few times is fine (the limit counts expanded nodes, it does not ban aliases)."""
    from gcs_tools.input_files import check_yaml
    check_yaml("a: &x {k: 1, j: [1, 2]}\nb: *x\nc: *x\n")
    with pytest.raises(ValueError, match="expands to more than 10 nodes"):
        check_yaml("a: &x [1, 2, 3, 4]\nb: [*x, *x]\n", max_nodes=10)
