"""MAVSDK 4.x Param: PX4 SIH's SIM_GPS_USED set in flight takes the fix away (0 satellites: no fix)
and gives it back (10: a 3D fix with 10), as gps_info and the health say; EKF2_SENS_EN read, bit 0
(GNSS0) cleared and set back, another bit refused.

usage: gnss_satellites.py URL"""
import sys

from common4 import connect, report, sim_time, wait
from mavsdk.plugins.param import Param, ParamError
from mavsdk.plugins.telemetry import FixType, Telemetry

sdk, system = connect(sys.argv[1])
telemetry, param = Telemetry(system), Param(system)
before = wait("3D fix", telemetry.gps_info, lambda g: g.fix_type == FixType.FIX_3D, 30)
sim_from = sim_time(telemetry)
used = param.get_param_int("SIM_GPS_USED")
param.set_param_int("SIM_GPS_USED", 0)
lost = wait("no fix", telemetry.gps_info, lambda g: g.fix_type == FixType.NO_GPS, 20)
unhealthy = wait("global position not ok", telemetry.health, lambda h: not h.is_global_position_ok, 20)
param.set_param_int("SIM_GPS_USED", 10)
back = wait("3D fix again", telemetry.gps_info, lambda g: g.fix_type == FixType.FIX_3D, 20)
wait("global position ok again", telemetry.health, lambda h: h.is_global_position_ok and h.is_armable, 60)
sens_en = param.get_param_int("EKF2_SENS_EN")
param.set_param_int("EKF2_SENS_EN", sens_en & ~1)
cleared = param.get_param_int("EKF2_SENS_EN")
param.set_param_int("EKF2_SENS_EN", sens_en)
try:
    param.set_param_int("EKF2_SENS_EN", sens_en & ~4)
    other_bit = "SUCCESS"
except ParamError as e:
    other_bit = e.result.result.name if hasattr(e.result, "result") else str(e.result)
report(telemetry=telemetry, sim_from=sim_from, used=used,
       before=[before.fix_type.name, before.num_satellites], lost=[lost.fix_type.name, lost.num_satellites],
       unhealthy=not unhealthy.is_global_position_ok, back=[back.fix_type.name, back.num_satellites],
       sens_en=sens_en, cleared=cleared, after=param.get_param_int("EKF2_SENS_EN"), other_bit=other_bit)
sdk.destroy()
