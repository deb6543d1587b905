"""`sitl`: start the split SITL with one command (like ArduPilot's sim_vehicle.py).

    sitl up                         # the MAVLink vehicle, lockstep paced to 1x (GCS link
                                    # 127.0.0.1:14550, API link 127.0.0.1:14540), until Ctrl-C
    sitl up --realtime              # the same, in real time (delay margin 30 ms; --max-lag)
    sitl up --speed 10              # lockstep paced to 10x real time
    sitl up --lockstep              # lockstep, as fast as possible
    sitl up --controller ekf-lqr --scenario lemniscate   # a scenario flight, then exit
    sitl plant --lockstep           # the plant alone (run `autopilot` elsewhere)

Without ``--scenario`` both processes run in vehicle mode: the plant on the ground with rotor
limits (``--no-rotor-limits``: the paper's plant), the autopilot a MAVLink vehicle
(``--gcs``, ``--api``, ``--bind``, ``--tcp``, ``--params``, ``--param`` are forwarded to it).

`sitl up` starts `sitl plant` and `autopilot` as two processes, forwards their output with
a `[plant]` / `[autopilot]` prefix, and stops both when either exits or on Ctrl-C: the
survivor gets `--grace` seconds to finish by itself (the autopilot reports its failsafe when
the plant dies), then SIGINT, then SIGTERM, then SIGKILL. The children run in their own
process groups (a Ctrl-C reaches the launcher, which forwards it once) and die with the
launcher (PR_SET_PDEATHSIG), so no orphan survives it, even a SIGKILLed launcher.

Exit status: 0 both finished the flight; 1 a process failed (exited non-zero or was killed;
the last line names it and how); 2 usage; 130 interrupted (Ctrl-C / SIGTERM).

CPU pinning (`--pin`, default on in lockstep on a machine with 2+ CPUs): both processes run
on one CPU, as SCHED_BATCH processes. A lockstep step is a round trip plant -> autopilot ->
plant, so its rate is set by wake-ups and context switches, not by computation. Measured on
the 2-core development machine (zenoh 1.10.2, ~100-byte payloads): with the processes on
different cores a round trip costs ~120-200 us (the cross-core wake-up dominates); on the
same core, with FIFO channels, express publishers, one Zenoh
runtime thread per process and no wake-up preemption (SCHED_BATCH), ~29-38 us. Busy-polling
instead of blocking would keep both cores hot and starve Zenoh's own threads (tails of 100+
ms), so the processes block and share one core. In free-running real time the 1 ms deadline
is far above either figure, so there the processes are left to the scheduler, which can
move them away from a busy core. Details: sitl/README.md.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time

from autopilot.shells.fc_args import PLANT_LOST_LINGER, mavlink_argv, parse_udp_target
from quadwire import cli, transport
from quadwire.plant_config import SIM_PARAMETERS, SIM_START_PARAMETERS, PlantConfig
from quadwire.plant_options import config_from_args

PINNING = __doc__[__doc__.index("CPU pinning"):]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """preexec_fn of a child (Linux): SIGTERM when its parent (the launcher, the demo) dies,
    so even a SIGKILLed parent leaves no simulator running; and its own process group."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass
    os.setpgid(0, 0)


def describe_exit(code: int) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"was killed by {name} (signal {-code})"
    return "exited normally (0)" if code == 0 else f"exited with status {code}"


class Child:
    """One supervised process with its output forwarded line by line."""

    def __init__(self, name: str, argv: list[str], out, env=None):
        self.name = name
        self.argv = argv
        self.out = out
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, env=env, preexec_fn=die_with_parent,
                                     bufsize=1, text=True, errors="replace")
        self.exited_at = None
        self.linger = 0.0
        """Extra seconds this child gets to stop by itself after another one exited (the
        autopilot heartbeats EMERGENCY for a while when its plant died)."""
        self._reader = None

    def start_forwarding(self) -> None:
        def pump():
            for line in self.proc.stdout:
                self.out(f"[{self.name}] {line.rstrip()}")
        self._reader = threading.Thread(target=pump, name=f"out-{self.name}", daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def frozen(self) -> bool:
        """Stopped by a signal or traced (`autopilot.shells.process_state.process_stopped`)."""
        from autopilot.shells.process_state import process_stopped
        return process_stopped(self.proc.pid)

    def poll(self):
        code = self.proc.poll()
        if code is not None and self.exited_at is None:
            self.exited_at = time.monotonic()
        return code

    def signal(self, sig) -> None:
        if self.proc.poll() is None:
            try:
                os.kill(self.proc.pid, sig)
            except ProcessLookupError:
                pass

    def stop(self, grace: float) -> None:
        stop_all([self], grace)

    def finish_output(self) -> None:
        if self._reader is not None:
            self._reader.join(timeout=2.0)


def stop_all(children: list[Child], grace: float) -> None:
    """SIGINT, then SIGTERM, then SIGKILL to the children still running, `grace` seconds
    apart, until all have exited."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        running = [c for c in children if c.poll() is None]
        if not running:
            break
        for c in running:
            c.signal(sig)
        end = time.monotonic() + grace
        while time.monotonic() < end and any(c.poll() is None for c in running):
            time.sleep(0.01)
    for c in children:
        c.proc.wait()
        c.poll()


FROZEN_REPORT_S = 0.3
"""A child stopped by a signal this long [wall s] is reported frozen: longer than any stop a
debugger's attach makes, well inside issue 24's 1 s to tell a GCS."""


class FreezeWatch:
    """Tells when a supervised child is stopped by a signal and when it runs again: a stopped
    autopilot cannot say so itself, and in lockstep the whole simulation holds with it, so
    a GCS would see heartbeat silence only (issue 24, the kill matrix's STOP cells)."""

    def __init__(self, children: list[Child], out, on_frozen=None):
        self.children = children
        self.out = out
        self.on_frozen = on_frozen
        self._since: dict[str, float] = {}
        self._told: dict[str, float] = {}
        self._next_check = 0.0

    def check(self, now: float) -> None:
        if now < self._next_check:
            return
        self._next_check = now + 0.05
        for c in self.children:
            if c.frozen():
                since = self._since.setdefault(c.name, now)
                if c.name not in self._told and now - since >= FROZEN_REPORT_S:
                    self._told[c.name] = since
                    self.out(f"[sitl] {c.name} frozen (pid {c.pid}): stopped by a signal")
                    if self.on_frozen is not None:
                        self.on_frozen(c, f"{c.name.capitalize()} frozen: stopped by a signal", True)
            elif c.name in self._since:
                since = self._since.pop(c.name)
                if self._told.pop(c.name, None) is not None:
                    text = f"{c.name.capitalize()} running again after {now - since:.1f} s"
                    self.out(f"[sitl] {text[0].lower()}{text[1:]}")
                    if self.on_frozen is not None:
                        self.on_frozen(c, text, False)


def supervise(children: list[Child], grace: float, out, on_lost=None, on_frozen=None) -> int:
    """Wait for the first exit, give the others `grace` s, stop them; return the exit status.
    `on_lost(child, text)`: called at once (before the grace) when the first to exit failed.
    `on_frozen(child, text, frozen)`: called when a child was stopped by a signal for
    FROZEN_REPORT_S, and again when it runs again (`FreezeWatch`)."""
    interrupted = []
    watch = FreezeWatch(children, out, on_frozen)

    def on_signal(signum, _frame):
        interrupted.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    t_start = time.monotonic()
    try:
        first = None
        while first is None and not interrupted:
            for c in children:
                if c.poll() is not None:
                    first = c
                    break
            else:
                watch.check(time.monotonic())
                time.sleep(0.02)
        if interrupted:
            name = signal.Signals(interrupted[0]).name
            out(f"[sitl] {name}: stopping {', '.join(c.name for c in children)}")
            stop_all(children, grace)
        else:
            others = [c for c in children if c is not first]
            if first.proc.returncode != 0:
                how = f"{describe_exit(first.proc.returncode)} after {first.exited_at - t_start:.1f} s"
                out(f"[sitl] {first.name} lost: it {how}; giving {', '.join(c.name for c in others)} "
                    f"{grace:g} s to stop")
                if on_lost is not None:
                    on_lost(first, f"{first.name.capitalize()} lost: {describe_exit(first.proc.returncode)}")
            deadline = time.monotonic() + grace + max((c.linger for c in others), default=0.0)
            while time.monotonic() < deadline and any(c.poll() is None for c in others) and not interrupted:
                time.sleep(0.02)
            running = [c for c in others if c.poll() is None]
            for c in running:
                out(f"[sitl] stopping {c.name} (pid {c.pid})")
            stop_all(running, grace)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        stop_all(children, grace)
        for c in children:
            c.finish_output()
    if interrupted:
        out(f"[sitl] interrupted; {'; '.join(f'{c.name} {describe_exit(c.proc.returncode)}' for c in children)}")
        return EXIT_INTERRUPTED
    order = sorted(children, key=lambda c: c.exited_at)
    failed = [c for c in order if c.proc.returncode != 0]
    if not failed:
        out("[sitl] flight complete: " + "; ".join(f"{c.name} {describe_exit(0)}" for c in children))
        return EXIT_OK
    culprit = failed[0]
    rest = "; ".join(f"{c.name} then {describe_exit(c.proc.returncode)}" for c in order if c is not culprit)
    out(f"[sitl] FAILED: {culprit.name} {describe_exit(culprit.proc.returncode)}"
        + (f" after {culprit.exited_at - t_start:.1f} s" if culprit.exited_at else "") + (f"; {rest}" if rest else ""))
    return EXIT_FAILED


# --------------------------------------------------------------------------- command line

def build_parser() -> argparse.ArgumentParser:
    from autopilot.shells.fc_args import add_fc_arguments
    from sitl.plant_args import add_plant_arguments

    p = cli.ArgumentParser(prog="sitl", description="The split SITL: plant and autopilot as two "
                                "processes over Zenoh.")
    sub = p.add_subparsers(dest="command", required=True)
    up = sub.add_parser("up", help="start the plant and the autopilot (lockstep paced to 1x unless --speed, "
                        "--lockstep or --realtime)",
                        description="Start `sitl plant` and `autopilot`; stop both when either exits or on Ctrl-C.")
    up.add_argument("--scenario", default=None,
                    help="fly this scenario (name or file) and exit; default: vehicle mode (MAVLink)")
    up.add_argument("--no-fault", action="store_true", help="fly the scenario without its actuator fault")
    add_plant_arguments(up)
    add_fc_arguments(up)
    up.add_argument("--wait-report", type=cli.number(0.1, 3600, unit="s"), default=3.0, metavar="S",
                    help="the processes say what they wait for every S wall seconds (default 3)")
    pin = up.add_mutually_exclusive_group()
    pin.add_argument("--pin", dest="pin", action="store_true", default=None,
                     help="run both processes on one CPU (default in lockstep; see `sitl --help`)")
    pin.add_argument("--no-pin", dest="pin", action="store_false", help="leave the processes to the scheduler")
    up.add_argument("--cpu", type=cli.cpu, default=None,
                    help="the CPU to pin both to (implies --pin; default: the last one)")
    up.add_argument("--realtime", action="store_true",
                    help="vehicle mode: real time (the plant at most --max-lag ahead of the autopilot's "
                         "answers, else its clock stretches) instead of the default lockstep paced to 1x "
                         "(as PX4 SITL); commands later than the delay margin (default tuning QP_TUNING=3 on "
                         "the gyro-filtered angles of QP_ATT_SRC=1: 30 ms flown for both inner loops (linear "
                         "margin LMI 32 ms, EKF-LQR 30), certified per constant delay for yaw rates up to pi "
                         "rad/s, the paper's full fault at 24-25 deg; QP_TUNING=1 on the measured angles: 25 ms "
                         "for both, LMI certified for 0..20 ms; QP_TUNING=2: 30 ms for both, certified per "
                         "constant delay; paper's tuning QP_TUNING=0: 17 ms LMI, 12 ms EKF-LQR) make the "
                         "vehicle oscillate or flip")
    up.add_argument("--grace", type=cli.number(0.1, 60, unit="s"), default=2.0, metavar="S",
                    help="seconds the survivor gets to stop by itself, and between stop signals (default 2)")
    g = up.add_argument_group("zenoh")
    g.add_argument("--vehicle", default="quad0", type=cli.vehicle_name,
                   help="vehicle name: keys under quadpilot/<vehicle>/")
    g.add_argument("--port", type=cli.integer(1, 65534), default=transport.DEFAULT_PORT,
                   help="base port: the plant on a unix socket named after it (the autopilot's link) and on TCP "
                        f"loopback port, the autopilot on TCP port+1 (observers) (default {transport.DEFAULT_PORT})")
    g.add_argument("--secure", action="store_true",
                   help="Zenoh with user/password logins and TLS (quadwire/zenoh/secure.json5): fresh passwords, "
                        "CA and certificate in a private temporary directory, one login per process and one "
                        "for observers (its config path is printed; the directory is deleted at exit)")
    g.add_argument("--zenoh-config", default=None, metavar="FILE", type=transport.zenoh_config_file,
                   help="a Zenoh JSON5 config file of your own, passed to both processes")
    sub.add_parser("plant", help="run the plant alone (see `sitl plant --help`)", add_help=False)
    p.epilog = PINNING
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    up.epilog = PINNING
    up.formatter_class = argparse.RawDescriptionHelpFormatter
    return p


def world_config(args) -> PlantConfig:
    """The vehicle plant's configuration of `sitl up`'s options: the world options, with the
    SIM_* parameters of ``--params`` / ``--param`` (ArduPilot's names) under them
    (`quadwire.plant_options.config_from_args`). Raises PlantConfigError or ValueError."""
    from autopilot.parameters import registry_from_args

    params = registry_from_args(args.params, args.param, lambda _line: None)
    sim = {n: params[n] for n in (*SIM_PARAMETERS, *SIM_START_PARAMETERS) if params[n] != params.spec(n).default}
    return config_from_args(args, sim_parameters=sim)


def child_commands(args) -> tuple[list[str], list[str], int | None]:
    """argv of the plant and of the autopilot for `sitl up`, and the CPU they share (or None)."""
    if args.scenario is None and args.speed is None and not args.lockstep and not getattr(args, "realtime", False):
        args.speed = 1.0  # vehicle mode: lockstep paced to 1x by default (issue 10)
    lockstep = args.lockstep or args.speed is not None
    pin = args.pin if args.pin is not None else (
        args.cpu is not None or (lockstep and len(transport.allowed_cpus()) >= 2))
    cpu = (args.cpu if args.cpu is not None else transport.default_cpu()) if pin else None
    common = (["--scenario", args.scenario] if args.scenario is not None else []) + [
        "--vehicle", args.vehicle, "--port", str(args.port), "--wait-report", str(args.wait_report)]
    if args.zenoh_config:
        common += ["--zenoh-config", args.zenoh_config]
    if cpu is not None:
        common += ["--cpu", str(cpu)]
    # A paper flight composes plant and controller from one file: its processes are the
    # paper flight's host's (gcs_tools.split_paper_flight); the vehicle mode's are the shells themselves.
    if args.scenario is not None:
        plant_cmd = [sys.executable, "-m", "gcs_tools.split_paper_flight", "plant"]
        fc_cmd = [sys.executable, "-m", "gcs_tools.split_paper_flight", "autopilot"]
    else:
        plant_cmd = [sys.executable, "-m", "sitl.plant_process"]
        fc_cmd = [sys.executable, "-m", "autopilot.shells.fc_process"]
    plant = plant_cmd + common + [
        "--seed", str(args.seed), "--hold-time", str(args.hold_time), "--max-lag", str(args.max_lag),
        "--retransmit", str(args.retransmit), "--truth-every", str(args.truth_every)]
    if args.duration is not None:
        plant += ["--duration", str(args.duration)]
    if args.no_fault:
        plant.append("--no-fault")
    if args.scenario is None:  # the vehicle's plant: its whole configuration, checked here once
        plant += ["--plant-config", world_config(args).to_json()]
    if getattr(args, "no_sensors", False) and args.scenario is None:
        plant.append("--no-sensors")
    if args.speed is not None:
        plant += ["--speed", str(args.speed)]
    elif args.lockstep:
        plant.append("--lockstep")
    if args.await_truth:
        plant.append("--await-truth")
    if args.log:
        plant += ["--log", args.log]
    fc = fc_cmd + common + [
        "--sample-timeout", str(args.sample_timeout)]
    if args.controller is not None:
        fc += ["--controller", args.controller]
    if args.scenario is None:
        fc += mavlink_argv(args)
    return plant, fc, cpu


def _line_printer():
    """A print for whole lines from several threads (one write per line, under a lock)."""
    lock = threading.Lock()

    def out(line: str) -> None:
        with lock:
            sys.stdout.write(line + "\n")
            sys.stdout.flush()

    return out


def _secure(args, plant_argv: list, fc_argv: list, out) -> str:
    """`--secure`: credentials, certificates and per-process configs in a new private directory,
    the processes on `tls/` locators with them; returns the directory."""
    import tempfile

    _remove_stale_secure_dirs(tempfile.gettempdir())
    directory = tempfile.mkdtemp(prefix=SECURE_PREFIX)
    with open(os.path.join(directory, "launcher.pid"), "w") as f:
        f.write(f"{os.getpid()} {_start_time(os.getpid())}\n")
    confs = transport.make_secure_files(directory)
    host, p = transport.DEFAULT_HOST, args.port
    plant_argv += ["--zenoh-config", confs["plant"], "--listen", f"tls/{host}:{p}"]
    fc_argv += ["--zenoh-config", confs["autopilot"], "--listen", f"tls/{host}:{p + 1}", "--connect", f"tls/{host}:{p}"]
    out(f"[sitl] secure: Zenoh logins and TLS on tls/{host}:{p} and :{p + 1}; observers use {confs['observer']} "
        f"(deleted at exit)")
    return directory


SECURE_PREFIX = "quadpilot-zenoh-"


def _start_time(pid: int) -> str:
    """A process's start time (clock ticks since boot, /proc/<pid>/stat field 22): with the pid,
    it names one process (a pid is reused, the pair is not). '' if there is no such process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[19]
    except (OSError, IndexError):
        return ""


def _remove_stale_secure_dirs(tmp: str) -> None:
    """`--secure` directories (credentials, TLS keys) of launchers that no longer run (a SIGKILL
    skips their cleanup): deleted by the next `--secure` start. Only this user's, only those
    whose launcher.pid names a process that is gone."""
    import shutil

    for name in os.listdir(tmp):
        d = os.path.join(tmp, name)
        if not name.startswith(SECURE_PREFIX) or not os.path.isdir(d) or os.stat(d).st_uid != os.getuid():
            continue
        try:
            with open(os.path.join(d, "launcher.pid")) as f:
                pid, started = f.read().split()
        except (OSError, ValueError):
            continue
        if _start_time(int(pid)) != started:
            shutil.rmtree(d, ignore_errors=True)


def _bus_key(plant_argv: list, fc_argv: list, out) -> int:
    """The run key (`quadwire.mac`): 128 random bits in a file no other user can read, kept by an
    open descriptor of this launcher and unlinked at once; both processes (`--bus-key`) and
    the tools that publish on the bus as a legitimate party read it through
    ``/proc/<launcher pid>/fd/<fd>`` (printed). Returns the descriptor (closed at exit).

    Why a file and not the environment or argv: argv is world-readable (/proc/<pid>/cmdline);
    the environment is inherited by everything the processes start and is not something a
    separate tool can be pointed at. Why unlinked: a key in a named file outlives a SIGKILLed
    launcher (no ``finally`` runs); an unlinked file lives exactly as long as a descriptor to
    it, so the key dies with the launcher however it ends, with nothing for a next start to
    clean up. /proc/<pid>/fd is open to the launcher's own user only (ptrace access rules)."""
    import shutil
    import tempfile

    directory = tempfile.mkdtemp(prefix="quadpilot-run-")
    try:
        _key, named = transport.write_bus_key(directory)
        fd = os.open(named, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    finally:
        shutil.rmtree(directory, ignore_errors=True)
    path = f"/proc/{os.getpid()}/fd/{fd}"
    plant_argv += ["--bus-key", path]
    fc_argv += ["--bus-key", path]
    out(f"[sitl] bus key: {path} (messages signed and checked; tools that publish read it; gone with this launcher)")
    return fd


def up(args, out=None) -> int:
    out = out or _line_printer()
    plant_argv, fc_argv, cpu = child_commands(args)
    secure_dir = None
    key_fd = _bus_key(plant_argv, fc_argv, out)
    if getattr(args, "secure", False):
        try:
            secure_dir = _secure(args, plant_argv, fc_argv, out)
        except OSError as e:
            out_err(f"sitl up: error: --secure: {e}")
            return EXIT_USAGE
    try:
        return _up(args, out, plant_argv, fc_argv, cpu)
    finally:
        import shutil
        os.close(key_fd)
        if secure_dir is not None:
            shutil.rmtree(secure_dir, ignore_errors=True)
        if not args.zenoh_config and secure_dir is None:
            # a plant that exits closes its socket; one that was killed leaves it behind
            transport.remove_stale_socket(transport.plant_socket(args.port))


ONE_THREAD = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
"""Thread-pool sizes `sitl up` sets to 1 in its processes unless the user set them: the 1 kHz
processes do small matrices only, and the pools (numpy's and scipy's OpenBLAS, a thread a core
each) were idle threads beside them; the test suite's vehicles run so too (tests/conftest.py)."""


def child_env(environ) -> dict:
    """The environment of `sitl up`'s processes: `environ`, unbuffered output, `ONE_THREAD`
    (read before numpy is imported; an explicit setting is kept)."""
    env = dict(environ, PYTHONUNBUFFERED="1")
    for var in ONE_THREAD:
        env.setdefault(var, "1")
    return env


def _up(args, out, plant_argv, fc_argv, cpu) -> int:
    env = child_env(os.environ)
    lockstep = args.lockstep or args.speed is not None
    clock = ("lockstep, as fast as possible" if args.speed is None else f"lockstep at {args.speed:g}x") \
        if lockstep else "real time"
    what = f"scenario {args.scenario}" if args.scenario is not None else \
        f"vehicle mode (MAVLink: gcs {args.gcs or 'off'}, api {args.api or 'off'}" + \
        (f", tcp {args.bind}:{args.tcp}" if args.tcp is not None else "") + ")"
    link = "" if args.zenoh_config or getattr(args, "secure", False) else \
        f" (link {transport.fc_endpoints(args.port).connect[0]})"
    out(f"[sitl] {clock}; {what}, controller {args.controller or 'default'}; vehicle {args.vehicle}, "
        f"port {args.port}{link}; " + (f"both pinned to CPU {cpu}" if cpu is not None else "not pinned"))
    children = []
    try:
        # Spawn both before any thread starts (preexec_fn and threads do not mix).
        children.append(Child("plant", plant_argv, out, env))
        children.append(Child("autopilot", fc_argv, out, env))
    except BaseException:
        for c in children:
            c.stop(0.5)
        raise
    on_lost = on_frozen = None
    if args.scenario is None:
        children[1].linger, on_lost, on_frozen = _vehicle_supervision(args, out)
    for c in children:
        c.start_forwarding()
    out(f"[sitl] plant pid {children[0].pid}, autopilot pid {children[1].pid}")
    return supervise(children, args.grace, out, on_lost, on_frozen)


def _vehicle_supervision(args, out):
    """Vehicle mode: the autopilot's linger (`PLANT_LOST_LINGER`: the survivor's grace grows by
    it) and `on_lost`, `on_frozen` for `supervise`. Nothing heavy: the launcher runs beside both
    processes while they start (issue 23 item 4; the vehicle shell's import for the constant
    was 0.5-0.6 s of numba and scipy beside the autopilot's own start)."""
    return (PLANT_LOST_LINGER, *_tell_ground_stations(args, out))


def _tell_ground_stations(args, out):
    """Vehicle mode: `on_lost` and `on_frozen` for `supervise`. A dead or stopped autopilot
    cannot say why its heartbeat stopped (a plant's death or hold it reports itself,
    `PLANT_LOST_LINGER`), so the launcher sends a STATUSTEXT in its name (its system id,
    component 1; signed with ``--signing-key`` if given) to the GCS and API link targets:
    what a GCS saw was heartbeat silence only, "link lost" seconds later. pymavlink is imported
    when there is something to tell, not while the vehicle starts."""
    from autopilot import parameters as P

    sysid = next((int(float(p.partition("=")[2])) for p in reversed(args.param)
                  if p.partition("=")[0].strip() == P.MAV_SYS_ID), 1)
    targets = [parse_udp_target(t) for t in (args.gcs, args.api) if t]

    def tell(text, emergency: bool):
        import socket

        from autopilot.mavlink.dialect import mavlink2, statustext
        from autopilot.shells.mavlink_endpoint import read_signing_key

        severity = mavlink2.MAV_SEVERITY_EMERGENCY if emergency else mavlink2.MAV_SEVERITY_NOTICE
        mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        if args.signing_key:
            mav.signing.secret_key = read_signing_key(args.signing_key)
            mav.signing.link_id = 0
            mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
            mav.signing.sign_outgoing = True
        frame = statustext(severity, text[:50]).pack(mav)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            for target in targets:
                try:
                    sock.sendto(frame, target)
                except OSError as e:
                    out(f"[sitl] could not tell {target[0]}:{target[1]} ({e.strerror})")
        out(f"[sitl] told the ground stations: {text!r}")

    def on_lost(child, text):
        if child.name != "autopilot" or not targets or child.proc.returncode == EXIT_INTERRUPTED:
            return  # interrupted, it said "Autopilot stopped" itself
        tell(text, True)

    def on_frozen(child, text, frozen):
        if child.name != "autopilot" or not targets:
            return  # a held plant the autopilot reports itself ("Simulation on hold")
        tell(text, frozen)

    return on_lost, on_frozen


def _ports_in_use(args) -> str | None:
    """Why the loopback ports of `--port` or the plant's socket named after it cannot be
    listened on (another `sitl up` holds them), or None: checked before anything starts, so a
    second run on the same port is one line. A socket a killed plant left is not in use."""
    if args.zenoh_config:
        return None  # the user's config decides the endpoints
    import socket
    for p in (args.port, args.port + 1):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as Zenoh's listener does
            try:
                s.bind((transport.DEFAULT_HOST, p))
            except OSError as e:
                return (f"--port {args.port}: {transport.DEFAULT_HOST}:{p} is in use ({e.strerror}); another "
                        "sitl up on this port? choose another --port")
    transport.remove_stale_sockets(args.port)
    path = transport.plant_socket(args.port)
    if transport.socket_in_use(path):
        return (f"--port {args.port}: the plant socket {path} is in use; another sitl up on this port? "
                "choose another --port")
    return None


def out_err(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["plant"]:
        from sitl.plant_process import main as plant_main
        return plant_main(argv[1:])
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:
        return EXIT_USAGE if e.code else EXIT_OK
    if args.command == "up":
        if args.secure and args.zenoh_config:
            out_err("sitl up: error: argument --secure: not allowed with --zenoh-config (it writes its own)")
            return EXIT_USAGE
        busy = _ports_in_use(args)
        if busy:
            out_err(f"sitl up: error: {busy}")
            return EXIT_USAGE
        if args.scenario is None:  # the autopilot's parameters, checked before anything starts
            from autopilot.parameters import registry_from_args
            try:
                registry_from_args(args.params, args.param, lambda line: out_err(f"sitl up: {line}"))
                world_config(args)
            except (ValueError, OSError) as e:
                out_err(f"sitl up: error: {e}")
                return EXIT_USAGE
        return up(args)
    parser.error(f"unknown command {args.command}")
    return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
