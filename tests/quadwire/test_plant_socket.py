"""The plant's default unix socket (issue 23): where it lives, who may reach it, what a killed
run leaves. Real Zenoh sessions and real sockets."""
from __future__ import annotations

import argparse
import os
import socket
import tempfile

import pytest

from quadwire import cli, transport


@pytest.fixture
def runtime_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    return tmp_path


def test_the_default_link_is_the_plants_socket_one_per_port(runtime_dir):
    a, b = transport.plant_socket(7450), transport.plant_socket(7452)
    assert a == str(runtime_dir / "quadpilot" / "plant-7450.sock") and b != a
    assert transport.plant_endpoints(7450) == transport.Endpoints(
        listen=(f"unixsock-stream/{a}", "tcp/127.0.0.1:7450"))
    assert transport.fc_endpoints(7450) == transport.Endpoints(
        listen=("tcp/127.0.0.1:7451",), connect=(f"unixsock-stream/{a}",))
    assert transport.observer_endpoints(7450).connect == ("tcp/127.0.0.1:7450", "tcp/127.0.0.1:7451")


def test_without_a_runtime_dir_or_with_a_long_tmpdir_the_path_still_fits(monkeypatch, tmp_path):
    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    assert transport.plant_socket(7450) == str(tmp_path / f"quadpilot-{os.getuid()}" / "plant-7450.sock")
    long_dir = tmp_path / ("d" * 100)
    monkeypatch.setattr(tempfile, "tempdir", str(long_dir))
    path = transport.plant_socket(65534)
    assert path == f"/tmp/quadpilot-{os.getuid()}/plant-65534.sock"
    assert len(path.encode()) <= cli.SOCKET_PATH_MAX


def test_the_socket_directory_is_made_private(runtime_dir):
    d = runtime_dir / "quadpilot"
    transport.prepare_listen(transport.plant_endpoints(7450))
    assert d.is_dir() and d.stat().st_mode & 0o777 == 0o700
    d.chmod(0o755)  # ours but open: closed again
    transport.prepare_listen(transport.plant_endpoints(7450))
    assert d.stat().st_mode & 0o777 == 0o700


def test_a_linked_socket_directory_is_refused(runtime_dir):
    (runtime_dir / "other").mkdir()
    os.symlink(runtime_dir / "other", runtime_dir / "quadpilot")
    with pytest.raises(transport.SessionError, match="is not a directory of this user"):
        transport.prepare_listen(transport.plant_endpoints(7450))


def test_a_users_own_socket_path_is_left_to_them(runtime_dir):
    transport.prepare_listen(transport.Endpoints(listen=(f"unixsock-stream/{runtime_dir}/mine/p.sock",)))
    assert not (runtime_dir / "mine").exists()


def test_a_live_listener_holds_its_socket_and_a_closed_one_leaves_nothing(runtime_dir):
    port = transport.free_port_pair()
    path = transport.plant_socket(port)
    endpoints = transport.Endpoints(listen=(transport.plant_socket_locator(port),))
    transport.prepare_listen(endpoints)
    with transport.open_session(transport.make_config(endpoints)):
        assert transport.socket_in_use(path)
        assert not transport.remove_stale_socket(path)  # a live one is not touched
        with pytest.raises(transport.SessionError, match="Unable to acquire lock"):
            transport.open_session(transport.make_config(endpoints))  # a second plant on this port
        assert os.path.exists(path)
    assert not os.path.exists(path) and not os.path.exists(path + ".lock")
    assert not transport.socket_in_use(path) and not transport.remove_stale_socket(path)


def test_a_stale_socket_is_taken_over_or_removed(runtime_dir):
    """What a SIGKILLed listener leaves: the socket file and an unlocked lock file."""
    port = transport.free_port_pair()
    path = transport.plant_socket(port)
    endpoints = transport.Endpoints(listen=(transport.plant_socket_locator(port),))

    def leave_stale():
        transport.prepare_listen(endpoints)
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.bind(path)  # closed without unlink: the file stays, nobody listens
        open(path + ".lock", "w").close()

    leave_stale()
    assert not transport.socket_in_use(path)
    with transport.open_session(transport.make_config(endpoints)):
        assert transport.socket_in_use(path)
    leave_stale()
    assert transport.remove_stale_socket(path)
    assert not os.path.exists(path) and not os.path.exists(path + ".lock")


@pytest.mark.parametrize("n, ok", [(107, True), (108, False)])
def test_a_socket_locator_holds_at_most_107_bytes_of_path(n, ok):
    text = "unixsock-stream/" + "/tmp/" + "x" * (n - 5)
    if ok:
        assert cli.locator(text) == text
    else:
        with pytest.raises(argparse.ArgumentTypeError, match=f"at most 107 bytes \\(this one has {n}\\)"):
            cli.locator(text)


def test_without_unix_sockets_the_defaults_are_tcp_loopback_as_before(monkeypatch):
    monkeypatch.setattr(transport, "UNIX_SOCKETS", False)
    assert transport.plant_endpoints(7450) == transport.Endpoints(listen=("tcp/127.0.0.1:7450",))
    assert transport.fc_endpoints(7450) == transport.Endpoints(listen=("tcp/127.0.0.1:7451",),
                                                               connect=("tcp/127.0.0.1:7450",))


def test_old_stale_sockets_are_swept_and_live_or_fresh_ones_kept(runtime_dir):
    """`sitl up` at start: what SIGKILLed runs left (free lock, older than a minute) goes; a
    live listener's socket and a lock file just made (a plant starting) stay."""
    live, fresh, old = (transport.free_port_pair() for _ in range(3))
    transport.prepare_listen(transport.plant_endpoints(live))
    for port in (fresh, old):
        path = transport.plant_socket(port)
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.bind(path)
        open(path + ".lock", "w").close()
    t = os.path.getmtime(transport.plant_socket(old) + ".lock") - 2 * transport.STALE_SOCKET_AGE
    os.utime(transport.plant_socket(old) + ".lock", (t, t))
    endpoints = transport.Endpoints(listen=(transport.plant_socket_locator(live),))
    with transport.open_session(transport.make_config(endpoints)):
        t = os.path.getmtime(transport.plant_socket(live) + ".lock") - 2 * transport.STALE_SOCKET_AGE
        os.utime(transport.plant_socket(live) + ".lock", (t, t))
        assert transport.remove_stale_sockets(live) == 1
        assert transport.socket_in_use(transport.plant_socket(live))
    assert not os.path.exists(transport.plant_socket(old))
    assert os.path.exists(transport.plant_socket(fresh)) and os.path.exists(transport.plant_socket(fresh) + ".lock")


def test_free_port_pairs_lie_below_the_ephemeral_range():
    """A pair from the ephemeral range can lose its second port to any outgoing connection's
    local port before `sitl up` binds it (CI: "127.0.0.1:p+1 is in use" once); below the
    range only an explicit bind takes a port."""
    low, _high = transport.ephemeral_port_range()
    for _ in range(20):
        p = transport.free_port_pair()
        assert 1024 <= p and p + 1 < low, (p, low)
