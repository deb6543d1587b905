"""`sitl up` on one host links plant and autopilot over the plant's unix socket (issue 23).

The default endpoints (`quadwire.transport.plant_endpoints`, `fc_endpoints`): the plant
listens on ``unixsock-stream/<private dir>/plant-<port>.sock`` and on TCP `port` (observers),
the autopilot connects to the socket. Real processes, real sockets: which link carries the
round trip is read from the kernel's tables (/proc/net/unix, /proc/net/tcp), not from our logs.
"""
from __future__ import annotations

import os
import signal
import stat

import numpy as np
from test_split import PY, START_TIMEOUT, assert_bit_identical, reference, sitl_up, spawn  # noqa: F401  (fixture)

from quadwire import transport
from quadwire.transport import free_port_pair

UNIX_CONNECTED = "03"
"""/proc/net/unix state of a connected stream socket (SS_CONNECTED)."""
TCP_ESTABLISHED = "01"


def _site(tmp_path, name: str) -> dict:
    port = free_port_pair()
    return dict(port=port, vehicle=f"u{port}", log=str(tmp_path / f"{name}.npz"), tmp=tmp_path)


def unix_connections(path: str) -> int:
    """Accepted connections on the listening unix socket `path` (the server side of each
    connection carries the listener's path in /proc/net/unix)."""
    n = 0
    with open("/proc/net/unix") as f:
        next(f)
        for line in f:
            fields = line.split()
            if len(fields) >= 8 and fields[7] == path and fields[5] == UNIX_CONNECTED:
                n += 1
    return n


def tcp_connections_to(port: int) -> int:
    """Established TCP connections to 127.0.0.1:`port` (the listener's side)."""
    local = f"0100007F:{port:04X}"
    n = 0
    with open("/proc/net/tcp") as f:
        next(f)
        for line in f:
            fields = line.split()
            if fields[1] == local and fields[3] == TCP_ESTABLISHED:
                n += 1
    return n


def test_two_sitl_up_on_one_host_each_fly_over_their_own_socket_bit_identical(spawn, tmp_path):  # noqa: F811
    """Two `sitl up` at once on one host: each plant has its own socket (named after its port,
    in one 0700 directory), each autopilot's link is that socket (a connection accepted on it,
    none on the plant's TCP port: no observer runs), both flights are the in-process one bit
    for bit, and both sockets are gone when they end."""
    sites = [_site(tmp_path, "a"), _site(tmp_path, "b")]
    ups = [spawn(sitl_up(s, "--speed", "1", "--duration", "3")) for s in sites]
    paths = [transport.plant_socket(s["port"]) for s in sites]
    assert paths[0] != paths[1] and os.path.dirname(paths[0]) == os.path.dirname(paths[1])
    for up, s, path in zip(ups, sites, paths):
        up.wait_line(r"\[plant\] autopilot ready", START_TIMEOUT)
        assert f"(link unixsock-stream/{path})" in up.output
        assert unix_connections(path) >= 1, up.output
        assert tcp_connections_to(s["port"]) == 0
        st = os.lstat(os.path.dirname(path))
        assert stat.S_ISDIR(st.st_mode) and st.st_mode & 0o777 == 0o700 and st.st_uid == os.getuid()
    for up, s, path in zip(ups, sites, paths):
        assert up.wait(120) == 0, up.output
        assert_bit_identical(reference("surveillance", "lmi", 3000), np.load(s["log"]))
        assert not os.path.exists(path) and not os.path.exists(path + ".lock")


def test_a_killed_plants_socket_blocks_neither_the_next_start_nor_outlives_the_launcher(spawn, tmp_path):  # noqa: F811
    """A SIGKILLed plant leaves its socket and lock file behind: the next `sitl up` on that
    port flies anyway (Zenoh takes over a socket whose lock is free), bit-identical; a
    launcher whose plant was killed removes them when it exits."""
    site = _site(tmp_path, "flight")
    path = transport.plant_socket(site["port"])
    plant = spawn([PY, "-m", "sitl.plant_process", "--lockstep", "--port", str(site["port"]),
                   "--vehicle", site["vehicle"]])
    plant.wait_line(r"listening on unixsock-stream/", START_TIMEOUT)
    os.kill(plant.proc.pid, signal.SIGKILL)
    plant.wait(10)
    assert os.path.exists(path) and os.path.exists(path + ".lock")  # stale: nobody listens
    assert not transport.socket_in_use(path)
    up = spawn(sitl_up(site, "--lockstep", "--duration", "1"))
    assert up.wait(START_TIMEOUT + 60) == 0, up.output
    assert_bit_identical(reference("surveillance", "lmi", 1000), np.load(site["log"]))
    assert not os.path.exists(path)

    up = spawn(sitl_up(site, "--speed", "1", "--duration", "60"))
    pids = up.child_pids()
    up.wait_line(r"\[plant\] autopilot ready", START_TIMEOUT)
    assert transport.socket_in_use(path)
    os.kill(pids["plant"], signal.SIGKILL)
    assert up.wait(60) == 1, up.output
    assert not os.path.exists(path) and not os.path.exists(path + ".lock")


def test_sitl_up_refuses_a_port_whose_socket_a_live_plant_holds(spawn, tmp_path):  # noqa: F811
    """A plant listening on the default socket of a port (here only there, so the TCP ports
    are free): `sitl up` on that port is one line, exit 2, before anything starts."""
    import subprocess

    site = _site(tmp_path, "held")
    path = transport.plant_socket(site["port"])
    plant = spawn([PY, "-m", "sitl.plant_process", "--lockstep", "--port", str(site["port"]),
                   "--vehicle", site["vehicle"], "--listen", f"unixsock-stream/{path}"])
    plant.wait_line(r"listening on unixsock-stream/", START_TIMEOUT)
    r = subprocess.run(sitl_up(site, "--lockstep", "--duration", "1"), capture_output=True, text=True, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, (r.stdout, r.stderr)
    assert f"the plant socket {path} is in use" in lines[0] and "[plant]" not in r.stdout
    assert transport.socket_in_use(path)  # the live plant's socket was left alone


def test_explicit_tcp_endpoints_still_link_the_halves_over_tcp(spawn, tmp_path):  # noqa: F811
    """As on two machines: the plant with --listen tcp/..., the autopilot with --connect
    tcp/...: the flight is the in-process one, over TCP, and no socket is made."""
    site = _site(tmp_path, "tcp")
    port = site["port"]
    path = transport.plant_socket(port)
    plant = spawn([PY, "-m", "gcs_tools.split_paper_flight", "plant", "--scenario", "surveillance", "--speed", "1",
                   "--duration", "3", "--vehicle", site["vehicle"], "--port", str(port),
                   "--listen", f"tcp/127.0.0.1:{port}", "--log", site["log"]])
    fc = spawn([PY, "-m", "gcs_tools.split_paper_flight", "autopilot", "--scenario", "surveillance",
                "--vehicle", site["vehicle"], "--port", str(port), "--connect", f"tcp/127.0.0.1:{port}"])
    plant.wait_line(r"autopilot ready", START_TIMEOUT)
    assert tcp_connections_to(port) == 1
    assert not os.path.exists(path)
    assert plant.wait(120) == 0, plant.output
    assert fc.wait(30) == 0, fc.output
    assert_bit_identical(reference("surveillance", "lmi", 3000), np.load(site["log"]))
    assert f"listening on tcp/127.0.0.1:{port}, " in plant.output
    assert f"connecting to tcp/127.0.0.1:{port}, " in fc.output


def test_a_socket_directory_that_is_not_private_is_refused_in_one_line(tmp_path):
    """$XDG_RUNTIME_DIR/quadpilot is a symbolic link (someone else's directory): the plant
    refuses to listen there, exit 2, one line."""
    import subprocess

    (tmp_path / "elsewhere").mkdir(mode=0o777)
    os.symlink(tmp_path / "elsewhere", tmp_path / "quadpilot")
    env = dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path))
    r = subprocess.run([PY, "-m", "sitl.plant_process", "--lockstep", "--duration", "1", "--port",
                        str(free_port_pair())], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 2, (r.stdout, r.stderr)
    err = [ln for ln in (r.stdout + r.stderr).splitlines() if "error" in ln]
    assert len(err) == 1 and f"{tmp_path / 'quadpilot'} is not a directory of this user" in err[0], err
    assert "Traceback" not in r.stdout + r.stderr
    assert not os.listdir(tmp_path / "elsewhere")
