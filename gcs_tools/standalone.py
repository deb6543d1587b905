"""In-process SITL: plant + ground + MAVLink vehicle + endpoint in one process, no Zenoh.

``python -m gcs_tools.standalone`` runs the vehicle like PX4 SITL does (GCS link to
127.0.0.1:14550, API link to 127.0.0.1:14540), paced to ``--speed`` on the wall clock
(1.0 = real time). Incoming MAVLink is applied at step boundaries, every ``--poll-ms`` of
simulation time (10 ms: the outer-loop period).

:class:`Simulation` is the socket-free part (plant, ground, vehicle stepped together) that
tests and scenario tools drive directly; :class:`StandaloneServer` adds the endpoint and the
pacing. Both keep the :class:`~autopilot.vehicle.vehicle.Vehicle` usable from any other loop (the
flight-controller process hosts the same object).
"""
from __future__ import annotations

import math
import signal
import sys
import time

import numpy as np

from autopilot import parameters as P
from autopilot.logs.log_store import DirectoryLogStore, attach_flight_logs
from autopilot.parameters import ParameterRegistry, registry_from_args
from autopilot.shells.mavlink_endpoint import (
    MESSAGES_PER_BOUNDARY,
    MavlinkEndpoint,
    add_link_arguments,
    links_from_args,
    read_signing_key,
)
from autopilot.vehicle.failsafes import SHELL_ALERT_S
from autopilot.vehicle.vehicle import Vehicle
from gcs_tools import vehicle_loop
from gcs_tools.simulate import Runner
from quadwire import cli
from quadwire.plant_config import PlantConfig, PlantConfigError, vehicle_config
from quadwire.plant_options import add_world_arguments, config_from_args, with_sim_parameters
from sitl.plant import VEHICLE_OMEGA_MAX, Plant, vehicle_plant
from sitl.sensors import SensorModel, vehicle_sensors

__all__ = ["Simulation", "StandaloneServer", "main"]

DEFAULT_OMEGA_MAX = VEHICLE_OMEGA_MAX
"""Rotor speed limit of MAVLink flights [rad/s] (`sitl.plant.VEHICLE_OMEGA_MAX`)."""


class Simulation:
    """Plant, ground contact and vehicle stepped together at Ts (no transport, no clock), by the
    in-process runner (`gcs_tools.simulate.Runner`, with ground contact).

    Parameters
    ----------
    vehicle : Vehicle
    plant : Plant
    """

    def __init__(self, vehicle: Vehicle, plant: Plant, sensors: SensorModel | None = None):
        self.vehicle = vehicle
        self.plant = plant
        self.sensors = sensors
        """The plant's raw sensors (`sitl.sensors`; None: none), the split plant's model."""
        self._last = [0.0, 0.0, 0.0, 0.0]
        """The last finite command the guard saw (flown in place of one that is not finite)."""
        self.held = np.zeros(4)
        """Its array in the fused loop (`gcs_tools.vehicle_loop`), synchronised around each call."""
        self.answer = self._guarded(vehicle.step)
        self.runner = Runner(plant, self.answer, ground=True, sensors=sensors)
        self.sample = self.runner.sample
        self.fused = None
        """The fused loop's parts and entry point for this simulation (`vehicle_loop`), once bound."""
        self.fallback = ""
        """Why the last `run_steps` stepped one step at a time (`vehicle_loop.fallback_reason`; "" fused)."""
        self.invalid_commands = 0
        """Steps whose command was not finite (the last finite one was held), as the split shell."""
        self._invalid_k = -10**9
        self._invalid_pending: int | None = None
        self._alert_until = -math.inf
        self.applied_faults = []
        self.logger = None
        """An `autopilot.logs.logger.FlightLogger` given the 1 kHz rows and the faults while a log is
        open (None: no logs); the shell opens and closes its logs."""
        self._x = np.zeros(len(plant.state))
        self._cmd = None

    @property
    def t(self) -> float:
        """Simulation time of the next step [s]."""
        return self.plant.t

    def _guarded(self, step):
        """``step`` (the vehicle's) with the split shell's guard: a command that is not finite is
        not flown, the last finite one is held, and the vehicle told at the next boundary
        (`report_events`). The finite path is one list, one sum, one test (~0.7 us a step)."""
        isfinite, fsum = math.isfinite, math.fsum

        def answer(sample: np.ndarray) -> np.ndarray:
            command = step(sample)
            values = command.tolist()
            if isfinite(fsum(values)):
                self._last = values
                return command
            return self._invalid(np.array(self._last), self.plant.k)
        return answer

    def _invalid(self, held: np.ndarray, k: int) -> np.ndarray:
        """Count step k's command that was not finite (`held` flown instead)."""
        self.invalid_commands += 1
        if self.invalid_commands == 1 or k - self._invalid_k > 1000:  # once an episode
            self._invalid_pending = k
        self._invalid_k = k
        return held

    def report_events(self, t_wall: float) -> None:
        """Tell the vehicle what this host saw since the last boundary (`Vehicle.report`): the
        failsafe room decides; the alert (CRITICAL, control unhealthy) lasts SHELL_ALERT_S of wall time."""
        if self._invalid_pending is not None:
            k, self._invalid_pending = self._invalid_pending, None
            self.vehicle.report("output_invalid", k * self.plant.config.Ts, t_wall)
            self.vehicle.commander.shell_alert = True
            self._alert_until = t_wall + SHELL_ALERT_S
        elif self._alert_until < t_wall and self._alert_until > -math.inf:
            self._alert_until = -math.inf
            self.vehicle.commander.shell_alert = False

    def run_steps(self, n: int) -> None:
        """n steps of Ts: measure, vehicle.step, plant.step, ground contact (`Runner.run_steps`);
        with a log open, each step's row goes to the logger after the plant stepped (the
        same arithmetic: logging changes no trajectory). The steps run in one compiled call
        (`gcs_tools.vehicle_loop`, the same kernels in the same order) where it applies, else
        one at a time (`fallback`: why)."""
        self.fallback = vehicle_loop.fallback_reason(self)
        if not self.fallback:
            self._run_fused(n)
            return
        if self.logger is None or self.logger.recorder is None:
            self.runner.run_steps(n)
            return
        plant, x, sample, log = self.plant, self._x, self.sample, self.logger
        state, k0, Ts, rec_step = plant.state, plant.k, plant.config.Ts, log.recorder.step

        def record(_k, _command):
            x[:] = state  # the state of step k, before the command acts
            return 0

        def after(k, command):
            rec_step((k0 + k) * Ts, sample, x, command, plant.wrench, log.setpoints)
        self.runner.run_steps(n, record, after)

    def _run_fused(self, n: int) -> None:
        """n steps of `vehicle_loop.run`; a step whose command was not finite (it flew the held
        one) is counted as the guard counts it."""
        self.held[:] = self._last
        done = 0
        while done < n:
            steps, invalid = vehicle_loop.run(self, n - done)
            done += steps
            if invalid:
                self._invalid(self.held, self.plant.k - 1)
        self._last = self.held.tolist()

    def apply_faults(self) -> None:
        """Forward the vehicle's fault requests to the plant."""
        for req in self.vehicle.take_fault_requests():
            if req.kind == "efficiency":
                self.plant.efficiency[:] = req.efficiency
            elif req.kind == "additive":
                self.plant.set_fault(req.additive)
            elif req.kind == "sensor" and self.sensors is not None:
                self.sensors.inject(*req.sensor, self.plant.k)
            elif req.kind == "gnss_satellites" and self.sensors is not None:
                self.sensors.set_satellites(req.satellites)
            self.applied_faults.append((self.t, req))
            if self.logger is not None:
                self.logger.fault(self.t, req)

    def poll(self, t_wall: float) -> list:
        self.report_events(t_wall)
        if self.sensors is not None and self.plant.k > 0:  # the newest: of the step last measured
            self.vehicle.take_sensors(self.plant.k - 1, self.sensors.raw)
        self.apply_faults()
        self.vehicle.ground_truth(self.t, self.plant.state)   # HIL_STATE_QUATERNION
        out = self.vehicle.poll(self.t, t_wall)
        self.apply_faults()
        return out

    def handle(self, msg, t_wall: float, link: int = 0) -> list:
        replies = self.vehicle.handle(msg, self.t, t_wall, link)
        self.apply_faults()
        return replies


def make_simulation(params: ParameterRegistry | None = None, rotor_limits: bool = True,
                    omega_max: float = DEFAULT_OMEGA_MAX, seed: int = 0, config: PlantConfig | None = None,
                    sensors: bool = True,
                    **plant_config) -> Simulation:
    """A vehicle on the ground at the origin with the plant it can fault.

    The plant's configuration is `config` (it wins over `rotor_limits`, `omega_max` and
    `plant_config`), else `vehicle_config(rotor_limits, omega_max, **plant_config)`; ArduPilot's
    SIM_* parameters set in `params` (e.g. a scenario's ``SIM_WIND_SPD: 5``) override its
    environment. The vehicle's SIM_* parameters then say the plant's world and are read-only:
    the world is fixed when the plant starts (`Vehicle.mirror_world`).

    ``rotor_limits=False`` is the paper's reproduction mode: commands act as given, so the
    paper's large additive faults can be flown, and motor-efficiency faults are UNSUPPORTED.
    `sensors`: the plant's raw sensors (`sitl.sensors.vehicle_sensors`, as `sitl plant` has
    them), which sensor failures act on (UNSUPPORTED without).
    """
    if config is None:
        config = vehicle_config(rotor_limits=rotor_limits, omega_max=omega_max, **plant_config)
    vehicle = Vehicle(params)
    config = with_sim_parameters(config, vehicle.sim_parameters_set())
    rotor_limits = config.rotor_limits
    caps = ("motor_efficiency", "additive") if rotor_limits else ("additive",)
    vehicle.capabilities = frozenset(caps + (("sensors",) if sensors else ()))
    vehicle.rotor_limit = config.omega_max if rotor_limits else math.inf
    vehicle.mirror_world(config)
    plant = vehicle_plant(seed, config)
    model = vehicle_sensors(plant, seed) if sensors else None
    if model is not None:
        model.warm_up()
        vehicle.attitude.attach_imu(model.raw)   # written each step before the answer (Runner)
    return Simulation(vehicle, plant, model)


class StandaloneServer:
    """Simulation + MAVLink endpoint, paced to a speed factor.

    Parameters
    ----------
    sim : Simulation
    endpoint : MavlinkEndpoint
    speed : float
        Simulation seconds per wall-clock second (inf: as fast as possible).
    poll_ms : int
        Simulation time between step boundaries where MAVLink is handled [ms].
    """

    def __init__(self, sim: Simulation, endpoint: MavlinkEndpoint, speed: float = 1.0, poll_ms: int = 10):
        self.sim = sim
        self.endpoint = endpoint
        self.speed = speed
        self.steps_per_poll = max(1, int(round(poll_ms * 1e-3 / sim.plant.config.Ts)))
        self.running = True
        self.late_s = 0.0
        self.boundary_worst_s = 0.0
        """The longest step boundary (MAVLink in, poll, replies out) so far [s, wall]."""

    def run(self, duration: float | None = None) -> None:
        """Run until `duration` [s of simulation time] or stop()."""
        sim, ep = self.sim, self.endpoint
        log = sim.logger
        wall0 = time.monotonic()
        t0 = sim.t
        while self.running and (duration is None or sim.t - t0 < duration):
            sim.run_steps(self.steps_per_poll)
            now = time.monotonic()
            if log is not None:
                log.t_s = sim.t  # the time of this boundary's frames
            for link, msg in ep.poll(MESSAGES_PER_BOUNDARY, MESSAGES_PER_BOUNDARY, t_sim=sim.t):
                for reply in sim.handle(msg, now, link):
                    ep.send(link, reply)
            ep.send_all(sim.poll(now))
            if log is not None:
                log.observe(sim.t, sim.vehicle)  # opens a log on arming, closes it on disarm
            self.boundary_worst_s = max(self.boundary_worst_s, time.monotonic() - now)
            if math.isfinite(self.speed):
                target = wall0 + (sim.t - t0) / self.speed
                delay = target - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                else:
                    self.late_s = -delay

    def stop(self, *_args) -> None:
        self.running = False


def _parse_args(argv=None):
    ap = cli.ArgumentParser(prog="python -m gcs_tools.standalone", description=__doc__.split("\n\n")[0])
    ap.add_argument("--speed", type=cli.number(0, 1000, unit="times real time"), default=None,
                    help="speed factor (1 real time; 0 as fast as possible); default QP_SIM_SPEED")
    ap.add_argument("--controller", choices=("lmi", "ekf_lqr", "ekf-lqr"), default=None,
                    help="inner loop (sets QP_CTRL)")
    add_link_arguments(ap)
    add_world_arguments(ap)
    ap.add_argument("--seed", type=cli.integer(0, 2**32 - 1), default=0, help="sensor-noise seed")
    ap.add_argument("--duration", type=cli.number(0, 1e7, lo_open=True, unit="s"), default=None,
                    help="stop after this much simulation time [s]")
    ap.add_argument("--log-dir", type=cli.log_dir, default="logs", metavar="DIR",
                    help="write a .ulg + .tlog pair per arming into DIR/YYYY-MM-DD/HH_MM_SS.* (UTC) and serve "
                    "DIR over log download and FTP log/ (default logs; none or off: no logs)")
    ap.add_argument("--no-log", dest="log_dir", action="store_const", const="", help="no flight logs (--log-dir off)")
    return ap.parse_args(argv)


def _warm_up(params) -> None:
    """Fly a twin of the vehicle for a moment before serving MAVLink, as the split autopilot does
    at its handshake (`autopilot.shells.vehicle_warm_up`): the kernels and first-use paths of the
    first arming and take-off load now, not inside the boundary that answers the take-off (1.1 s
    with numba's cache warm, 2.8 s on a fresh clone: MAVSDK's take-off timed out)."""
    from autopilot.shells.vehicle_warm_up import warm_up_vehicle

    try:
        warm_up_vehicle(params)
    except Exception as e:  # noqa: BLE001 - a warm-up never stops the vehicle; it reports its own errors
        print(f"standalone: warning: the warm-up flight failed ({type(e).__name__}: {e}); "
              "the first boundaries may be slow", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    args = _parse_args(argv)
    try:
        params = registry_from_args(args.params, args.param, lambda line: print(f"standalone: {line}", file=sys.stderr))
    except ValueError as e:
        print(f"standalone: {e}", file=sys.stderr)
        return 2
    if args.controller:
        params.set(P.QP_CTRL, 0 if args.controller == "lmi" else 1)
    speed = params[P.QP_SIM_SPEED] if args.speed is None else args.speed
    speed = math.inf if speed == 0 else speed
    links = links_from_args(args)
    try:
        config = config_from_args(args)
    except PlantConfigError as e:
        print(f"standalone: {e}", file=sys.stderr)
        return 2
    sim = make_simulation(params, seed=args.seed, config=config)
    _warm_up(sim.vehicle.params)
    try:
        key = read_signing_key(args.signing_key) if args.signing_key else None
    except (OSError, ValueError) as e:
        print(f"standalone: --signing-key: {e}", file=sys.stderr)
        return 2
    endpoint = MavlinkEndpoint(links, sysid=sim.vehicle.sysid, compid=sim.vehicle.compid, signing_key=key)
    boot = time.time()
    sim.vehicle.attach_shell(unix_time=boot, links=range(len(links)),
                             log_store=DirectoryLogStore(args.log_dir) if args.log_dir else None,
                             onboard_links=[i for i, c in enumerate(links) if c.name == "api"])
    if args.log_dir:
        sim.logger = attach_flight_logs(sim.vehicle, endpoint, args.log_dir, boot)
    server = StandaloneServer(sim, endpoint, speed=speed)
    signal.signal(signal.SIGTERM, server.stop)
    signal.signal(signal.SIGINT, server.stop)
    names = ", ".join(f"{c.name} {c.kind} " + (f"-> {c.remote[0]}:{c.remote[1]}" if c.kind == "udp"
                                               else f"on {c.local[0]}:{c.local[1]}") for c in links)
    ctrl = "lmi" if params.get_int(P.QP_CTRL) == 0 else "ekf_lqr"
    print(f"quadpilot standalone: sysid {sim.vehicle.sysid}, controller {ctrl}, speed {speed:g}, "
          f"links: {names}, logs: {args.log_dir or 'off'}", flush=True)
    if sim.vehicle.controller_error:
        print(f"standalone: warning: {sim.vehicle.controller_error} (arming will be refused)", flush=True)
    try:
        server.run(args.duration)
    finally:
        if sim.logger is not None:
            sim.logger.close()  # the pending block and frames of an armed flight
            sim.logger.files.wait()  # the writer threads' last bytes reach the disk
        endpoint.close()
        st = endpoint.stats
        print(f"quadpilot standalone: stopped at t = {sim.t:.3f} s; received {st.received}, sent {st.sent}, "
              f"bad {st.bad_packets}, mavlink1 dropped {st.mavlink1_dropped}, worst boundary "
              f"{server.boundary_worst_s * 1e3:.2f} ms", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
