"""The vehicle: a PX4-like multicopter on MAVLink around the flight controller (pure).

:class:`Vehicle` is a thin façade that wires the parts PX4 also keeps apart:

* :mod:`autopilot.vehicle.commander`: arming with pre-arm checks, flight modes, land detection
  (:mod:`autopilot.vehicle.land_detector`); its failsafes (:mod:`autopilot.vehicle.failsafes`) and the
  MANUAL_CONTROL sticks (:mod:`autopilot.vehicle.manual_control`);
* :mod:`autopilot.vehicle.navigator`: legs (take-off, land, RTL, hold, go to) as the core's Bernstein
  segments (15)-(18) and their heading (:mod:`autopilot.vehicle.heading`); missions
  (:mod:`autopilot.vehicle.mission_sequencer`, the lemniscate (19) as a mission pattern);
* :mod:`autopilot.vehicle.offboard`: SET_POSITION_TARGET_* and SET_ATTITUDE_TARGET targets and their stream;
* :mod:`autopilot.vehicle.follow_target`: AUTO.FOLLOW_TARGET, following FOLLOW_TARGET fixes (the
  commander's part);
* :mod:`autopilot.vehicle.commands`: the command table (command id -> handler);
* :mod:`autopilot.vehicle.messages`: HEARTBEAT, SYS_STATUS, ATTITUDE, GLOBAL_POSITION_INT, ...;
* :mod:`autopilot.vehicle.controller_assembly`: the flight controller the parameters ask for;
* :mod:`autopilot.vehicle.failure_injection`: injected faults, as requests for the plant;
* :mod:`autopilot.vehicle.actuator_outputs`: the output functions, DO_SET_ACTUATOR's actuator set;
* :mod:`autopilot.vehicle.navigation`: the EKF of the raw sensors (`autopilot.estimation`) and
  what the outer loops fly on (QP_NAV_SRC), its validity for the commander;
* :mod:`autopilot.vehicle.vehicle_status`: the state they share (sample, armed, mode, home, ...).

It owns no clock and no socket. The shell calls

* ``step(sample) -> command`` every 1 ms step (the hot path: no allocation, no telemetry);
* ``handle(msg, t_sim, t_wall, link) -> replies`` for each incoming MAVLink message, at step
  boundaries; the replies go back on the link the message came from;
* ``poll(t_sim, t_wall) -> [(link or None, msg)]`` every few ms of simulation time (10 ms is
  the design point): failsafes, navigation, and due telemetry (None: every link);
* ``take_sensors(k, raw)`` with the newest raw sensors at each boundary, before ``poll``;
* ``take_fault_requests()`` to forward injected faults to the plant.

Times: ``t_sim`` is simulation time [s] (the sample clock), ``t_wall`` wall-clock time [s]
(any monotonic origin). Internal timeouts run on simulation time; links to the outside (GCS
heartbeat, offboard stream, mission transfer) count as lost only when their timeout passed on
both clocks.

Frames: the core's (x East, y North, z Up, origin on the ground at the boot home); MAVLink's
NED/FRD only through :mod:`autopilot.frames`. The ground is flat at z = 0. The heading is
commanded: psi_d is an input of the cascade (set-point conversion (10) rotated into it), a
rate- and acceleration-limited reference in the outer step (MPC_YAWRAUTO_MAX / _ACC) from item
yaw, MPC_YAW_MODE, DO_REPOSITION, DO_CONDITION_YAW, offboard yaw / yaw rate and the yaw stick of
MANUAL_CONTROL (POSCTL / ALTCTL).
"""
from __future__ import annotations

import math

import numpy as np

from autopilot import frames
from autopilot import parameters as P
from autopilot.mavlink.dialect import ChunkIds, Mode, expand_statustexts, statustext
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.ftp import FtpServer, vehicle_tree
from autopilot.mavlink.log_transfer import LogTransfer
from autopilot.mavlink.params import ParamProtocol, param_name
from autopilot.mavlink.telemetry import ONBOARD_RATES_HZ, TelemetryScheduler
from autopilot.parameters import ParameterRegistry
from autopilot.vehicle.actuator_outputs import ActuatorOutputs
from autopilot.vehicle.attitude import AttitudeSource
from autopilot.vehicle.commander import Commander
from autopilot.vehicle.commands import handle_command
from autopilot.vehicle.controller_assembly import ControllerAssembly, default_inner_loop_factory
from autopilot.vehicle.estimate_validity import from_sensor_health
from autopilot.vehicle.failure_injection import FailureInjector, FaultRequest
from autopilot.vehicle.health_report import HealthReport
from autopilot.vehicle.home_position import HomePosition
from autopilot.vehicle.land_detector import GROUND_HEIGHT, LandDetector
from autopilot.vehicle.messages import FLIGHT_SW_VERSION, MessageBuilder, timesync_reply
from autopilot.vehicle.navigation import Navigation
from autopilot.vehicle.navigator import Navigator
from autopilot.vehicle.offboard import Offboard
from autopilot.vehicle.vehicle_status import VehicleStatus
from quadwire.airframe import TABLE2, QuadrotorParams
from quadwire.plant_config import SIM_PARAMETERS, SIM_START_PARAMETERS, PlantConfig
from quadwire.signals import C_THRUST, VALID_GYRO

__all__ = ["Vehicle", "FaultRequest", "default_inner_loop_factory", "FLIGHT_SW_VERSION"]


WORLD_FIXED = ("the simulated world is fixed when the plant starts: set it with sitl up --wind-speed/"
               "--wind-dir/--turbulence (or --param SIM_WIND_...=V), or a scenario's environment: section")
"""Why the SIM_* parameters refuse a PARAM_SET."""
WORLD_PARAMS = (P.SIM_WIND_SPD, P.SIM_WIND_DIR, P.SIM_WIND_DIR_Z, P.SIM_WIND_TURB)
"""The simulated world's parameters (`quadwire.plant_config.SIM_PARAMETERS` maps them to its fields)."""
START_PARAMS = (P.SIM_GPS_USED,)
"""The simulated world's parameters that also act in flight (`SIM_START_PARAMETERS`: their start
value): SIM_GPS_USED goes to the plant (`FailureInjector.gnss_satellites`)."""
NO_SENSORS = "the plant has no raw sensors (sitl up without --no-sensors has them)"
"""Why SIM_GPS_USED refuses a change on a plant without sensors."""


class Vehicle:
    """The MAVLink vehicle around one flight controller.

    Parameters
    ----------
    params : ParameterRegistry, optional
        The parameter table (defaults of `autopilot.parameters`). MAV_SYS_ID and the home
        parameters are read at construction.
    capabilities : iterable of str
        What the plant can apply: "motor_efficiency" (per-rotor efficiency, needs a plant
        with rotor limits) and/or "additive" (the paper's additive fault).
    quad : QuadrotorParams
        Mass and gravity, for the land detector's thrust threshold.
    inner_loop_factory : callable
        ``factory(kind, prefilter, tuning) -> InnerLoop`` (`ControllerAssembly`).

    Attributes
    ----------
    status, controller, failures, land_detector, navigator, offboard, commander, messages, outputs
        The parts (see the module docstring); tests and tools may read them.
    param_protocol : ParamProtocol
    telemetry : TelemetryScheduler
    """

    def __init__(self, params: ParameterRegistry | None = None,
                 capabilities=("motor_efficiency", "additive"), quad: QuadrotorParams = TABLE2,
                 inner_loop_factory=default_inner_loop_factory):
        frames.compile_signatures()  # before any loop: no compilation in flight
        self.params = p = params if params is not None else ParameterRegistry()
        self.quad = quad
        self.sysid = p.get_int(P.MAV_SYS_ID)
        self.compid = M.MAV_COMP_ID_AUTOPILOT1
        self.origin = frames.GeodeticOrigin(p[P.QP_HOME_LAT], p[P.QP_HOME_LON], p[P.QP_HOME_ALT])
        self.status = VehicleStatus(self.origin)
        self.navigation = Navigation(p, self.status, g=quad.g)
        self.attitude = AttitudeSource(p, tell=lambda text: self.status.text(M.MAV_SEVERITY_WARNING, text))
        """The angles the inner loop flies on (QP_ATT_SRC)."""
        self.controller = ControllerAssembly(p, quad, inner_loop_factory)
        self.failures = FailureInjector(p, capabilities)
        self.home_position = HomePosition(p, self.status)
        self._mirroring = False
        p.on_change(self._sim_parameter_changed)
        p.lock(P.SIM_GPS_USED, lambda: "" if "sensors" in self.failures.capabilities else NO_SENSORS)
        self.land_detector = LandDetector(p)
        self.navigator = Navigator(p, self.status, self.controller, self.land_detector)
        self.offboard = Offboard(p, self.status, self.navigator)
        self.commander = Commander(p, self.status, self.controller, self.navigator, self.offboard,
                                   self.failures, self.land_detector, quad)
        self.commander.estimator_checks = self._estimator_checks
        self.commander.flies_on_estimate = lambda: self.navigation.flies_on_ekf
        self.commander.on_armed = self._on_armed
        self.commander.landing.on_ground = self.attitude.on_ground
        self.health_report = HealthReport(self.commander, self.status)
        """PX4's health and arming check report (events), on change and on RUN_PREARM_CHECKS."""
        self.outputs = ActuatorOutputs(p, lambda: self.status.armed)
        self.navigator.missions.set_actuators = self.outputs.set_actuators
        self.messages = MessageBuilder(self.status, self.commander, self.navigator, self.controller,
                                       quad, self.sysid, self.navigation, self.outputs)
        self.param_protocol = ParamProtocol(p)
        self.telemetry = TelemetryScheduler()
        self.link = 0
        """The link of the message being handled (per-link commands read it)."""
        self._text_ids = ChunkIds()
        self.ftp = FtpServer(vehicle_tree(p, announce=self._announce_uploaded), self.sysid)
        """MAVLink FTP over the virtual tree (`@PARAM/param.pck` down and up; `log/` once a log
        store is attached)."""
        self.log_transfer = LogTransfer(_NoLogs(), self.sysid)
        self._idle = np.zeros(4)
        self.world: PlantConfig | None = None
        """The plant's configuration (the world it flies in), once the host said it (`mirror_world`)."""
        self.controller.try_build()

    def _on_armed(self) -> None:
        """At arming: the attitude source's word (`AttitudeSource.on_arm`), and the inner loop's
        gains for the angles it flies (`_fly_measured_angles`: without a 1 kHz gyro, QP_ATT_SRC
        1 flies the measured angles from the start)."""
        self.attitude.on_arm()
        self._fly_measured_angles()

    def _fly_measured_angles(self, t_sim: float | None = None) -> None:
        """The inner loop's gains for the angles flown (`ControllerAssembly.fly_measured_angles`
        with `AttitudeSource.measured`), said once a switch (WARNING): at arming and at each
        boundary after `gyro_health`."""
        said = self.controller.fly_measured_angles(self.attitude.measured)
        if said:
            self.status.text(M.MAV_SEVERITY_WARNING, said)
        self.controller.fly_leaning(self.attitude.leaning, t_sim)

    def _estimator_checks(self, t_sim: float) -> list[str]:
        """The navigation estimate's pre-arm failures and the attitude source's."""
        return self.navigation.prearm_failures(t_sim) + self.attitude.prearm_failures()

    # =========================================================================================
    # 1 kHz path
    # =========================================================================================
    def step(self, sample: np.ndarray) -> np.ndarray:
        """Command answering the sensor sample of one step (layout `quadwire.signals`).

        Returns the flight controller's command array while flying, a zero command (motors
        idle) on the ground; either array is overwritten by later calls.
        """
        status = self.status
        if self.navigation.active:
            self.navigation.apply(sample)
        if self.attitude.active:
            self.attitude.apply(sample)
        status.sample = sample
        if status.flying:
            return self.controller.fc.step(sample)
        return self._idle

    # =========================================================================================
    # Incoming messages
    # =========================================================================================
    def attach_shell(self, unix_time: float | None = None, links=None, log_store=None,
                     onboard_links=()) -> None:
        """What only the shell knows: `unix_time` [s] at simulation time 0 (SYSTEM_TIME,
        FLIGHT_INFORMATION), the indices of its links (per-link telemetry), the links that get
        PX4's onboard stream profile (`onboard_links`: the API link), and a log store
        (`autopilot.logs.log_store.DirectoryLogStore` or any object with entries() and
        read(id, offset, n)) served by log download and FTP's ``log/``."""
        self.messages.unix_epoch_s = unix_time
        self.telemetry.links = None if links is None else list(links)
        for link in onboard_links:
            self.telemetry.use_profile(link, ONBOARD_RATES_HZ)
        if log_store is not None:
            self.log_transfer = LogTransfer(log_store, self.sysid)
            self.ftp.tree = vehicle_tree(self.params, log_store, announce=self._announce_uploaded)

    def handle(self, msg, t_sim: float, t_wall: float, link: int = 0) -> list:
        """Replies to one incoming MAVLink message (for the link it came on); a STATUSTEXT
        longer than 50 characters goes out as chunks."""
        self.link = link
        self.telemetry.seen(link)
        return expand_statustexts(self._handle(msg, t_sim, t_wall, link), self._text_ids)

    def _handle(self, msg, t_sim: float, t_wall: float, link: int) -> list:
        t = msg.get_type()
        if t == "BAD_DATA":
            return []
        if hasattr(msg, "target_system") and msg.target_system not in (0, self.sysid):
            return []
        if t == "BATTERY_STATUS":   # another component's battery (PX4's external batteries)
            self.messages.batteries.on_battery_status(msg, t_sim)
            return []
        if t == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS:
                self.commander.failsafes.on_gcs_heartbeat(t_sim, t_wall)
            return []
        if t == "SET_MODE":
            return self.commander.on_set_mode(msg, t_sim, t_wall)
        if t == "TIMESYNC":
            return timesync_reply(msg, t_sim)
        if getattr(msg, "target_component", 0) not in (0, self.compid):
            return []
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            return handle_command(self, msg, t_sim, t_wall)
        if t == "REQUEST_EVENT":   # the events protocol: re-send, or say what is gone
            return self.status.events.handle_request(msg)
        if t == "FILE_TRANSFER_PROTOCOL":
            return self.ftp.handle(msg, link, t_sim, t_wall)
        if t.startswith("LOG_"):
            return self.log_transfer.handle(msg, link)
        if t.startswith("PARAM_"):
            before = self._param_now(msg) if t == "PARAM_SET" else None
            replies = self.param_protocol.handle(msg) or []
            if before is not None and self._param_now(msg) != before:
                self._announce_param(replies, link)
            return replies
        if t == "MISSION_SET_CURRENT":
            return self._set_current(msg.seq, t_sim)
        if t.startswith("MISSION_"):
            return self._mission_protocol(msg, t_sim, t_wall, link)
        if t == "MANUAL_CONTROL":
            if msg.target in (0, self.sysid):
                self.commander.manual.on_manual_control(msg, t_sim, t_wall)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self.offboard.on_local_ned(msg, t_sim, t_wall)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            self.offboard.on_global_int(msg, t_sim, t_wall)
        elif t == "SET_ATTITUDE_TARGET":
            self.offboard.on_attitude_target(msg, t_sim, t_wall)
        elif t == "FOLLOW_TARGET":
            self.commander.follow.on_follow_target(msg, t_sim, t_wall)
        return []

    def _param_now(self, msg) -> float | None:
        """The value of the parameter a PARAM_SET names (None: not one of ours)."""
        name = param_name(msg.param_id)
        return self.params.get(name) if name in self.params else None

    def _announce_param(self, replies: list, link: int) -> None:
        """A PARAM_SET's PARAM_VALUE goes to every other link at the next boundary too, as PX4
        broadcasts a changed parameter after its reply (mavlink_parameters.cpp,
        send_untransmitted): a second GCS learns what the first one changed, and a client
        that watches a parameter (MAVSDK's Failure plugin and SYS_FAILURE_EN) sees it change
        outside its own set request (the sender's link too: MAVSDK completes its set request
        with the reply and tells the plugins watching the parameter only of the broadcast, so
        PX4's failure-injection tests see SYS_FAILURE_EN 1 only through it). Only a change is
        announced, as PX4 (a refused or same-value set is answered to its sender alone: a
        second PARAM_VALUE with the old value makes MAVSDK retry the refused set)."""
        links = sorted(set(self.telemetry.all_links()) | {link})
        for msg in replies:
            if msg.get_type() == "PARAM_VALUE":
                self.status.outbox.extend((k, msg) for k in links)

    def _announce_uploaded(self, names: list[str]) -> None:
        """The parameters a param.pck upload changed: their PARAM_VALUEs to every link at the
        next boundary, as a PARAM_SET's (PX4 sends what changed, send_untransmitted)."""
        links = sorted(set(self.telemetry.all_links()) | {self.link})
        for name in names:
            msg = self.param_protocol.value_message(self.params.index_of(name))
            self.status.outbox.extend((k, msg) for k in links)

    def _mission_protocol(self, msg, t_sim: float, t_wall: float, link: int) -> list:
        """A mission-protocol message to the transfer of its mission type (mission, fence,
        rally points); MISSION_CLEAR_ALL of MAV_MISSION_TYPE_ALL clears all three (one ACK).
        Another type is answered MAV_MISSION_UNSUPPORTED."""
        nav = self.navigator
        transfers = (nav.mission, nav.geofence.transfer, nav.rally.transfer)
        mission_type = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        if msg.get_type() == "MISSION_CLEAR_ALL" and mission_type == M.MAV_MISSION_TYPE_ALL:
            if any(tr.uploading for tr in transfers):   # one denies for all: none is cleared
                busy = next(tr for tr in transfers if tr.uploading)
                return busy.handle(msg, t_sim, t_wall, link) or []
            replies = [tr.handle(msg, t_sim, t_wall, link) for tr in transfers]
            return replies[0] or []
        for tr in transfers:
            replies = tr.handle(msg, t_sim, t_wall, link)
            if replies is not None:
                return replies
        if msg.get_type() in ("MISSION_COUNT", "MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL",
                              "MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return [M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                  M.MAV_MISSION_UNSUPPORTED, mission_type)]
        return []

    def _set_current(self, seq: int, t: float) -> list:
        if not self.navigator.missions.set_current(seq, t):
            return [statustext(M.MAV_SEVERITY_WARNING, f"mission item {seq} does not exist")]
        return [self.navigator.missions.mission_current()]

    # =========================================================================================
    # poll: failsafes, navigation, telemetry
    # =========================================================================================
    def poll(self, t_sim: float, t_wall: float) -> list:
        """Run the commander at simulation time t_sim [s]; returns [(link or None, msg)]."""
        status = self.status
        dt = 0.0 if status.t_last_poll is None else max(t_sim - status.t_last_poll, 0.0)
        status.t_last_poll = t_sim
        if self.attitude.active and status.sensors.present:   # "Gyro #0 fail" (estimate_failsafe)'s rule
            noisy = bool(self.navigation.imu_noisy_bits() & M.MAV_SYS_STATUS_SENSOR_3D_GYRO)
            self.attitude.gyro_health(status.sensors.healthy(VALID_GYRO, t_sim), t_sim, noisy)
            self._fly_measured_angles(t_sim)
        attitude = self.attitude
        self.navigation.tell_tilt(attitude.filter.estimate if attitude.active and not attitude.measured
                                  and attitude.filter.ready else None)
        # What the estimate is good for: the one place it is set (the EKF's flags when the
        # vehicle flies on it, else from the raw sensors' health), before anyone decides on it.
        if self.navigation.flies_on_ekf:
            self.navigation.boundary(t_sim)
        else:
            status.estimate_validity = from_sensor_health(status.sensors, t_sim, self.params[P.EKF2_NOAID_TOUT])
        self.commander.failsafes.check(t_sim, t_wall)
        self.commander.check_authority(t_sim)
        if status.armed:
            self.commander.update(t_sim, dt, t_wall)
        self.health_report.update(t_sim)
        out = status.take_outbox()
        events = status.events.poll(t_sim)   # EVENT, CURRENT_EVENT_SEQUENCE
        if events:
            out.extend((None, msg) for msg in events)
        nav = self.navigator
        for transfer in (nav.mission, nav.geofence.transfer, nav.rally.transfer):
            out += transfer.poll(t_sim, t_wall)
        nav.plan_step()   # the fence's visibility graph, a share per boundary
        if self.log_transfer.busy:
            out.extend(self.log_transfer.poll())
        if self.ftp.busy:
            out.extend(self.ftp.poll(t_sim, t_wall))  # CRCs and bursts, a budget per boundary; idle sessions
        home_set = self.home_position.update(t_sim)   # a boot without a usable fix: home once the GNSS is usable
        self.messages.observe(t_sim)
        if home_set:   # PX4 sends HOME_POSITION on change, with the heading now
            out.append((None, self.messages.home_position()))
        for link, mid in self.telemetry.due(t_sim):
            out.extend((link, msg) for msg in self.messages.build_stream(mid, t_sim))
        return expand_statustexts(out, self._text_ids, pairs=True) if out else out

    def take_sensors(self, k: int, raw) -> None:
        """The plant's raw sensors of step k (`quadwire.signals.RAW_SENSOR_FIELDS`), the newest
        at a boundary, from the shell (split and in one process alike: the boundary before step
        k + 1 takes those of step k): kept, and fused by the navigation EKF, with the specific
        force of the thrust the flight controller commands now (`_thrust_specific_force`)."""
        self.navigation.take(k, raw, self._thrust_specific_force())

    def _thrust_specific_force(self) -> float:
        """T / m [m/s^2] of the thrust commanded now, which a noisy accelerometer's prediction
        leans on (`autopilot.estimation.ekf._thrust_blend`); NaN where the thrust alone does not
        say the acceleration: not flying, on ground contact, or below the land detector's
        GROUND_HEIGHT, where a touchdown's ground force acts before the detector sees it and its
        jolts make the accelerometer look noisy (with the model there, three landings in
        tests/autopilot/vehicle/test_imu_loss.py and test_estimate_failsafes.py did not end)."""
        fc = self.controller.fc
        st = self.status
        if fc is None or not st.flying or fc.ground_contact or st.position[2] < GROUND_HEIGHT:
            return math.nan
        return fc.command[C_THRUST] / self.quad.m

    def take_fault_requests(self) -> list[FaultRequest]:
        """Faults injected since the last call, for the shell to apply to the plant."""
        return self.failures.take()

    def prearm_failures(self, t_sim: float) -> list[str]:
        """Reasons arming is refused now (empty: armable)."""
        return self.commander.prearm_failures(t_sim)

    def ground_truth(self, t_sim: float, state) -> None:
        """The plant's true state (`quadwire.signals.STATE_FIELDS`, core frame) at simulation
        time t_sim [s], from the shell: reported as HIL_STATE_QUATERNION, never flown on."""
        self.messages.truth.observe(t_sim, state)

    def report(self, event: str, t_sim: float, t_wall: float) -> str:
        """An event a process shell saw (`autopilot.vehicle.failsafes.SHELL_EVENTS`: "plant_lost",
        "thrust_cut", "output_invalid"); the failsafe room decides what the vehicle does.
        Returns the line the shell may print ("" if none)."""
        return self.commander.failsafes.on_shell_event(event, t_sim, t_wall)

    def set_mode(self, mode: Mode, t_sim: float, t_wall: float) -> tuple[int, str]:
        """Switch to `mode` if allowed now; returns (MAV_RESULT, reason)."""
        return self.commander.set_mode(mode, t_sim, t_wall)

    # =========================================================================================
    # The simulated world (the plant's configuration, from the host or the handshake)
    # =========================================================================================
    def sim_parameters_set(self) -> dict[str, float]:
        """The SIM_* parameters given a value other than their default (name -> value): the
        host builds the plant's environment from them (`quadwire.plant_options.with_sim_parameters`)."""
        p = self.params
        return {str(h): p[h] for h in WORLD_PARAMS + START_PARAMS if p[h] != h.default}

    def mirror_world(self, config: PlantConfig) -> None:
        """The plant's world is `config`: kept (`world`), said in the SIM_* parameters, which
        become read-only (the plant's world is fixed when it starts)."""
        self.world = config
        env = config.environment
        p = self.params
        for handle in WORLD_PARAMS:
            p.set(handle, getattr(env, SIM_PARAMETERS[handle]), force=True)
            p.lock(handle, WORLD_FIXED)
        self._mirroring = True   # the plant starts with these: nothing to send it
        try:
            for handle in START_PARAMS:
                p.set(handle, getattr(config, SIM_START_PARAMETERS[handle]), force=True)
        finally:
            self._mirroring = False
        if config.gnss_satellites < p[P.EKF2_REQ_NSATS]:   # no usable fix at boot: no home until there is
            self.home_position.unknown_at_boot()

    def _sim_parameter_changed(self, name: str, value: float) -> None:
        """SIM_GPS_USED set (PARAM_SET, a file): the plant's GNSS receiver follows."""
        if name == P.SIM_GPS_USED and not self._mirroring:
            self.failures.gnss_satellites(int(value))

    # =========================================================================================
    # State, read through the parts
    # =========================================================================================
    @property
    def capabilities(self) -> frozenset:
        """What the plant can apply ("motor_efficiency", "additive"); the split shell sets it
        from the plant's handshake."""
        return self.failures.capabilities

    @capabilities.setter
    def capabilities(self, value) -> None:
        self.failures.capabilities = frozenset(value)

    @property
    def rotor_limit(self) -> float:
        """The plant's rotor speed limit [rad/s] (inf: none), which the inner loop's estimator
        models (`autopilot.vehicle.controller_assembly.ControllerAssembly.rotor_limit`); the host sets
        it from the plant it flies (the split shell from the plant's handshake)."""
        return self.controller.rotor_limit

    @rotor_limit.setter
    def rotor_limit(self, value: float) -> None:
        # Built now, before the flight, not at the first arming: the design (the EKF-LQR's
        # Riccati equations: 0.1-0.3 s) inside a real-time vehicle's first boundaries after
        # arming stalled it past the plant's hold time. Take-off resets the controller
        # (`Navigator.start_flying`), so when it was built changes nothing of a flight.
        self.controller.rotor_limit = float(value)
        self.controller.try_build()

    @property
    def controller_error(self) -> str:
        """Why the flight controller cannot be built now (arming is refused), empty if it can."""
        return self.controller.error

    @property
    def armed(self) -> bool:
        return self.status.armed

    @property
    def mode(self) -> Mode:
        return self.status.mode

    @mode.setter
    def mode(self, mode: Mode) -> None:
        """Set the mode without its entry action (tests use it to reach pre-arm states)."""
        self.status.mode = mode

    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE_*."""
        return self.status.landed_state

    @property
    def in_air(self) -> bool:
        return self.status.flying

    @property
    def home(self) -> tuple[float, float, float]:
        """Home (core frame) [m]."""
        return self.status.home

    @property
    def home_alt_amsl(self) -> float:
        return self.status.home_alt_amsl

    @property
    def position(self) -> tuple[float, float, float]:
        """Measured position (core frame) [m]; the origin before the first sample."""
        return self.status.position

    @property
    def velocity(self) -> tuple[float, float, float]:
        """Measured velocity (core frame) [m/s]; zero before the first sample."""
        return self.status.velocity

    @property
    def system_status(self) -> int:
        return self.commander.system_status

    @property
    def mission(self):
        """The mission protocol and its accepted items (`MissionTransfer`)."""
        return self.navigator.mission

    @property
    def mission_seq(self) -> int:
        return self.navigator.missions.mission_seq

    @property
    def reached(self) -> list[int]:
        """Mission items reported with MISSION_ITEM_REACHED, in order."""
        return self.navigator.missions.reached

    @property
    def failsafe_events(self) -> list[str]:
        return self.commander.failsafe_events

    @property
    def gcs_lost(self) -> bool:
        return self.commander.gcs_lost

    @property
    def offboard_lost(self) -> bool:
        return self.commander.offboard_lost

    @property
    def sensor_lost(self) -> bool:
        return self.commander.sensor_lost

    @property
    def motor_failure(self) -> bool:
        return self.failures.motor_failure

    @property
    def rejected_targets(self) -> int:
        """Offboard targets refused so far."""
        return self.offboard.rejected_targets


class _NoLogs:
    """The log store of a vehicle without one: no logs (LOG_REQUEST_LIST says num_logs 0)."""

    @staticmethod
    def entries() -> list:
        return []

    @staticmethod
    def read(log_id: int, offset: int, n: int) -> bytes:
        return b""
