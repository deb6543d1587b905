name: gps_loss_mission
description: The GPS is switched off during a mission (after item 1), as PX4's test_land_on_gps_lost_during_mission. Expected - EKF2 dead-reckons EKF2_NOAID_TOUT (5 s), the commander waits COM_POS_FS_DELAY (1 s), then PX4's Descend (AUTO.LAND) straight down where the vehicle is, landed and disarmed; the mission is not finished.
duration: 46
vehicle:
  params: {SYS_FAILURE_EN: 1}
mission:
  items:
    - takeoff: {alt: 10}
    - waypoint: {north: 20, east: 0, alt: 10}
    - waypoint: {north: 20, east: 20, alt: 10}
    - land
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.1, do: mission}
  - {name: gps_off, when: {reached: 1}, after: 2, do: {fault: {sensor: {unit: gps, failure: off}}}}
checks:
  # Limits: the value measured (embedded, seed 0) with a margin: times +10 %.
  items_reached: [0, 1]
  failsafe: {expect: estimate_lost, after_event: gps_off, within_s: 6.5, mode: AUTO.LAND}   # 5.88 s (the last fix is ~0.1 s old)
  landed_disarmed: {by_s: 45}      # 41.51 s
  statustext: {allow: ["No valid local position estimate", "Failsafe activated"]}
