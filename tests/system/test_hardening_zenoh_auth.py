"""Zenoh authentication and TLS (issue 13, break 1): `sitl up --secure` runs both processes
with user/password logins and TLS from our config (quadwire/zenoh/secure.json5); the vehicle
flies, an observer with the printed config hears the samples, and an outsider (no login, a
wrong password, or plain TCP) hears nothing and cannot inject anything."""
from __future__ import annotations

import json
import re
import sys
import time

import pytest
import zenoh
from sitl_process import GroundStation, M, free_port
from test_split import spawn  # noqa: F401  (the fixture: launched processes, always killed)

from quadwire import transport, wire
from quadwire.transport import free_port_pair

PY = sys.executable


def _listen(conf, key: str, seconds: float) -> int:
    got = []
    with zenoh.open(conf) as s:
        s.declare_subscriber(key, lambda _m: got.append(1))
        time.sleep(seconds)
    return len(got)


@pytest.mark.slow
def test_sitl_up_secure_logins_and_tls(spawn):
    gcs_port, api_port, port = free_port(), free_port(), free_port_pair()
    gcs = GroundStation(gcs_port)
    up = spawn([PY, "-m", "gcs_tools.launcher", "up", "--secure", "--speed", "2", "--controller", "ekf-lqr",
                "--port", str(port), "--vehicle", f"v{port}", "--gcs", f"127.0.0.1:{gcs_port}",
                "--api", f"127.0.0.1:{api_port}"])
    try:
        _, m = up.wait_line(r"\[sitl\] secure: .* observers use (\S+observer\.json5)", 60)
        observer_conf = m.group(1)
        hb = gcs.connect()  # the vehicle runs over the authenticated TLS bus
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4
        keys = wire.Keys(f"v{port}")
        tls = (f"tls/127.0.0.1:{port}", f"tls/127.0.0.1:{port + 1}")
        inside = transport.make_config(transport.Endpoints(connect=tls), observer_conf)
        assert _listen(inside, keys.sample, 2.0) > 100

        # Outsiders: no login, a wrong password (TLS with the right CA), plain TCP.
        no_login = transport.make_config(transport.Endpoints(connect=tls), observer_conf)
        no_login.insert_json5("transport/auth/usrpwd", json.dumps({}))
        wrong = transport.make_config(transport.Endpoints(connect=tls), observer_conf)
        wrong.insert_json5("transport/auth/usrpwd/password", '"guess"')
        tcp = transport.make_config(transport.observer_endpoints(port))
        for conf in (no_login, wrong, tcp):
            assert _listen(conf, keys.sample, 1.5) == 0
        # An outsider's forged fault never reaches the plant.
        with zenoh.open(wrong) as s:
            pub = s.declare_publisher(keys.fault)
            time.sleep(0.5)
            for _ in range(20):
                pub.put(wire.encode_fault(wire.FaultCommand(immediate=True, efficiency=(0, 0, 0, 0))))
                time.sleep(0.01)
        time.sleep(0.5)
        assert "[plant] fault:" not in up.output
        assert up.proc.poll() is None
        assert re.search(r"\[plant\] .*listening on tls/127\.0\.0\.1:", up.output)
        directory = observer_conf.rsplit("/", 1)[0]
    finally:
        gcs.close()
    up.proc.send_signal(2)
    assert up.wait(30) == 130
    import os
    assert not os.path.exists(directory)  # credentials deleted at exit
