"""`gcs plot LOG`: the log reader against pyulog, the series against what was logged, the PNGs
and the self-contained HTML page, from a ULog and from a .tlog written by our own writers."""
import base64
import math
import os
import re

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402
from pyulog import ULog  # noqa: E402

from autopilot import frames  # noqa: E402
from autopilot.logs.tlog import TlogWriter  # noqa: E402
from autopilot.logs.ulog import FlightRecorder  # noqa: E402
from gcs_tools import cli  # noqa: E402
from gcs_tools.logplot import RATE_BOUND, euler_rates, from_tlog, from_ulog, read_ulog  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


def _write_ulog(path, n=2000, full=True):
    """A 2 s circle at 1 kHz, with a fault switched on at 1 s and estimates every 10 ms; every
    step in double (QP_LOG_FULL 1) or the default profile (50 Hz, float32)."""
    t = np.arange(n) * 1e-3
    state = np.zeros((n, 12))
    state[:, 0], state[:, 1], state[:, 2] = np.cos(t), np.sin(t), 1 + t
    state[:, 6], state[:, 7], state[:, 8] = 0.1 * np.sin(5 * t), 0.05 * np.cos(3 * t), 0.01 * t
    state[:, 9], state[:, 10], state[:, 11] = 0.5 * np.cos(5 * t), -0.15 * np.sin(3 * t), 0.01
    sample = np.column_stack([t, state[:, 6:9], state[:, 0:6]])
    setpoints = np.column_stack([state[:, 6:9] * 0.9, state[:, 0:3] + 0.1, state[:, 3:6]])
    command = np.column_stack([9.81 + t, 0.01 * t, -0.02 * t, 0.003 * np.ones(n)])
    wrench = command * 0.98
    with open(path, "wb") as f, FlightRecorder(f, [("MPC_XY_CRUISE", 5.0, "REAL32")],
                                                  intervals_ms={} if full else None, full_precision=full) as rec:
        rec.status(0.0, True, "OFFBOARD")
        rec.fault(0.0, (0, 0, 0, 0))
        for k in range(n):
            rec.step(t[k], sample[k], state[k], command[k], wrench[k], setpoints[k])
            if k == 1000:
                rec.fault(t[k], (-6.0, 0.0, -10.0, -13.0))
                rec.statustext(t[k], 4, "Fault at t=1.000 s")
            if k % 10 == 0:
                rec.estimate(t[k], np.r_[state[k, 6:12], 0.0, -9.0 * (k > 1000), -12.0 * (k > 1000)])
    return t, state, setpoints, command, wrench


def test_reader_agrees_with_pyulog_also_on_a_cut_file(tmp_path):
    path = tmp_path / "flight.ulg"
    _write_ulog(path, n=600)
    data = path.read_bytes()
    cuts = (len(data), len(data) - 7, len(data) // 2 + 5)   # whole, and cut mid-message twice
    for cut in cuts:
        part = tmp_path / f"cut{cut}.ulg"
        part.write_bytes(data[:cut])
        ours, theirs = read_ulog(part), ULog(str(part))
        assert ours.parameters == theirs.initial_parameters
        assert ours.info["sys_name"] == theirs.msg_info_dict["sys_name"] == "quadpilot"
        assert [m[2] for m in ours.messages] == [m.message for m in theirs.logged_messages]
        # pyulog lists only topics with rows
        assert sorted(k for k, v in ours.topics.items() if len(v)) == sorted(d.name for d in theirs.data_list)
        for d in theirs.data_list:
            for name, col in d.data.items():
                mine = ours.column(d.name, name)
                assert len(mine) == len(col) and np.array_equal(mine, col.astype(float), equal_nan=True), (d.name, name)
    assert 0 < len(read_ulog(tmp_path / f"cut{cuts[2]}.ulg").topics["quadpilot_wrench"]) < 600
    with pytest.raises(ValueError, match="not a ULog"):
        (tmp_path / "x.ulg").write_bytes(b"hello world, not a log")
        read_ulog(tmp_path / "x.ulg")


def test_euler_rates_invert_the_body_rates():
    rng = np.random.default_rng(3)
    for _ in range(20):
        phi, theta = rng.uniform(-1.2, 1.2, 2)
        rates = rng.normal(size=3)
        body = frames.body_rates_frd(phi, theta, *rates)
        np.testing.assert_allclose(euler_rates(phi, theta, *body)[0], rates, atol=1e-12)


def test_series_of_a_ulog_are_what_was_logged(tmp_path):
    path = tmp_path / "flight.ulg"
    t, state, setpoints, command, wrench = _write_ulog(path)
    data = from_ulog(read_ulog(path))
    assert data.truth and np.array_equal(data.t, np.round(t * 1e6) * 1e-6)
    assert np.array_equal(data.position, state[:, 0:3]) and np.array_equal(data.rates, state[:, 9:12])
    assert np.array_equal(data.reference, setpoints[:, 3:6]) and np.array_equal(data.applied, wrench)
    assert data.fault[:, 3].tolist() == [0.0, -13.0] and data.t_fault.tolist() == [0.0, 1.0]
    assert len(data.d_hat) == 200 and data.d_hat[-1].tolist() == [0.0, -9.0, -12.0]
    assert data.texts == [(1.0, 4, "Fault at t=1.000 s")]
    _write_ulog(path, full=False)                    # the default profile: every 20th step, float32
    data = from_ulog(read_ulog(path))
    assert np.array_equal(data.t, np.round(t[::20] * 1e6) * 1e-6)
    assert np.array_equal(data.position, state[::20, 0:3].astype(np.float32))
    assert np.array_equal(data.applied, wrench[::20].astype(np.float32))


def test_gcs_plot_writes_the_figures_and_one_self_contained_page(tmp_path, capsys):
    path = tmp_path / "flight.ulg"
    _write_ulog(path)
    out = tmp_path / "plots"
    assert cli.main(["plot", str(path), "--out", str(out), "--html"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["flight.html", "flight_attitude.png", "flight_faults.png", "flight_inputs.png",
                     "flight_path3d.png", "flight_positions.png"]
    printed = capsys.readouterr().out
    assert printed.count("plot: ") == 6
    page = (out / "flight.html").read_text()
    images = re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", page)
    assert len(images) == 5 and "src='http" not in page and "Fault at t=1.000 s" in page
    embedded = {base64.b64decode(b) for b in images}
    assert embedded == {(out / n).read_bytes() for n in names if n.endswith(".png")}
    assert all(b.startswith(PNG) and len(b) > 10_000 for b in embedded)
    assert RATE_BOUND == 12 * math.pi
    assert cli.main(["plot", str(tmp_path / "missing.ulg"), "--out", str(out)]) == 1
    assert cli.main(["plot", str(tmp_path / "flight.csv"), "--out", str(out)]) == 1


def test_gcs_plot_of_a_tlog(tmp_path):
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    path = tmp_path / "link.tlog"
    with open(path, "wb") as f, TlogWriter(f) as w:
        for k in range(200):
            tb = 20 * k
            roll, pitch, yaw = 0.1, -0.05, 0.5
            w.write(mavlink2.MAVLink_local_position_ned_message(tb, 0.01 * k, 0.02 * k, -3.0, 0, 0, 0).pack(mav),
                    tb * 1000)
            w.write(mavlink2.MAVLink_attitude_message(tb, roll, pitch, yaw, 0.2, 0.0, 0.0).pack(mav), tb * 1000)
        w.write(mavlink2.MAVLink_statustext_message(6, b"Landed", 0, 0).pack(mav), 4_000_000)
    data = from_tlog(path)
    assert data.source == "tlog" and not data.truth and len(data.t) == 200
    np.testing.assert_allclose(data.position[10], [0.2, 0.1, 3.0], rtol=1e-6)      # (E, N, U) of NED
    np.testing.assert_allclose(data.angles[0], [0.1, 0.05, math.pi / 2 - 0.5], rtol=1e-6)
    np.testing.assert_allclose(data.rates[0], euler_rates(0.1, 0.05, 0.2, 0.0, 0.0)[0], rtol=1e-6)
    assert data.texts[-1][1:] == (6, "Landed")
    out = tmp_path / "p"
    assert cli.main(["plot", str(path), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["link_attitude.png", "link_path3d.png", "link_positions.png"]
