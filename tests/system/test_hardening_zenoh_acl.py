"""Zenoh access control per key (issue 13): on the `sitl up --secure` bus each process drops what a
logged-in user puts on a key that is not that user's (`quadwire/zenoh/secure.json5`,
`access_control`): only "plant" may put on the plant's keys, only "autopilot" on the
autopilot's; observers only on sitl/fault.

Third Zenoh sessions in the test process log in with the real credentials of the wrong user and
publish messages that would otherwise act: COMMANDs of the current step signed with the run key
(the tag check cannot refuse them; it is the login that is wrong), SAMPLEs of the next step.
The lockstep flight is the in-process one to the bit and neither process even sees them (no
"dropped" report), while the observer's fault on sitl/fault, its own key, reaches the plant.
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np
from test_split import START_TIMEOUT, assert_bit_identical, reference, spawn  # noqa: F401  (fixture)

from quadwire import transport, wire
from quadwire.transport import free_port_pair
from quadwire.wire import FaultCommand

PY = sys.executable


def test_a_logged_in_wrong_user_cannot_put_on_the_other_process_keys(spawn, tmp_path):
    port = free_port_pair()
    vehicle = f"a{port}"
    log = str(tmp_path / "f.npz")
    up = spawn([PY, "-m", "gcs_tools.launcher", "up", "--secure", "--scenario", "surveillance", "--controller", "lmi",
                "--speed", "1", "--duration", "3", "--await-truth", "--port", str(port), "--vehicle", vehicle,
                "--log", log])
    key = up.bus_key()
    _, m = up.wait_line(r"\[sitl\] secure: .* observers use (\S+observer\.json5)", 60)
    directory = os.path.dirname(m.group(1))
    tls = transport.Endpoints(connect=(f"tls/127.0.0.1:{port}", f"tls/127.0.0.1:{port + 1}"))
    keys = wire.Keys(vehicle)
    sessions = {u: transport.open_session(transport.make_config(tls, os.path.join(directory, f"{u}.json5")))
                for u in ("plant", "autopilot", "observer")}
    try:
        obs = sessions["observer"]
        run_k = [0, 0]

        def on_sample(s):
            b = s.payload.to_bytes()
            if len(b) == wire.SAMPLE_SIZE:
                run_k[:] = wire.HEADER_RUN_K.unpack_from(b, wire.OFF_RUN)

        subs = [obs.declare_subscriber(keys.sample, on_sample), obs.declare_subscriber(keys.truth, lambda _s: None)]
        # Each user on the keys that are not its own (the plant's login on the autopilot's keys, ...).
        wrong = [(sessions["plant"], keys.command), (sessions["plant"], keys.fc_status),
                 (sessions["autopilot"], keys.sample), (sessions["autopilot"], keys.plant_status),
                 (sessions["observer"], keys.command), (sessions["observer"], keys.sample)]
        pubs = [(s.declare_publisher(k), k) for s, k in wrong]
        fault_pub = obs.declare_publisher(keys.fault)
        end = time.monotonic() + START_TIMEOUT
        while not run_k[0] and time.monotonic() < end:
            time.sleep(0.01)
        assert run_k[0], up.output
        time.sleep(0.5)
        fault_pub.put(key.sign(wire.encode_fault(FaultCommand(t_on=100.0, d_thrust=-1.0), 0,
                                                 transport.fault_nonce())))
        shifted = np.zeros(wire.N_SENSOR)
        n = 0
        while up.proc.poll() is None and n < 4000:
            run, k = run_k
            for pub, k_expr in pubs:
                if k_expr == keys.command:
                    pub.put(key.sign(wire.encode_command(run, k, np.zeros(wire.N_COMMAND))))
                elif k_expr == keys.sample:
                    shifted[0] = (k + 1) * 1e-3
                    pub.put(key.sign(wire.encode_sample(run, k + 1, shifted)))
                else:
                    pub.put(key.sign(wire.encode_status(wire.Status(
                        wire.Source.PLANT if k_expr == keys.plant_status else wire.Source.FC, wire.State.DONE, run,
                        k, text="forged"))))
            n += 1
            time.sleep(0.0005)
        assert up.wait(60) == 0, up.output
        assert_bit_identical(reference("surveillance", "lmi", 3000), np.load(log))
        out = up.output
        assert "[plant] fault: dF_t = -1 N" in out and "from t = 100.000 s" in out  # the observer's own key
        assert "dropped a bad message" not in out and "ignored a plant" not in out, out
        for s in subs:
            s.undeclare()
    finally:
        for s in sessions.values():
            s.close()
