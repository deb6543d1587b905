"""Command-line values checked before anything starts: one rule for every shell's options.

Every option of `sitl plant`, `autopilot`, `sitl up` and the one-process SITL is parsed by a
checker of this module (an argparse ``type``): a value outside its range is a usage error,
exit status 2, with one line naming the option, the value and the allowed range, e.g.

    sitl up: error: argument --speed: 0 is not in (0, 1000] (times real time)

`ArgumentParser` is argparse's with that one-line error (no usage block). Pure: no zenoh.
"""
from __future__ import annotations

import argparse
import ipaddress
import math
import os
import re
import socket
import tempfile

__all__ = ["ArgumentParser", "number", "integer", "port", "host_port", "ip_address", "locator",
           "existing_file", "writable_path", "vehicle_name", "cpu", "param_assignment", "local_address"]


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser whose usage errors are one line on stderr and exit status 2."""

    def error(self, message: str):  # noqa: D401 - argparse's hook
        self.exit(2, f"{self.prog}: error: {message}\n")


def _range_text(lo, hi, lo_open, hi_open) -> str:
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    return f"{left}{lo:g}, {hi:g}{right}"


def number(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False, unit: str = ""):
    """A finite float in the range [lo, hi] (open ends with lo_open / hi_open)."""
    what = _range_text(lo, hi, lo_open, hi_open) + (f" {unit}" if unit else "")

    def check(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number in {what}") from None
        if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi):
            raise argparse.ArgumentTypeError(f"{text} is not in {what}")
        return v

    check.__name__ = "number"
    return check


def integer(lo: int, hi: int, unit: str = ""):
    """An integer in [lo, hi]."""
    what = f"[{lo}, {hi}]" + (f" {unit}" if unit else "")

    def check(text: str) -> int:
        try:
            v = int(text, 0)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer in {what}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text} is not in {what}")
        return v

    check.__name__ = "integer"
    return check


port = integer(1, 65535)
"""A TCP/UDP port."""


def ip_address(text: str) -> str:
    """An IPv4 or IPv6 address (the links bind to it)."""
    try:
        ipaddress.ip_address(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an IP address (e.g. 127.0.0.1)") from None
    return text


def local_address(text: str) -> str:
    """An IP address of this machine (the links bind to it): tried with a UDP socket on a free
    port, so a foreign address (8.8.8.8) is a usage error, not a traceback when a link opens."""
    ip_address(text)
    family = socket.AF_INET6 if ":" in text else socket.AF_INET
    try:
        with socket.socket(family, socket.SOCK_DGRAM) as s:
            s.bind((text, 0))
    except OSError as e:
        raise argparse.ArgumentTypeError(f"{text!r} is not an address of this machine ({e.strerror})") from None
    return text


def host_port(text: str) -> str:
    """'' (link off) or HOST:PORT with a port in [1, 65535] and an IP address or host name."""
    if text == "":
        return text
    host, sep, p = text.rpartition(":")
    if not sep or not p.isdigit() or not 1 <= int(p) <= 65535 or not host or \
            not re.fullmatch(r"[A-Za-z0-9.\-]+|\[?[0-9A-Fa-f:]+\]?", host):
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT with a port in [1, 65535] ('' turns it off)")
    return text


_LOCATOR = re.compile(r"(tcp|udp|tls|quic|unixsock-stream|ws)/[^\s]+")
SOCKET_PATH_MAX = 107
"""Bytes of a unix socket's path (Linux: sun_path holds 108 with the terminating NUL)."""


def locator(text: str) -> str:
    """A Zenoh locator, e.g. tcp/127.0.0.1:7450, tls/host:7450 or unixsock-stream/PATH: for
    the IP protocols a HOST:PORT whose port is in [1, 65535] and whose host, if dotted digits,
    is an IPv4 address (tcp/999.0.0.1:1 is refused here, not by Zenoh with a traceback); for a
    unix socket a path of at most SOCKET_PATH_MAX bytes."""
    m = _LOCATOR.fullmatch(text)
    if not m:
        raise argparse.ArgumentTypeError(f"{text!r} is not a Zenoh locator (PROTO/ADDRESS with PROTO one of tcp, "
                                         "udp, tls, quic, ws, unixsock-stream; e.g. tcp/127.0.0.1:7450)")
    if m.group(1) == "unixsock-stream":
        path = text.split("/", 1)[1].split("#", 1)[0].split("?", 1)[0]
        n = len(path.encode())
        if not path or n > SOCKET_PATH_MAX or path.endswith("/"):
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a unix socket locator: unixsock-stream/PATH with a file path of at most "
                f"{SOCKET_PATH_MAX} bytes" + (f" (this one has {n})" if n > SOCKET_PATH_MAX else ""))
    if m.group(1) in ("tcp", "udp", "tls", "quic", "ws"):
        address = text.split("/", 1)[1].split("#", 1)[0].split("?", 1)[0]
        try:
            host_port(address)
            host = address.rpartition(":")[0].strip("[]")
            if re.fullmatch(r"[0-9.]+", host) or ":" in host:
                ipaddress.ip_address(host)
        except (argparse.ArgumentTypeError, ValueError):
            raise argparse.ArgumentTypeError(f"{text!r} is not a Zenoh locator: {m.group(1)}/HOST:PORT with an IP "
                                             "address or host name and a port in [1, 65535]") from None
    return text


def existing_file(text: str) -> str:
    """A readable regular file."""
    if not os.path.isfile(text) or not os.access(text, os.R_OK):
        raise argparse.ArgumentTypeError(f"{text!r} is not a readable file")
    return text


def writable_path(text: str) -> str:
    """A file path whose directory exists and is writable (a log to create)."""
    d = os.path.dirname(os.path.abspath(text))
    if not text or os.path.isdir(text) or not os.path.isdir(d) or not os.access(d, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text!r} is not a file path in a writable directory")
    return text


LOG_DIR_OFF = ("none", "off")
"""`log_dir` values that turn flight logs off (returned as "")."""


def log_dir(text: str) -> str:
    """A folder flight logs can be written to: an existing writable directory, or a path whose
    nearest existing parent is a writable directory (created on the first log); "none" or
    "off" (any case): no logs, returned as ""."""
    if text.lower() in LOG_DIR_OFF:
        return ""
    p = os.path.abspath(text)
    while not os.path.exists(p) and os.path.dirname(p) != p:
        p = os.path.dirname(p)
    if not text or not os.path.isdir(p) or not _can_create_in(p):
        raise argparse.ArgumentTypeError(f"{text!r} is not a writable folder (or none/off for no logs)")
    return text


def _can_create_in(folder: str) -> bool:
    """Whether a file can be created in `folder`: tried (an anonymous temporary file, gone when
    closed), since os.access says yes to root everywhere, /proc and read-only mounts included."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def vehicle_name(text: str) -> str:
    """One key chunk: non-empty, no '/*$?#@' nor spaces, at most 64 characters."""
    if not text or len(text) > 64 or set("/*$?#@ ") & set(text):
        raise argparse.ArgumentTypeError(f"{text!r} must be 1-64 characters free of '/*$?#@' and spaces")
    return text


def cpu(text: str) -> int:
    """A CPU this process may run on."""
    allowed = sorted(os.sched_getaffinity(0))
    try:
        v = int(text)
    except ValueError:
        v = -1
    if v not in allowed:
        raise argparse.ArgumentTypeError(f"{text!r} is not one of the CPUs allowed here {allowed}")
    return v


def param_assignment(text: str) -> str:
    """NAME=VALUE with a name of 1-16 characters and a finite number (the registry checks the range)."""
    name, sep, value = text.partition("=")
    try:
        ok = bool(sep) and 1 <= len(name.strip()) <= 16 and math.isfinite(float(value))
    except ValueError:
        ok = False
    if not ok:
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME=VALUE (name of at most 16 characters, a finite number)")
    return text
