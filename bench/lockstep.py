"""Lockstep throughput of the split SITL against a bare Zenoh ping-pong, in the same run.

    python bench/lockstep.py                  # pinned (the launcher's default in lockstep)
    python bench/lockstep.py --no-pin         # left to the scheduler
    python bench/lockstep.py --repeat 9 --steps 20000

Each round runs, with the same Zenoh settings (`sitl.transport`: peer, loopback, low-latency
transport, express publishers, FIFO inboxes) and the same CPU placement:

1. a bare two-process ping-pong: 96-byte "samples" answered by 48-byte "commands" (the
   wire sizes of SAMPLE and COMMAND), no computation;
2. the split lockstep flight: `sitl up --lockstep` of the scenario for the same number of
   steps, timed by the plant from its first sample to its last command.

Both also report the CPU time of the two processes (all threads) per round trip or step:
on one CPU shared by nobody else the rate is its inverse, so the CPU ratio is the rate ratio
the machine would show without other users' load.

Rounds alternate so that load from other users of the machine hits both alike; the medians
are reported. Identical rounds vary by up to +-20 % (the same ping-pong, the same context
switch counts: the machine, not the code), so the default is 7 rounds. The same flight run
in one process (`gcs_tools.simulate`) gives the in-process/split ratio: what the transport costs. The last line is `lockstep/pingpong ratio: X`, the split step rate over the
ping-pong round-trip rate (1.0 would mean the plant and the controller cost nothing).
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from sitl import transport, wire
from sitl.transport import free_port_pair

HERE = os.path.abspath(__file__)


# --------------------------------------------------------------------------- ping-pong roles

def ping(port: int, n: int, cpu: int | None, vehicle: str) -> None:
    """The plant's side: 96-byte sample out, wait for the 48-byte answer, n times."""
    if cpu is not None:
        transport.pin_to_cpu(cpu)
    transport.use_one_zenoh_thread()  # as the shells do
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
        cpu0 = time.process_time()
        t0 = time.perf_counter()
        for k in range(1, n + 1):
            put(wire.encode_sample(1, k, sample))
            while True:
                buf = recv().payload.to_bytes()
                if buf[1] == wire.MsgType.COMMAND:
                    break
        dt = time.perf_counter() - t0
        cpu = time.process_time() - cpu0
        put(wire.encode_wake())  # tells pong to stop
        inbox.close()
        print(f"pingpong {n} {dt:.6f} {cpu:.6f}", flush=True)


def pong(port: int, cpu: int | None, vehicle: str) -> None:
    """The controller's side: answer each sample with a 48-byte command."""
    if cpu is not None:
        transport.pin_to_cpu(cpu)
    transport.use_one_zenoh_thread()  # as the shells do
    keys = wire.Keys(vehicle)
    with transport.open_session(transport.make_config(transport.fc_endpoints(port))) as session:
        pub = transport.control_publisher(session, keys.command)
        inbox = transport.Inbox(session, keys.sample)
        command = np.zeros(wire.N_COMMAND)
        recv, put = inbox.recv, pub.put
        n, cpu0 = 0, None
        while True:
            buf = recv().payload.to_bytes()
            if buf[1] == wire.MsgType.SAMPLE:
                _v, _t, _f, run, k = wire.HEADER.unpack_from(buf)
                put(wire.encode_command(run, k, command))
                if run == 1:
                    if cpu0 is None:
                        cpu0 = time.process_time()
                    n += 1
            elif buf[1] == wire.MsgType.WAKE:
                break
        cpu = time.process_time() - cpu0 if cpu0 is not None else 0.0
        inbox.close()
        print(f"pong {n} {cpu:.6f}", flush=True)


def run_pingpong(n: int, cpu: int | None) -> tuple[float, float]:
    """(round trips per second, CPU seconds of both processes per round trip) of a fresh pair."""
    port = free_port_pair()
    vehicle = f"pp{port}"
    cpu_args = ["--cpu", str(cpu)] if cpu is not None else []
    pong_p = subprocess.Popen([sys.executable, HERE, "--role", "pong", "--port", str(port),
                               "--vehicle", vehicle] + cpu_args, stdout=subprocess.PIPE, text=True)
    try:
        out = subprocess.run([sys.executable, HERE, "--role", "ping", "--port", str(port), "--n", str(n),
                              "--vehicle", vehicle] + cpu_args, capture_output=True, text=True, timeout=300)
        pong_out, _ = pong_p.communicate(timeout=10)
    finally:
        if pong_p.poll() is None:
            pong_p.kill()
            pong_p.wait()
    line = [x for x in out.stdout.splitlines() if x.startswith("pingpong ")]
    pong_line = [x for x in pong_out.splitlines() if x.startswith("pong ")]
    if not line or not pong_line:
        raise RuntimeError(f"ping-pong failed: {out.stdout}\n{out.stderr}")
    _, count, dt, cpu_ping = line[-1].split()
    _, n_pong, cpu_pong = pong_line[-1].split()
    return int(count) / float(dt), float(cpu_ping) / int(count) + float(cpu_pong) / max(int(n_pong), 1)


def run_split(steps: int, pin: bool, cpu: int | None, scenario: str, controller: str) -> tuple[float, float]:
    """(steps per second, CPU seconds of both processes per step) of a split lockstep flight."""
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
        plant_cpu = float(d["cpu_s"]) / int(d["steps"])
    m = re.search(r"autopilot CPU ([0-9.]+) us/step", out.stdout)
    fc_cpu = float(m.group(1)) * 1e-6 if m else float("nan")
    return rate, plant_cpu + fc_cpu


def run_in_process(steps: int, scenario: str, controller: str) -> float:
    """Steps per second of the same flight in one process (`gcs_tools.simulate`), no transport."""
    from gcs_tools.scenario import load_scenario
    from gcs_tools.simulate import simulate

    sc = load_scenario(scenario)
    name = controller.replace("-", "_")
    simulate(sc.plant(seed=0), sc.flight_controller(name), 100)  # load the compiled kernels
    plant, fc = sc.plant(seed=0), sc.flight_controller(name)
    t0 = time.perf_counter()
    log = simulate(plant, fc, steps)
    return log.n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20000, help="flight steps and ping-pong round trips per round")
    ap.add_argument("--repeat", type=int, default=7,
                    help="rounds (each: one ping-pong, one split flight); medians over them (default 7)")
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
    pp_rates, split_rates, pp_cpus, split_cpus, inproc_rates = [], [], [], [], []
    for r in range(args.repeat):
        cpu = (args.cpu if args.cpu is not None else transport.default_cpu()) if pin else None
        pp, pp_cpu = run_pingpong(args.steps, cpu)
        sp, sp_cpu = run_split(args.steps, pin, cpu, args.scenario, args.controller)
        inproc_rates.append(run_in_process(args.steps, args.scenario, args.controller))
        pp_rates.append(pp)
        split_rates.append(sp)
        pp_cpus.append(pp_cpu)
        split_cpus.append(sp_cpu)
        where_r = f" (CPU {cpu})" if pin else ""
        print(f"round {r + 1}{where_r}: ping-pong {pp:8.0f} round trips/s ({1e6 / pp:5.1f} us, CPU {pp_cpu * 1e6:5.1f} us); "
              f"split lockstep {sp:8.0f} steps/s ({1e6 / sp:5.1f} us, CPU {sp_cpu * 1e6:5.1f} us), "
              f"{sp * 1e-3:5.1f}x real time; ratio {sp / pp:.3f}", flush=True)
    pp, sp = statistics.median(pp_rates), statistics.median(split_rates)
    inproc = statistics.median(inproc_rates)
    print(f"median in-process (same flight, one process, no transport): {inproc:.0f} steps/s, "
          f"{inproc * 1e-3:.0f}x real time; in-process/split ratio {inproc / sp:.1f}")
    paired = statistics.median(s / p for s, p in zip(split_rates, pp_rates))
    pp_cpu, sp_cpu = statistics.median(pp_cpus), statistics.median(split_cpus)
    print(f"median ping-pong: {pp:.0f} round trips/s")
    print(f"median split lockstep: {sp:.0f} steps/s")
    print(f"median of the per-round ratios: {paired:.3f}")
    print(f"best rounds (interference only adds time): ping-pong {max(pp_rates):.0f}/s, split {max(split_rates):.0f}/s, "
          f"ratio {max(split_rates) / max(pp_rates):.3f}")
    print(f"CPU per round trip / step (both processes, all threads): ping-pong {pp_cpu * 1e6:.1f} us, "
          f"split {sp_cpu * 1e6:.1f} us; their ratio {pp_cpu / sp_cpu:.3f} (what the rate ratio tends to on "
          f"one otherwise idle core; insensitive to others' load)")
    print(f"real-time factor (split lockstep): {sp * 1e-3:.1f}x")
    print(f"lockstep/pingpong ratio: {sp / pp:.3f}")


if __name__ == "__main__":
    main()
