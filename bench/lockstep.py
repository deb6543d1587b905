"""Lockstep throughput of the split SITL against a bare Zenoh ping-pong, in the same run.

    python bench/lockstep.py                  # pinned (the launcher's default in lockstep)
    python bench/lockstep.py --no-pin         # left to the scheduler
    python bench/lockstep.py --repeat 5 --steps 20000

Each round runs, with the same Zenoh settings (`sitl.transport`: peer, loopback, low-latency
transport, express publishers, FIFO inboxes) and the same CPU placement:

1. a bare two-process ping-pong: 96-byte "samples" answered by 48-byte "commands" (the
   wire sizes of SAMPLE and COMMAND), no computation;
2. the split lockstep flight: `sitl up --lockstep` of the scenario for the same number of
   steps, timed by the plant from its first sample to its last command.

Rounds alternate so that load from other users of the machine hits both alike; the medians
are reported. The last line is `lockstep/pingpong ratio: X`, the split step rate over the
ping-pong round-trip rate (1.0 would mean the plant and the controller cost nothing).
"""
from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from sitl import transport, wire

HERE = os.path.abspath(__file__)


def free_port_pair() -> int:
    """A port p with p and p+1 free on loopback (good enough for a benchmark)."""
    for _ in range(100):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            p = s.getsockname()[1]
        if p < 65000:
            with socket.socket() as s2:
                try:
                    s2.bind(("127.0.0.1", p + 1))
                except OSError:
                    continue
            return p
    raise RuntimeError("no free port pair")


# --------------------------------------------------------------------------- ping-pong roles

def ping(port: int, n: int, cpu: int | None, vehicle: str) -> None:
    """The plant's side: 96-byte sample out, wait for the 48-byte answer, n times."""
    if cpu is not None:
        transport.pin_to_cpu(cpu)
    keys = wire.Keys(vehicle)
    with transport.open_session(transport.make_config(transport.plant_endpoints(port))) as session:
        pub = transport.control_publisher(session, keys.sample)
        inbox = transport.Inbox(session, keys.command)
        inbox.start_ticker(0.05)
        sample = np.zeros(wire.N_SENSOR)
        # Handshake: Zenoh drops puts of the first ~0.6 s of a session.
        hello = wire.encode_sample(0, 0, sample)
        pub.put(hello)
        while True:
            buf = inbox.recv().payload.to_bytes()
            if buf[1] == wire.MsgType.COMMAND:
                break
            pub.put(hello)
        while inbox.try_recv() is not None:
            pass
        recv, put = inbox.recv, pub.put
        t0 = time.perf_counter()
        for k in range(1, n + 1):
            put(wire.encode_sample(1, k, sample))
            while True:
                buf = recv().payload.to_bytes()
                if buf[1] == wire.MsgType.COMMAND:
                    break
        dt = time.perf_counter() - t0
        put(wire.encode_wake())  # tells pong to stop
        inbox.close()
        print(f"pingpong {n} {dt:.6f}", flush=True)


def pong(port: int, cpu: int | None, vehicle: str) -> None:
    """The controller's side: answer each sample with a 48-byte command."""
    if cpu is not None:
        transport.pin_to_cpu(cpu)
    keys = wire.Keys(vehicle)
    with transport.open_session(transport.make_config(transport.fc_endpoints(port))) as session:
        pub = transport.control_publisher(session, keys.command)
        inbox = transport.Inbox(session, keys.sample)
        command = np.zeros(wire.N_COMMAND)
        recv, put = inbox.recv, pub.put
        while True:
            buf = recv().payload.to_bytes()
            if buf[1] == wire.MsgType.SAMPLE:
                _v, _t, _f, run, k = wire.HEADER.unpack_from(buf)
                put(wire.encode_command(run, k, command))
            elif buf[1] == wire.MsgType.WAKE:
                break
        inbox.close()


def run_pingpong(n: int, cpu: int | None) -> float:
    """Round trips per second of a fresh ping-pong pair."""
    port = free_port_pair()
    vehicle = f"pp{port}"
    cpu_args = ["--cpu", str(cpu)] if cpu is not None else []
    pong_p = subprocess.Popen([sys.executable, HERE, "--role", "pong", "--port", str(port),
                               "--vehicle", vehicle] + cpu_args)
    try:
        out = subprocess.run([sys.executable, HERE, "--role", "ping", "--port", str(port), "--n", str(n),
                              "--vehicle", vehicle] + cpu_args, capture_output=True, text=True, timeout=300)
        pong_p.wait(timeout=10)
    finally:
        if pong_p.poll() is None:
            pong_p.kill()
            pong_p.wait()
    line = [x for x in out.stdout.splitlines() if x.startswith("pingpong ")]
    if not line:
        raise RuntimeError(f"ping-pong failed: {out.stdout}\n{out.stderr}")
    _, count, dt = line[-1].split()
    return int(count) / float(dt)


def run_split(steps: int, pin: bool, cpu: int | None, scenario: str, controller: str) -> tuple[float, float]:
    """(steps per second, real-time factor) of a split lockstep flight."""
    port = free_port_pair()
    with tempfile.TemporaryDirectory() as tmp:
        log = os.path.join(tmp, "flight.npz")
        cmd = [sys.executable, "-m", "sitl.launcher", "up", "--lockstep", "--scenario", scenario,
               "--controller", controller, "--duration", f"{steps * 1e-3:.3f}", "--port", str(port),
               "--vehicle", f"bench{port}", "--log", log]
        cmd += (["--cpu", str(cpu)] if cpu is not None else []) if pin else ["--no-pin"]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if out.returncode != 0:
            raise RuntimeError(f"split flight failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
        d = np.load(log)
        rate = int(d["steps"]) / float(d["wall_s"])
    return rate, rate * 1e-3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20000, help="flight steps and ping-pong round trips per round")
    ap.add_argument("--repeat", type=int, default=3, help="rounds (each: one ping-pong, one split flight)")
    ap.add_argument("--no-pin", action="store_true", help="leave both processes to the scheduler")
    ap.add_argument("--cpu", type=int, default=None, help="the CPU to pin both to (default: the launcher's)")
    ap.add_argument("--scenario", default="surveillance")
    ap.add_argument("--controller", default="lmi")
    ap.add_argument("--role", choices=("ping", "pong"), help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--vehicle", default="pp", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "ping":
        return ping(args.port, args.n, args.cpu, args.vehicle)
    if args.role == "pong":
        return pong(args.port, args.cpu, args.vehicle)

    pin = not args.no_pin
    where = (f"both pinned to CPU {args.cpu}" if args.cpu is not None else
             "both pinned to the idlest CPU of each round") if pin else "left to the scheduler"
    print(f"lockstep bench: {args.steps} steps/round trips per round, {args.repeat} rounds, {where}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    pp_rates, split_rates = [], []
    for r in range(args.repeat):
        cpu = (args.cpu if args.cpu is not None else transport.default_cpu()) if pin else None
        pp = run_pingpong(args.steps, cpu)
        sp, rtf = run_split(args.steps, pin, cpu, args.scenario, args.controller)
        pp_rates.append(pp)
        split_rates.append(sp)
        where_r = f" (CPU {cpu})" if pin else ""
        print(f"round {r + 1}{where_r}: ping-pong {pp:8.0f} round trips/s ({1e6 / pp:5.1f} us); split lockstep "
              f"{sp:8.0f} steps/s ({1e6 / sp:5.1f} us), {rtf:5.1f}x real time; ratio {sp / pp:.3f}")
    pp, sp = statistics.median(pp_rates), statistics.median(split_rates)
    paired = statistics.median(s / p for s, p in zip(split_rates, pp_rates))
    print(f"median ping-pong: {pp:.0f} round trips/s")
    print(f"median split lockstep: {sp:.0f} steps/s")
    print(f"median of the per-round ratios: {paired:.3f}")
    print(f"real-time factor (split lockstep): {sp * 1e-3:.1f}x")
    print(f"lockstep/pingpong ratio: {sp / pp:.3f}")


if __name__ == "__main__":
    main()
