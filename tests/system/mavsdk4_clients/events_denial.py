"""MAVSDK 4.x Events: follow-target on the ground, then arm: denied (PX4 arms Follow-target
only in the air); the Events plugin (metadata from COMPONENT_METADATA and MAVLink FTP) hands
over the EVENT with its decoded message. Back to Hold afterwards.

usage: events_denial.py URL"""
import sys
import threading
import time

from common4 import connect, log, report, wait
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.events import Events
from mavsdk.plugins.follow_me import FollowMe
from mavsdk.plugins.telemetry import FlightMode, Telemetry

sdk, system = connect(sys.argv[1])
events, action, telemetry = Events(system), Action(system), Telemetry(system)
seen, denied = [], threading.Event()


def on_event(event, _user_data):
    seen.append([event.message, event.event_namespace, event.event_name, event.log_level.name])
    if "Arming denied" in event.message:
        denied.set()


events.subscribe_events(on_event)
wait("disarmed", telemetry.armed, lambda armed: not armed, 30)
wait("armable", telemetry.health, lambda h: h.is_armable, 30)
# MAVSDK 4.1 crashed (SIGSEGV in Action.arm, 2 runs of about 20) when arm() was called within
# ~20 ms of the reply to the MAV_CMD_RUN_PREARM_CHECKS its Events plugin sends once the metadata
# is loaded (here from its cache, at connect); a second's pause lets that command finish first.
time.sleep(1.0)
FollowMe(system).start()
wait("follow-target mode", telemetry.flight_mode, lambda m: m == FlightMode.FOLLOW_ME, 10)
# The same crash, about one run in two, once the vehicle sends the health and arming check
# report: the heartbeat that says Follow Me also makes the Events plugin recompute the report
# for the new mode (on MAVSDK's threads), and an arm() in the same instant crashed; a pause
# after the mode change lets that finish first (10 of 10 runs pass).
time.sleep(1.0)
try:
    action.arm()
    refused = ""
    action.disarm()   # not expected: leave the vehicle as found
except ActionError as e:
    refused = str(e).split(";")[0]
got = denied.wait(30)
log("events", seen)
action.hold()
report(refused=refused, denied=got, events=[e for e in seen if "Arming denied" in e[0]])
sdk.destroy()
