"""What every part of the vehicle reads: the latest sample, armed, mode, in air, home (pure).

PX4's modules share state through topics (vehicle_status, vehicle_land_detected,
home_position, vehicle_local_position); quadpilot's commander, navigator, offboard and
message builders run in one thread and share one :class:`VehicleStatus` instead. Each field
says who writes it; everyone may read it.

Frames: the core's (x East, y North, z Up, origin on the ground at the boot home).
"""
from __future__ import annotations

from autopilot import frames
from autopilot.mavlink.dialect import Mode, statustext
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.event_catalog import encode
from autopilot.mavlink.events import EventSender
from autopilot.vehicle.estimate_validity import PERFECT, EstimateValidity
from autopilot.vehicle.sensor_readings import SensorReadings
from quadwire.signals import S_VX, S_VZ, S_X, S_Z

__all__ = ["VehicleStatus"]


class VehicleStatus:
    """The vehicle's shared state and its outbox of messages for every link.

    Parameters
    ----------
    origin : frames.GeodeticOrigin
        The local origin (ground level under the boot home).

    Attributes
    ----------
    sample : numpy.ndarray or None
        The latest sensor sample (layout `quadwire.signals`), None before the first; written
        by `Vehicle.step`, the array the shell reuses (read it, do not keep it).
    flying : bool
        The flight controller is in the loop (False: motors idle on the ground); set by
        `Navigator.start_flying`, cleared by the commander on landing and disarming.
    armed : bool
        Written by the commander.
    mode : Mode
        Written by the commander (and by commands that change mode as PX4 does, without a
        mode-entry action: take-off, reposition).
    landed_state : int
        MAV_LANDED_STATE_*: the navigator sets TAKEOFF and LANDING, the commander IN_AIR and
        ON_GROUND.
    home : tuple of 3 float
        Home in the core frame [m]; set on arming and by MAV_CMD_DO_SET_HOME.
    home_valid : bool
        Home is known (HOME_POSITION is sent): from boot, unless the plant's GNSS starts
        without a usable fix; then once the GNSS is usable (`autopilot.vehicle.home_position`).
    t_last_poll : float or None
        Simulation time of the latest `Vehicle.poll` [s]; None before the first.
    outbox : list of (None, MAVLink message)
        Messages for every link, sent with the next poll's output.
    events : EventSender
        The events protocol's buffer (`autopilot.mavlink.events`): :meth:`event` raises one,
        `Vehicle.poll` sends it (EVENT to every link) and answers REQUEST_EVENT from it.
    sensors : SensorReadings
        The plant's raw sensors as last received (`SensorReadings.present` False: none).
    estimate_validity : EstimateValidity
        What the navigation estimate is good for, set by `Vehicle.poll` every boundary: the
        EKF's flags (`autopilot.vehicle.navigation.Navigation.boundary`) when the vehicle flies
        on it (QP_NAV_SRC 1), else `estimate_validity.from_sensor_health`; the commander's
        failsafes and pre-arm checks read it.
    """

    def __init__(self, origin: frames.GeodeticOrigin):
        self.origin = origin
        self.sample = None
        self.flying = False
        self.armed = False
        self.mode = Mode.LOITER
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self.home = (0.0, 0.0, 0.0)
        self.home_valid = True
        self.t_last_poll: float | None = None
        self.outbox: list = []
        self.events = EventSender()
        self.sensors = SensorReadings()
        self.estimate_validity: EstimateValidity = PERFECT

    @property
    def position(self) -> tuple[float, float, float]:
        """Position flown on (core frame) [m]: the sample's, the EKF's estimate with QP_NAV_SRC 1;
        the origin before the first sample."""
        s = self.sample
        return (0.0, 0.0, 0.0) if s is None else tuple(s[S_X:S_Z + 1].tolist())   # S_X, S_Y, S_Z adjacent

    @property
    def velocity(self) -> tuple[float, float, float]:
        """Measured velocity (core frame) [m/s]; zero before the first sample."""
        s = self.sample
        return (0.0, 0.0, 0.0) if s is None else tuple(s[S_VX:S_VZ + 1].tolist())

    @property
    def home_alt_amsl(self) -> float:
        """Altitude of home [m AMSL], the reference of relative-altitude frames."""
        return self.origin.alt_m + self.home[2]

    def send(self, msg) -> None:
        """Queue `msg` for every link."""
        self.outbox.append((None, msg))

    def text(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT (MAV_SEVERITY_*) for every link."""
        self.outbox.append((None, statustext(severity, text)))

    def event(self, name: str, *arguments) -> None:
        """Raise the event `name` of `autopilot.mavlink.event_catalog` (its arguments, an enum's
        by entry name), stamped with the latest boundary's simulation time; sent at the next
        poll to every link, beside the STATUSTEXT that says the same to MAVLink 1 readers."""
        self.events.emit(self.t_last_poll or 0.0, *encode(name, *arguments))

    def take_outbox(self) -> list:
        """The queued messages, oldest first; the outbox is empty afterwards."""
        out, self.outbox = self.outbox, []
        return out
