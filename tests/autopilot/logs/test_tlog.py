"""The .tlog writer, read back by pymavlink's own log reader and by mavlogdump.py."""
import io
import os
import shutil
import struct
import subprocess
import sys

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from autopilot.logs.tlog import TlogWriter, tlog_record  # noqa: E402

EPOCH_US = 1_700_000_000_000_000   # 2023-11-14: a ground station's dated records


def _packer(sysid, compid):
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


def _traffic():
    """(time_us, link, frame) of a short exchange, vehicle (1/1) and GCS (255/190), both ways."""
    v, g = _packer(1, 1), _packer(255, 190)
    out = []
    for k in range(30):
        t = k * 10_000                                   # 10 ms of simulation time apart
        out.append((t, 0, mavlink2.MAVLink_local_position_ned_message(k * 10, 0.5 * k, -1.0, -2.0 - k, 0.1, 0.2,
                                                                       0.3).pack(v)))
        if k % 10 == 0:
            out.append((t, 0, mavlink2.MAVLink_heartbeat_message(2, 12, 129, 4 << 16 | 3 << 24, 4, 3).pack(v)))
            out.append((t + 1, 1, mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(g)))
    out.append((300_000, 1, mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(g)))
    out.append((300_500, 0, mavlink2.MAVLink_statustext_message(6, b"Armed by external command", 0, 0).pack(v)))
    return out


def _write(path, epoch_us=EPOCH_US):
    with open(path, "wb") as f, TlogWriter(f, epoch_us=epoch_us) as w:
        for t, link, frame in _traffic():
            w.write(frame, t, link)
    return w


def test_record_is_pymavlinks_format():
    frame = mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(_packer(1, 1))
    rec = tlog_record(frame, 1_234_567, link=2)
    assert rec[8:] == frame and struct.unpack(">Q", rec[:8])[0] == (1_234_567 & ~3) | 2
    with pytest.raises(ValueError, match="links 0..3"):
        tlog_record(frame, 0, link=4)


def test_pymavlink_reads_every_message_with_its_time_and_link(tmp_path):
    path = tmp_path / "flight.tlog"
    w = _write(path)
    traffic = _traffic()
    assert w.frames == len(traffic)
    log = mavutil.mavlink_connection(str(path))
    got = []
    while (m := log.recv_match()) is not None:
        got.append(m)
    assert [m.get_type() for m in got] == [mavlink2.mavlink_map[struct.unpack("<I", f[7:10] + b"\0")[0]].msgname
                                          for _, _, f in traffic]
    for m, (t, link, frame) in zip(got, traffic):
        assert m.get_msgbuf() == frame
        assert m._link == link
        assert m._timestamp == pytest.approx((((EPOCH_US + t) & ~3) | link) * 1e-6, abs=1e-7)
    pos = [m for m in got if m.get_type() == "LOCAL_POSITION_NED"]
    assert [m.z for m in pos][:3] == [-2.0, -3.0, -4.0] and pos[7].time_boot_ms == 70
    assert {(m.get_srcSystem(), m.get_type()) for m in got if m.get_type() == "HEARTBEAT"} == {(1, "HEARTBEAT"),
                                                                                            (255, "HEARTBEAT")}


def test_mavlogdump_reads_it(tmp_path):
    path = tmp_path / "flight.tlog"
    _write(path)
    exe = shutil.which("mavlogdump.py")
    assert exe, "mavlogdump.py comes with pymavlink"
    run = subprocess.run([sys.executable, exe, "--types", "HEARTBEAT,STATUSTEXT,COMMAND_LONG", "--show-source",
                          str(path)], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "MAVLINK20": "1"})
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert sum("HEARTBEAT" in ln for ln in lines) == 6
    assert sum("srcSystem=255" in ln and "HEARTBEAT" in ln for ln in lines) == 3
    text = [ln for ln in lines if "STATUSTEXT" in ln]
    assert len(text) == 1 and "Armed by external command" in text[0]
    assert any("COMMAND_LONG" in ln and "command : 400" in ln for ln in lines)
    assert lines[0].startswith("2023-11-14")        # the epoch shows as the date


def test_flushes_every_100_ms_of_log_time():
    f = io.BytesIO()
    w = TlogWriter(f)
    frame = mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(_packer(1, 1))
    sizes = []
    for k in range(100):                      # one frame every 5 ms
        w.write(frame, k * 5_000)
        sizes.append(len(f.getvalue()))
    grew = [k for k in range(100) if sizes[k] != (sizes[k - 1] if k else 0)]
    assert grew == list(range(0, 100, 20))    # first frame, then every 100 ms
    w.close()
    assert len(f.getvalue()) == 100 * (8 + len(frame))
