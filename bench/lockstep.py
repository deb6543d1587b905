"""Lockstep throughput of the split SITL against a bare Zenoh ping-pong, in the same run.

    python bench/lockstep.py                  # pinned, the two pairs taking turns (default)
    python bench/lockstep.py --sequential     # pinned, the ping-pong, then the flight
    python bench/lockstep.py --no-pin         # left to the scheduler (sequential)
    python bench/lockstep.py --repeat 15 --steps 10000
    python bench/lockstep.py --transports     # the ping-pong over Zenoh's same-host links, in turns

Each round runs, with the same Zenoh settings (`quadwire.transport`: peer, loopback, the queued
transport with drop congestion control, express publishers, ring inboxes, one Zenoh worker thread, SCHED_BATCH) and the
same CPU:

1. a bare two-process ping-pong: 104-byte "samples" answered by 56-byte "commands" (the
   wire sizes of SAMPLE and COMMAND; not signed: the flight's signing and checking is part of
   what the ratio measures), with the shells' own transport code (one
   preallocated message rewritten in place, the garbage collector off) and no computation,
   over the flight's own link (`DEFAULT_LINK`: the plant's unix socket, `sitl up`'s default);
2. the split lockstep flight: `sitl up --lockstep` of the scenario for the same number of
   steps, timed by the plant from its first sample to its last command.

The two pairs take turns on the one CPU, `--slice-ms` (10 ms) each, stopped and continued
with SIGSTOP/SIGCONT: only one pair runs at a time, and both see the machine in the same
second. That matters here: this VM's host swings by 25-65 % for 0.1-0.5 s at a time (the
2000-step segments of one flight or one ping-pong range over 28-62 us; a plain CPU-bound
loop shows it too), more than the difference being measured, so pairs run one after the
other compare two different machines. Rates are per second of the time each pair ran.

Both pairs mark the time every BLOCK (100) steps, the plant in its log (`block_wall`);
only the time a pair ran counts in a block. Interference only adds time, so the fast end
of the per-block step times is what each pair costs when the host leaves it alone: the
last line, `lockstep/pingpong ratio: X`, is the ping-pong's 10th-percentile step time over
the flight's (over all rounds; 1.0 would mean the plant and the controller cost nothing).
Before it: the 10/50/90th percentiles of both, the median rates and their ratio, the
median of the per-round rate ratios (these move by +-0.1 between runs here), the CPU time
of the two processes (all threads) per step, and the same flight in one process
(`gcs_tools.simulate`): what the transport costs.

`--transports` (issue 23) runs the bare ping-pong only, over each of Zenoh's same-host links
in turns, round by round: the `tcp/127.0.0.1` link (`sitl up`'s before issue 23), the
`unixsock-stream` socket (`sitl up`'s now: the shells' default endpoints), and the
TCP link carrying the messages in shared memory (`zenoh.shm`: each put a buffer of a
`ShmProvider`, only its descriptor on the link; Zenoh's implicit shared memory starts at
3 kB, so our 56-104 byte messages never use it unasked). It prints each link's
10/50/90th-percentile round trip and its ratio to TCP.
"""
from __future__ import annotations

import argparse
import gc
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from quadwire import transport, wire
from quadwire.transport import free_port_pair

HERE = os.path.abspath(__file__)
BLOCK = 100
"""Steps (round trips) per timing mark: the plant's truth block (`--truth-every` default)."""


# --------------------------------------------------------------------------- ping-pong roles
LINKS = ("tcp", "unixsock-stream", "shm")
"""Zenoh's same-host links measured by --transports (shm: TCP carrying shared-memory buffers)."""
DEFAULT_LINK = "unixsock-stream"
"""The link of `sitl up` on one host (`transport.plant_endpoints`): the lockstep rounds' ping-pong
runs over it, as the flight does."""


def link_endpoints(link: str, port: int, plant: bool) -> transport.Endpoints:
    """The plant's (listening) or the controller's (connecting) endpoints over `link`: the
    shells' defaults for the unix socket, explicit TCP endpoints (as before issue 23) for TCP
    and shared memory."""
    if link == "unixsock-stream":
        return transport.plant_endpoints(port) if plant else transport.fc_endpoints(port)
    host = transport.DEFAULT_HOST
    return transport.Endpoints(listen=(f"tcp/{host}:{port}",)) if plant else \
        transport.Endpoints(listen=(f"tcp/{host}:{port + 1}",), connect=(f"tcp/{host}:{port}",))


def shm_put(put):
    """`put` with each message copied into a shared-memory buffer first (one provider a process)."""
    import zenoh.shm
    provider = zenoh.shm.ShmProvider.default_backend(1 << 20)
    # the pool reclaims buffers only when an allocation asks it to: without the policy 1 MiB of
    # 104-byte puts ran out ("out of memory") after ~10,000 round trips and the pong hung
    reclaim = zenoh.shm.GarbageCollect()

    def put_shm(msg) -> None:
        buf = provider.alloc(len(msg), policy=reclaim)
        buf[:] = bytes(msg)
        put(buf)
    return put_shm


def ping(port: int, n: int, cpu: int | None, vehicle: str, marks_path: str | None = None,
         link: str = DEFAULT_LINK) -> None:
    """The plant's side: 104-byte sample out, wait for the 56-byte answer, n times."""
    if cpu is not None:
        transport.pin_to_cpu(cpu)
    transport.use_one_zenoh_thread()  # as the shells do
    keys = wire.Keys(vehicle)
    endpoints = link_endpoints(link, port, True)
    transport.prepare_listen(endpoints)
    with transport.open_session(transport.make_config(endpoints)) as session:
        pub = transport.control_publisher(session, keys.sample)
        inbox = transport.Inbox(session, keys.command)
        inbox.start_ticker(0.05)
        sample = np.zeros(wire.N_SENSOR)
        # Handshake: Zenoh drops puts of the first ~0.6 s of a session.
        hello = wire.encode_sample(0, 0, sample)
        pub.put(hello)
        while True:
            buf = inbox.recv().payload.to_bytes()
            if buf[wire.OFF_TYPE] == wire.MsgType.COMMAND:
                break
            pub.put(hello)
        while inbox.try_recv() is not None:
            pass
        # The shells' own transport code, without their computation: one preallocated
        # message rewritten in place, plain int compares, the garbage collector off.
        recv, put = inbox.recv, (shm_put(pub.put) if link == "shm" else pub.put)
        msg = bytearray(wire.encode_sample(1, 0, sample))
        set_run_k = wire.HEADER_RUN_K.pack_into
        command_type = int(wire.MsgType.COMMAND)
        off_type, off_run = wire.OFF_TYPE, wire.OFF_RUN
        gc.collect()
        gc.freeze()
        gc.disable()
        cpu0 = time.process_time()
        t0 = time.perf_counter()
        marks = [0.0] * (n // BLOCK)
        perf = time.perf_counter
        for k in range(1, n + 1):
            set_run_k(msg, off_run, 1, k)
            put(msg)
            while True:
                buf = recv().payload.to_bytes()
                if buf[off_type] == command_type:
                    break
            if k % BLOCK == 0:
                marks[k // BLOCK - 1] = perf()  # as the plant marks its blocks of truth rows
        dt = time.perf_counter() - t0
        cpu = time.process_time() - cpu0
        put(wire.encode_wake())  # tells pong to stop
        inbox.close()
        if marks_path:
            np.save(marks_path, np.array(marks))
        print(f"pingpong {n} {dt:.6f} {cpu:.6f} {t0:.6f}", flush=True)


def pong(port: int, cpu: int | None, vehicle: str, link: str = DEFAULT_LINK) -> None:
    """The controller's side: answer each sample with a 56-byte command."""
    if cpu is not None:
        transport.pin_to_cpu(cpu)
    transport.use_one_zenoh_thread()  # as the shells do
    keys = wire.Keys(vehicle)
    with transport.open_session(transport.make_config(link_endpoints(link, port, False))) as session:
        pub = transport.control_publisher(session, keys.command)
        inbox = transport.Inbox(session, keys.sample)
        recv, put = inbox.recv, (shm_put(pub.put) if link == "shm" else pub.put)
        answer = bytearray(wire.encode_command(0, 0, np.zeros(wire.N_COMMAND)))
        run_k, set_run_k = wire.HEADER_RUN_K.unpack_from, wire.HEADER_RUN_K.pack_into
        sample_type, wake_type = int(wire.MsgType.SAMPLE), int(wire.MsgType.WAKE)
        off_type, off_run = wire.OFF_TYPE, wire.OFF_RUN
        gc.collect()
        gc.freeze()
        gc.disable()
        n, cpu0 = 0, None
        while True:
            buf = recv().payload.to_bytes()
            if buf[off_type] == sample_type:
                run, k = run_k(buf, off_run)
                set_run_k(answer, off_run, run, k)
                put(answer)
                if run == 1:
                    if cpu0 is None:
                        cpu0 = time.process_time()
                    n += 1
            elif buf[off_type] == wake_type:
                break
        cpu = time.process_time() - cpu0 if cpu0 is not None else 0.0
        inbox.close()
        print(f"pong {n} {cpu:.6f}", flush=True)


def pingpong_argv(role: str, port: int, n: int, cpu: int | None, marks: str | None = None,
                  link: str = DEFAULT_LINK) -> list[str]:
    argv = [sys.executable, HERE, "--role", role, "--port", str(port), "--vehicle", f"pp{port}", "--link", link]
    argv += ["--n", str(n)] + (["--marks", marks] if marks else []) if role == "ping" else []
    return argv + (["--cpu", str(cpu)] if cpu is not None else [])


def block_times(starts_and_marks, ran=None) -> np.ndarray:
    """Seconds a step (round trip) took in each block of BLOCK, between consecutive marks;
    with `ran` (a Group), only the time the pair was running counts."""
    t = np.asarray(starts_and_marks, dtype=float)
    if ran is None:
        return np.diff(t) / BLOCK
    return np.array([ran.running(a, b) for a, b in zip(t[:-1], t[1:])]) / BLOCK


def pingpong_result(ping_out: str, pong_out: str, marks: str, ran=None):
    """(round trips per second, CPU seconds of both processes per round trip, seconds per
    round trip of each block) from the roles' lines and marks; with `ran` (a Group), per
    second of the time the pair was running."""
    line = [x for x in ping_out.splitlines() if x.startswith("pingpong ")]
    pong_line = [x for x in pong_out.splitlines() if x.startswith("pong ")]
    if not line or not pong_line:
        raise RuntimeError(f"ping-pong failed: {ping_out}\n{pong_out}")
    _, count, dt, cpu_ping, t0 = line[-1].split()
    _, n_pong, cpu_pong = pong_line[-1].split()
    seconds = float(dt) if ran is None else ran.running(float(t0), float(t0) + float(dt))
    blocks = block_times(np.concatenate([[float(t0)], np.load(marks)]), ran)
    return (int(count) / seconds, float(cpu_ping) / int(count) + float(cpu_pong) / max(int(n_pong), 1),
            blocks)


def run_pingpong(n: int, cpu: int | None, link: str = DEFAULT_LINK):
    """`pingpong_result` of a fresh pair, run alone (over `link`, one of `LINKS`)."""
    port = free_port_pair()
    with tempfile.TemporaryDirectory() as tmp:
        marks = os.path.join(tmp, "marks.npy")
        pong_p = subprocess.Popen(pingpong_argv("pong", port, n, cpu, link=link), stdout=subprocess.PIPE, text=True)
        try:
            out = subprocess.run(pingpong_argv("ping", port, n, cpu, marks, link), capture_output=True, text=True,
                                 timeout=300)
            pong_out, _ = pong_p.communicate(timeout=10)
        finally:
            if pong_p.poll() is None:
                pong_p.kill()
                pong_p.wait()
        return pingpong_result(out.stdout + out.stderr, pong_out, marks)


def launcher_module(tree: str | None = None) -> str:
    """The launcher of the checkout `tree` (default: this one): `gcs_tools.launcher`, or
    `sitl.launcher` in checkouts from before the layers moved (for bench/ab_split.py)."""
    tree = tree or os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return "gcs_tools.launcher" if os.path.exists(os.path.join(tree, "gcs_tools", "launcher.py")) else "sitl.launcher"


def split_argv(steps: int, pin: bool, cpu: int | None, scenario: str, controller: str, log: str,
               tree: str | None = None) -> list[str]:
    """`sitl up --lockstep` of a scenario flight, run with the launcher of checkout `tree`."""
    port = free_port_pair()
    cmd = [sys.executable, "-m", launcher_module(tree), "up", "--lockstep", "--scenario", scenario,
           "--controller", controller, "--duration", f"{steps * 1e-3:.3f}", "--port", str(port),
           "--vehicle", f"bench{port}", "--log", log]
    return cmd + ((["--cpu", str(cpu)] if cpu is not None else []) if pin else ["--no-pin"])


def split_result(log: str, out: str, ran=None):
    """(steps per second, CPU seconds of both processes per step, seconds per step of each
    block) from the plant's log and the launcher's output; with `ran` (a Group), per second
    of the time the pair was running."""
    d = np.load(log)
    steps = int(d["steps"])
    t0, wall = float(d["t_start"]), float(d["wall_s"])
    seconds = wall if ran is None else ran.running(t0, t0 + wall)
    m = re.search(r"autopilot CPU ([0-9.]+) us/step", out)
    fc_cpu = float(m.group(1)) * 1e-6 if m else float("nan")
    blocks = block_times(np.concatenate([[t0], d["block_wall"][:steps // BLOCK]]), ran)
    return steps / seconds, float(d["cpu_s"]) / steps + fc_cpu, blocks


def run_split(steps: int, pin: bool, cpu: int | None, scenario: str, controller: str):
    """`split_result` of a split lockstep flight, run alone."""
    with tempfile.TemporaryDirectory() as tmp:
        log = os.path.join(tmp, "flight.npz")
        out = subprocess.run(split_argv(steps, pin, cpu, scenario, controller, log),
                             capture_output=True, text=True, timeout=600)
        if out.returncode != 0:
            raise RuntimeError(f"split flight failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
        return split_result(log, out.stdout)


# --------------------------------------------------------------------------- interleaved rounds

class Group:
    """Processes stopped and continued together (SIGSTOP/SIGCONT), with the wall-clock
    intervals (time.perf_counter, CLOCK_MONOTONIC as in every process) in which they ran."""

    def __init__(self, pids, running: bool):
        self.pids = list(pids)
        self.intervals = []
        self._since = time.perf_counter() if running else None

    def _signal(self, sig) -> None:
        for pid in self.pids:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass

    def stop(self) -> None:
        self._signal(signal.SIGSTOP)
        if self._since is not None:
            self.intervals.append((self._since, time.perf_counter()))
            self._since = None

    def cont(self) -> None:
        self._since = time.perf_counter()
        self._signal(signal.SIGCONT)

    def running(self, t0: float, t1: float) -> float:
        """Seconds of [t0, t1] in which the group ran."""
        spans = self.intervals + ([(self._since, time.perf_counter())] if self._since is not None else [])
        return sum(max(0.0, min(b, t1) - max(a, t0)) for a, b in spans)


def _drain(stream, lines: list) -> threading.Thread:
    t = threading.Thread(target=lambda: lines.extend(stream), daemon=True)
    t.start()
    return t


def run_interleaved(steps: int, cpu: int | None, scenario: str, controller: str,
                    slice_s: float):
    """One ping-pong pair and one split flight on the same CPU, taking turns of `slice_s`.

    Only one pair runs at any time (the other is stopped), so neither disturbs the other,
    and both see the machine as it is in the same second: the host's own swings (a plain
    CPU-bound loop here runs 25-35 % slower for 0.1-0.5 s at a time) hit both alike. Rates
    are per second of the time each pair ran. Returns (`pingpong_result`, `split_result`).
    """
    with tempfile.TemporaryDirectory() as tmp:
        log = os.path.join(tmp, "flight.npz")
        launcher = subprocess.Popen(split_argv(steps, True, cpu, scenario, controller, log),
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        split_lines: list[str] = []
        pids = None
        for line in launcher.stdout:
            split_lines.append(line)
            m = re.search(r"plant pid (\d+), autopilot pid (\d+)", line)
            if m:
                pids = int(m.group(1)), int(m.group(2))
                break
        if pids is None:
            launcher.wait()
            raise RuntimeError("split flight failed to start:\n" + "".join(split_lines))
        split = Group(pids, running=True)
        split.stop()  # before the ping-pong starts; its few ms of start-up ran alone
        drain_split = _drain(launcher.stdout, split_lines)
        port = free_port_pair()
        pong = subprocess.Popen(pingpong_argv("pong", port, steps, cpu), stdout=subprocess.PIPE, text=True)
        marks = os.path.join(tmp, "marks.npy")
        ping = subprocess.Popen(pingpong_argv("ping", port, steps, cpu, marks), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        pp = Group((pong.pid, ping.pid), running=True)
        pp_lines: list[str] = []
        pong_lines: list[str] = []
        drains = (_drain(ping.stdout, pp_lines), _drain(pong.stdout, pong_lines))
        deadline = time.perf_counter() + 600
        turn = pp
        try:
            while time.perf_counter() < deadline:
                time.sleep(slice_s)
                pp_done = ping.poll() is not None and pong.poll() is not None
                split_done = launcher.poll() is not None
                if pp_done and split_done:
                    turn.stop()  # closes its last interval
                    break
                other = split if turn is pp else pp
                if not (pp_done or split_done):
                    turn.stop()
                    other.cont()
                    turn = other
                elif (turn is pp and pp_done) or (turn is split and split_done):
                    turn.stop()  # finished: the other runs to its end alone
                    other.cont()
                    turn = other
        finally:
            for p in (ping, pong, launcher):
                if p.poll() is None:
                    p.kill()
                p.wait()
            for t in drains + (drain_split,):
                t.join(timeout=5)
        if launcher.returncode != 0:
            raise RuntimeError(f"split flight failed ({launcher.returncode}):\n" + "".join(split_lines))
        return (pingpong_result("".join(pp_lines), "".join(pong_lines), marks, pp),
                split_result(log, "".join(split_lines), split))


def run_in_process(steps: int, scenario: str, controller: str) -> float:
    """Steps per second of the same flight in one process (`gcs_tools.simulate`), no transport."""
    from gcs_tools.paper_flights import load_scenario
    from gcs_tools.simulate import simulate

    sc = load_scenario(scenario)
    name = controller.replace("-", "_")
    simulate(sc.plant(seed=0), sc.flight_controller(name), 100)  # load the compiled kernels
    plant, fc = sc.plant(seed=0), sc.flight_controller(name)
    t0 = time.perf_counter()
    log = simulate(plant, fc, steps)
    return log.n / (time.perf_counter() - t0)


def compare_transports(steps: int, repeat: int, cpu: int | None) -> None:
    """The ping-pong over each of `LINKS`, the links taking turns round by round, both
    processes pinned to one CPU as in the lockstep rounds."""
    print(f"Zenoh same-host links: ping-pong of {steps} round trips, {repeat} rounds, links in turns, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    blocks = {link: [] for link in LINKS}
    for r in range(repeat):
        where = cpu if cpu is not None else transport.default_cpu()
        line = []
        for link in LINKS:
            rate, _cpu_s, b = run_pingpong(steps, where, link)
            blocks[link].append(b)
            line.append(f"{link} {1e6 / rate:5.1f} us")
        print(f"round {r + 1} (CPU {where}): " + ", ".join(line), flush=True)
    q = {link: np.percentile(np.concatenate(b), (10, 50, 90)) * 1e6 for link, b in blocks.items()}
    for link in LINKS:
        print(f"{link:16s} round trip 10/50/90th percentile {q[link][0]:5.1f} / {q[link][1]:5.1f} / "
              f"{q[link][2]:5.1f} us; over tcp {q[link][0] / q['tcp'][0]:.3f} / {q[link][1] / q['tcp'][1]:.3f}")
    best = min(LINKS, key=lambda link: q[link][1])
    print(f"fastest (median): {best}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20000, help="flight steps and ping-pong round trips per round")
    ap.add_argument("--repeat", type=int, default=9,
                    help="rounds (each: one ping-pong, one split flight); medians over them (default 9)")
    ap.add_argument("--no-pin", action="store_true", help="leave both processes to the scheduler")
    ap.add_argument("--cpu", type=int, default=None, help="the CPU to pin both to (default: the launcher's)")
    ap.add_argument("--sequential", action="store_true",
                    help="run the ping-pong, then the flight, each alone (default when not pinned: interleaved)")
    ap.add_argument("--slice-ms", type=float, default=10.0,
                    help="turn length of the interleaved pairs [ms] (default 10)")
    ap.add_argument("--scenario", default="surveillance")
    ap.add_argument("--controller", default="lmi")
    ap.add_argument("--role", choices=("ping", "pong"), help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--marks", help=argparse.SUPPRESS)
    ap.add_argument("--vehicle", default="pp", help=argparse.SUPPRESS)
    ap.add_argument("--link", default=DEFAULT_LINK, choices=LINKS, help=argparse.SUPPRESS)
    ap.add_argument("--transports", action="store_true",
                    help="only the ping-pong, over each of Zenoh's same-host links in turns (tcp, unixsock, shm)")
    args = ap.parse_args()
    if args.role == "ping":
        return ping(args.port, args.n, args.cpu, args.vehicle, args.marks, args.link)
    if args.role == "pong":
        return pong(args.port, args.cpu, args.vehicle, args.link)
    if args.transports:
        return compare_transports(args.steps, args.repeat, args.cpu)

    pin = not args.no_pin
    interleave = pin and not args.sequential  # taking turns needs both pairs on one CPU
    where = (f"both pinned to CPU {args.cpu}" if args.cpu is not None else
             "both pinned to the idlest CPU of each round") if pin else "left to the scheduler"
    how = (f"the ping-pong pair and the flight taking turns of {args.slice_ms:g} ms" if interleave
           else "the ping-pong, then the flight")
    print(f"lockstep bench: {args.steps} steps/round trips per round, {args.repeat} rounds, {where}, {how}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    pp_rates, split_rates, pp_cpus, split_cpus, inproc_rates = [], [], [], [], []
    pp_blocks, split_blocks = [], []
    for r in range(args.repeat):
        cpu = (args.cpu if args.cpu is not None else transport.default_cpu()) if pin else None
        if interleave:
            (pp, pp_cpu, pp_b), (sp, sp_cpu, sp_b) = run_interleaved(
                args.steps, cpu, args.scenario, args.controller, args.slice_ms * 1e-3)
        else:
            pp, pp_cpu, pp_b = run_pingpong(args.steps, cpu)
            sp, sp_cpu, sp_b = run_split(args.steps, pin, cpu, args.scenario, args.controller)
        pp_blocks.append(pp_b)
        split_blocks.append(sp_b)
        inproc_rates.append(run_in_process(args.steps, args.scenario, args.controller))
        pp_rates.append(pp)
        split_rates.append(sp)
        pp_cpus.append(pp_cpu)
        split_cpus.append(sp_cpu)
        where_r = f" (CPU {cpu})" if pin else ""
        print(f"round {r + 1}{where_r}: ping-pong {pp:8.0f} round trips/s ({1e6 / pp:5.1f} us, "
              f"CPU {pp_cpu * 1e6:5.1f} us); "
              f"split lockstep {sp:8.0f} steps/s ({1e6 / sp:5.1f} us, CPU {sp_cpu * 1e6:5.1f} us), "
              f"{sp * 1e-3:5.1f}x real time; ratio {sp / pp:.3f}", flush=True)
    pp, sp = statistics.median(pp_rates), statistics.median(split_rates)
    inproc = statistics.median(inproc_rates)
    print(f"median in-process (same flight, one process, no transport): {inproc:.0f} steps/s, "
          f"{inproc * 1e-3:.0f}x real time; in-process/split ratio {inproc / sp:.1f}")
    paired = statistics.median(s / p for s, p in zip(split_rates, pp_rates))
    pp_cpu, sp_cpu = statistics.median(pp_cpus), statistics.median(split_cpus)
    print(f"CPU per round trip / step (both processes, all threads, medians): ping-pong {pp_cpu * 1e6:.1f} us, "
          f"split {sp_cpu * 1e6:.1f} us")
    print(f"median rates: ping-pong {pp:.0f} round trips/s, split lockstep {sp:.0f} steps/s; their ratio "
          f"{sp / pp:.3f}; median of the per-round ratios {paired:.3f}")
    pp_q = np.percentile(np.concatenate(pp_blocks), (10, 50, 90)) * 1e6
    sp_q = np.percentile(np.concatenate(split_blocks), (10, 50, 90)) * 1e6
    n_blocks = sum(len(b) for b in pp_blocks)
    print(f"per block of {BLOCK} ({n_blocks} a side), 10/50/90th percentile: ping-pong "
          f"{pp_q[0]:.1f} / {pp_q[1]:.1f} / {pp_q[2]:.1f} us, split {sp_q[0]:.1f} / {sp_q[1]:.1f} / {sp_q[2]:.1f} us; "
          f"ratios {pp_q[0] / sp_q[0]:.3f} / {pp_q[1] / sp_q[1]:.3f} / {pp_q[2] / sp_q[2]:.3f}")
    print(f"real-time factor (split lockstep): {sp * 1e-3:.1f}x")
    print(f"lockstep/pingpong ratio: {pp_q[0] / sp_q[0]:.3f}")

if __name__ == "__main__":
    main()
