name: gcs_loss_mission
description: The GCS link is cut during a mission (after item 1); NAV_DLL_ACT = 2 (return) set explicitly, COM_DL_LOSS_T = 5 s. Expected - the failsafe within the timeout (+1 s), the COM_FAIL_ACT_T hold (5 s, PX4's default), RTL, landed at home and disarmed.
duration: 160
vehicle:
  params: {NAV_DLL_ACT: 2, COM_DL_LOSS_T: 5}
mission:
  items:
    - takeoff: {alt: 10}
    - waypoint: {north: 30, east: 0, alt: 10}
    - waypoint: {north: 30, east: 30, alt: 10}
    - land
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.1, do: mission}
  - {name: cut, when: {reached: 1}, after: 3, do: {link: cut}}
  - {when: {event: cut}, after: 40, do: {link: restore}}
checks:
  # Limits: the worst value measured (embedded, seeds 0-5) with a stated margin, so a
  # regression fails: distances and angles 1.5x (at least +5 cm / +2 deg), rates 1.5x, times +10 %.
  items_reached: [0, 1]
  failsafe: {expect: gcs_lost, after_event: cut, within_s: 6, mode: AUTO.RTL}   # worst 4.77 s; COM_DL_LOSS_T 5 s + one heartbeat period
  landed_disarmed: {by_s: 67}      # worst 61.01 s (seeds 0-5, with the 5 s COM_FAIL_ACT_T hold: RTL from rest; 61.51 s without it, 60.51 s #20, 127.51 s before)
  max_tilt_deg: 23                # worst 16.55 deg (seed 0, 5 m/s #20; 15.29 deg #26, 5.97 deg before)
  final_position: {within_m: 0.5}     # worst 0.001 m (0.5 m floor: landing precision)
  statustext: {allow: ["GCS connection lost", "Failsafe activated"]}   # PX4's texts of the hold and the action
