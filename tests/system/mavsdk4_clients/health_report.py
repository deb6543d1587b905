"""MAVSDK 4.x Events: the health and arming check report (issue 20). Once the metadata is
loaded the plugin sends MAV_CMD_RUN_PREARM_CHECKS and decodes the report that follows: in Hold
whether it can arm and the problems of every mode; in Follow Me (armed only in the air) that it
cannot and why. Back to Hold afterwards.

usage: health_report.py URL"""
import sys

from common4 import connect, log, report, wait
from mavsdk.plugins.action import Action
from mavsdk.plugins.events import Events, EventsError
from mavsdk.plugins.follow_me import FollowMe
from mavsdk.plugins.telemetry import FlightMode, Telemetry

sdk, system = connect(sys.argv[1])
events, telemetry = Events(system), Telemetry(system)
action, follow_me = Action(system), FollowMe(system)   # one instance of each plugin


def current():
    try:
        return events.get_health_and_arming_checks_report()
    except EventsError:   # NOT_AVAILABLE until the first report is decoded
        return None


def mode_is(name):
    return lambda r: r is not None and r.current_mode_intention.mode_name == name


def summary(r):
    m = r.current_mode_intention
    return {"mode": m.mode_name, "can_arm": m.can_arm_or_run, "problems": [p.message for p in m.problems],
            "all": sorted(p.message for p in r.all_problems)}


wait("disarmed", telemetry.armed, lambda armed: not armed, 30)
action.hold()   # whatever mode a client before left
hold = wait("report in Hold", current, mode_is("Hold"), 30)
follow_me.start()
wait("follow-target mode", telemetry.flight_mode, lambda m: m == FlightMode.FOLLOW_ME, 10)
follow = wait("report in Follow Me", current, mode_is("Follow Me"), 10)
follow_me.stop()
action.hold()
log("reports", summary(hold), summary(follow))
report(hold=summary(hold), follow=summary(follow))
sdk.destroy()
