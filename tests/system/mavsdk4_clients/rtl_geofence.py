"""MAVSDK 4.x Geofence and Action RTL: an inclusion circle and an exclusion polygon around home
(where the vehicle stands, which the flights before may have moved) uploaded and read back
(MissionRaw, as FENCE items); a take-off, a go-to into the exclusion refused, a go-to 15 m north
flown, then RTL returns home, lands and disarms; the fence cleared afterwards. Positions are
reported as (north, east) [m] from home.

usage: rtl_geofence.py URL"""
import math
import sys
import time

from common4 import connect, landed_and_disarmed, north_east, offset, report, sim_time, take_off, wait
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.geofence import Circle, FenceType, Geofence, GeofenceData, Point, Polygon
from mavsdk.plugins.mission_raw import MissionRaw
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import FlightMode, Telemetry

sdk, system = connect(sys.argv[1])
telemetry, action, geofence = Telemetry(system), Action(system), Geofence(system)
raw, param = MissionRaw(system), Param(system)
wait("armable", telemetry.health, lambda h: h.is_armable and h.is_home_position_ok, 30)
sim_from = sim_time(telemetry)
here = telemetry.position()
centre = (here.latitude_deg, here.longitude_deg)
keep_out = [Point(*offset(centre, n, e)) for n, e in ((-10, 20), (10, 20), (10, 30), (-10, 30))]
geofence.upload_geofence(GeofenceData(polygons=[Polygon(keep_out, FenceType.EXCLUSION)],
                                      circles=[Circle(Point(*centre), 80.0, FenceType.INCLUSION)]))
fence = raw.download_geofence()
return_alt = param.get_param_float("RTL_RETURN_ALT")
param.set_param_float("RTL_RETURN_ALT", 5.0)
take_off(telemetry, action, 5.0)
home = telemetry.home()
try:
    action.goto_location(*offset(centre, 0.0, 25.0), home.absolute_altitude_m + 5.0, math.nan)
    into_exclusion = "ACCEPTED"
except ActionError as e:
    into_exclusion = e.result.name
time.sleep(2.0)   # an accepted target is not flown (PX4: "Reposition is outside geofence")
stayed = telemetry.position()
action.goto_location(*offset(centre, 15.0, 0.0), home.absolute_altitude_m + 5.0, math.nan)
reached = wait("15 m north", telemetry.position,
               lambda p: math.dist(north_east(centre, p.latitude_deg, p.longitude_deg), (15.0, 0.0)) < 1.0, 60)
action.return_to_launch()
rtl = wait("RETURN_TO_LAUNCH", telemetry.flight_mode, lambda m: m == FlightMode.RETURN_TO_LAUNCH, 10)
landed_and_disarmed(telemetry, 120)
end = telemetry.position()
param.set_param_float("RTL_RETURN_ALT", return_alt)
geofence.clear_geofence()
after_clear = raw.download_geofence()
report(telemetry=telemetry, sim_from=sim_from,
       fence=[[i.command, i.param1, i.mission_type] for i in fence], into_exclusion=into_exclusion,
       stayed=list(north_east(centre, stayed.latitude_deg, stayed.longitude_deg)),
       reached=list(north_east(centre, reached.latitude_deg, reached.longitude_deg)), rtl=rtl.name,
       home=list(north_east(centre, home.latitude_deg, home.longitude_deg)),
       end=list(north_east(centre, end.latitude_deg, end.longitude_deg)) + [end.relative_altitude_m],
       after_clear=len(after_clear))
sdk.destroy()
