"""The autopilot process: the flight controller of `autopilot.control.flight_controller` behind Zenoh.

It answers every sensor sample (`sitl/sample`) with the command of the same step
(`fc/command`). Two modes:

vehicle (the default)
    a MAVLink vehicle (`autopilot.vehicle.vehicle.Vehicle`, the commander) with a `MavlinkEndpoint`
    (UDP to 127.0.0.1:14550 for a GCS and 127.0.0.1:14540 for MAVSDK, loopback by default,
    optionally a TCP server), as `gcs_tools.standalone` hosts them in one process: each sample is
    answered with ``Vehicle.step(sample)``; every ``--poll-ms`` of simulation time (10 ms),
    at the step boundary before the sample of that time is stepped, incoming MAVLink is
    applied, the replies and due telemetry go out, and the vehicle's fault requests go to
    the plant as FAULT messages (`sitl/fault`) at the simulation time they name. In lockstep
    the vehicle therefore answers in simulation time, paused when the plant pauses.
paper flight (`serve_controller`, from `gcs_tools.split_paper_flight`)
    a paper flight's controller: the inner loop on every sample, the outer loops on
    every 10th, exactly as the in-process runner does, so a lockstep run reproduces it to
    the bit.

The shells are `autopilot.shells.fc_shell.FcShell` (a bare controller) and
`autopilot.shells.vehicle_shell.VehicleShell` (the vehicle); this module is the process around
them: the command line, the Zenoh session, the vehicle's assembly.

The vehicle's links heartbeat from the start (`BootHeartbeat`): building the vehicle is most of
this process's start (numba's first use, the kernels from its cache, the estimators and loops:
2-4 s of wall time on 2 cores beside the starting plant), so the modules that need numba are
imported after the MAVLink endpoint is open and heartbeating system_status BOOT (issue 23 item 4).

Exit status: 0 the plant finished the flight, 3 plant lost (failsafe), 130 interrupted
(SIGINT/SIGTERM, or the plant was), 2 usage, 1 error.
"""
from __future__ import annotations

import argparse
import sys
import threading
import time

from autopilot import parameters as P
from autopilot.shells.fc_args import (  # noqa: F401  (CONTROLLERS, mavlink_argv: re-exported)
    CONTROLLERS,
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    add_fc_arguments,
    mavlink_argv,
)
from quadwire import cli, transport
from quadwire.transport import Interrupted


class UsageError(ValueError):
    """A bad command-line value (exit 2)."""


def warm_up(make_controller, Ts: float = 1e-3) -> None:
    """Step a throwaway controller, so that loading the compiled kernels (a few hundred ms)
    does not fall inside the flight."""
    import numpy as np

    from quadwire import wire

    twin = make_controller()
    sample = np.zeros(wire.N_SENSOR)
    for k in range(2 * twin.outer_every):
        sample[0] = k * Ts
        twin.step(sample)


# --------------------------------------------------------------------------- command line

def build_parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(prog="autopilot", description="The autopilot half of the split SITL: "
                                "answers each sensor sample with an actuator command over Zenoh.")
    add_fc_arguments(p)
    p.add_argument("--wait-report", type=cli.number(0.1, 3600, unit="s"), default=3.0, metavar="S",
                   help="say it waits every S wall seconds (default 3)")
    p.add_argument("--cpu", type=cli.cpu, default=None, help="pin this process to one CPU")
    transport.add_zenoh_arguments(p)
    return p


BOOT_LINKS = ("gcs", "tcp")
"""The links `BootHeartbeat` beats on: the ground stations'. Not the API link (MAVSDK's) nor the
payload link: MAVSDK takes any HEARTBEAT as the system connected, and PX4's MAVSDK tests then
upload a mission or set a parameter at once, unanswered while the vehicle is built (2-8 s of
wall time with the load; session 23's run timed out on 5 of 11 cases). PX4 heartbeats there only
once its mavlink module answers; so does this vehicle."""


class BootHeartbeat:
    """HEARTBEAT on the ground stations' links of `endpoint` (BOOT_LINKS) once a second, from a
    thread, while the vehicle is built (`stop` ends it): system_status BOOT, disarmed, a PX4
    quadrotor in the vehicle's first mode (AUTO.LOITER), as PX4 and ArduPilot heartbeat while
    they initialise. Nothing else is sent, nothing read: what a ground station sends meanwhile
    waits in the sockets and is answered when the vehicle runs (commands refused
    TEMPORARILY_REJECTED until its plant runs: `VehicleShell`); the warm-up flight flies meanwhile."""

    def __init__(self, endpoint, period: float = 1.0):
        from autopilot.mavlink.dialect import Mode, heartbeat_message, mavlink2

        self._endpoint, self._period = endpoint, period
        self._links = [i for i, c in enumerate(endpoint.configs) if c.name in BOOT_LINKS]
        self._beat = heartbeat_message(Mode.LOITER, False, mavlink2.MAV_STATE_BOOT)
        self._stop = threading.Event()
        self.sent = 0
        self._thread = threading.Thread(target=self._run, name="boot-heartbeat", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            for link in self._links:
                self._endpoint.send(link, self._beat)
            self.sent += 1
            if self._stop.wait(self._period):
                return

    def stop(self) -> None:
        """End the heartbeats (the vehicle's own follow); the endpoint is the caller's again."""
        self._stop.set()
        self._thread.join()


def _vehicle(args):
    """(Vehicle, MavlinkEndpoint, FlightLogger or None, description) from the command line, as
    `gcs_tools.standalone` builds them; the endpoint heartbeats (`BootHeartbeat`) while the
    vehicle's modules are imported and the vehicle is built."""
    from autopilot.parameters import registry_from_args
    from autopilot.shells.mavlink_endpoint import MavlinkEndpoint, links_from_args, read_signing_key

    try:
        params = registry_from_args(args.params, args.param,
                                    lambda line: print(f"autopilot: {line}", file=sys.stderr, flush=True))
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.controller:
        params.set(P.QP_CTRL, 0 if args.controller == "lmi" else 1)
    links = links_from_args(args)
    try:
        key = read_signing_key(args.signing_key) if args.signing_key else None
    except (OSError, ValueError) as e:
        raise UsageError(f"--signing-key: {e}") from None
    from autopilot.mavlink.dialect import mavlink2

    # the vehicle's ids (`Vehicle.sysid`, `Vehicle.compid`), before it exists
    endpoint = MavlinkEndpoint(links, sysid=params.get_int(P.MAV_SYS_ID), compid=mavlink2.MAV_COMP_ID_AUTOPILOT1,
                               signing_key=key)
    booting = BootHeartbeat(endpoint)
    try:
        from autopilot.logs.log_store import DirectoryLogStore, attach_flight_logs
        from autopilot.vehicle.vehicle import Vehicle

        # Capabilities follow the plant's rotor limits, read from its handshake (VehicleShell).
        vehicle = Vehicle(params)
        _warm_up_vehicle(vehicle.params)
    finally:
        booting.stop()
    assert (vehicle.sysid, vehicle.compid) == (endpoint.sysid, endpoint.compid)
    kind = "lmi" if params.get_int(P.QP_CTRL) == 0 else "ekf_lqr"
    boot = time.time()
    log_dir = getattr(args, "log_dir", "")
    vehicle.attach_shell(unix_time=boot, links=range(len(links)),  # SYSTEM_TIME, per-link rates, logs
                         log_store=DirectoryLogStore(log_dir) if log_dir else None,
                         onboard_links=[i for i, c in enumerate(links) if c.name == "api"])
    logger = attach_flight_logs(vehicle, endpoint, log_dir, boot, truth_in_rows=False) if log_dir else None
    names = ", ".join(f"{c.name} {c.kind} " + (f"-> {c.remote[0]}:{c.remote[1]}" if c.kind == "udp"
                                               else f"on {c.local[0]}:{c.local[1]}") for c in links)
    text = (f"vehicle mode, sysid {vehicle.sysid}, controller {kind}, MAVLink links: {names or 'none'}"
            + (", MAVLink 2 signing on" if key is not None else "") + f", logs: {log_dir or 'off'}")
    if vehicle.controller_error:
        text += f"; warning: {vehicle.controller_error} (arming will be refused)"
    return vehicle, endpoint, logger, text


def _warm_up_vehicle(params) -> None:
    """Fly a twin of the vehicle for a moment once it is built, while the ground stations' links
    heartbeat BOOT (`vehicle_warm_up`): the compiled kernels and first-use paths of arming,
    take-off, logging and landing load now, not inside the first boundaries of a real-time
    flight, where the plant cuts the thrust of an autopilot silent for 0.1 s. Before the links
    are served: flown at the plant's handshake (until session 23) it held every answer for 0.7-2 s
    after the vehicle's first HEARTBEAT on the API link, where MAVSDK's clients send at once
    (`BOOT_LINKS`); now it also overlaps the plant's own start."""
    from autopilot.shells.vehicle_warm_up import warm_up_vehicle

    try:
        warm_up_vehicle(params)
    except Exception as e:  # noqa: BLE001 - a warm-up never stops the vehicle; it reports its own errors
        print(f"autopilot: warning: the warm-up flight failed ({type(e).__name__}: {e}); "
              "the first boundaries may be slow", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    """`autopilot`: the MAVLink vehicle answering the plant over Zenoh."""
    args = build_parser().parse_args(argv)
    try:
        vehicle, endpoint, logger, what = _vehicle(args)
    except UsageError as e:
        print(f"autopilot: {e}", file=sys.stderr, flush=True)
        return EXIT_USAGE
    except KeyboardInterrupt:  # SIGINT while booting (`sitl up` stopped at the first HEARTBEAT)
        print("autopilot: interrupted (SIGINT) while the vehicle was being built", flush=True)
        return EXIT_INTERRUPTED

    def make_shell(session, keys):
        from autopilot.shells.vehicle_shell import VehicleShell

        return VehicleShell(session, keys, vehicle, endpoint, poll_ms=args.poll_ms, logger=logger,
                            sample_timeout=args.sample_timeout, wait_report=args.wait_report)
    try:
        return serve(args, make_shell, what)
    finally:
        if logger is not None:
            logger.close()  # an armed flight's pending block and frames (disarm closes it otherwise)
            logger.files.wait()  # the writer threads' last bytes reach the disk
        endpoint.close()
        st = endpoint.stats
        print(f"autopilot: MAVLink received {st.received}, sent {st.sent}, bad {st.bad_packets}, "
              f"mavlink1 received {st.mavlink1_received} dropped {st.mavlink1_dropped}, "
              f"unsigned refused {st.unsigned_refused}, bad signature {st.bad_signature}", flush=True)


def serve_controller(args, make_controller, what: str) -> int:
    """Fly a bare `FlightController` against the plant: ``make_controller()`` builds it (a
    paper flight's, built by its host `gcs_tools.split_paper_flight`)."""
    from autopilot.shells.fc_shell import FcShell

    controller = make_controller()
    warm_up(make_controller)

    def make_shell(session, keys):
        return FcShell(session, keys, controller, sample_timeout=args.sample_timeout,
                       wait_report=args.wait_report)
    return serve(args, make_shell, what)


def serve(args, make_shell, what: str) -> int:
    """Open the Zenoh session of `args`, build the shell (``make_shell(session, keys)``) and
    run it until the flight ends."""
    from autopilot.shells.vehicle_shell import VehicleShell
    from quadwire import wire

    if args.cpu is not None:
        transport.pin_to_cpu(args.cpu)
    transport.use_one_zenoh_thread()
    keys = wire.Keys(args.vehicle)
    bus_key = transport.bus_key_from_args(args, "autopilot")
    endpoints = transport.endpoints_from_args(args, transport.fc_endpoints(args.port))
    conf = transport.make_config(endpoints, args.zenoh_config)
    transport.raise_on_interrupt()
    try:
        with transport.shell_session(conf, "autopilot") as session:
            shell = make_shell(session, keys)
            shell.key = bus_key
            print(f"autopilot: {what}, vehicle {args.vehicle}, "
                  f"connecting to {', '.join(endpoints.connect) or '(config file)'}, "
                  + ("messages signed and checked (run key)" if bus_key.authenticated else "bus UNAUTHENTICATED")
                  + (f", pinned to CPU {args.cpu}" if args.cpu is not None else ""), flush=True)
            try:
                return shell.run()
            finally:
                shell.close()
                if isinstance(shell, VehicleShell):
                    print(f"autopilot: {shell._status_text()}", flush=True)
    except Interrupted as e:
        print(f"autopilot: interrupted ({e}) before the flight", flush=True)
        return EXIT_INTERRUPTED
    except transport.SessionError as e:
        print(f"autopilot: error: {e}", file=sys.stderr, flush=True)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
