name: goto_brake_hold
description: Take off by command to 6 m; once the take-off is done, go to 30 m north; passing 10 m north at cruise speed, hold (the vehicle brakes); once slower than 0.2 m/s, go to the pad (30 m north, 10 m east); once arrived, land; disarm once landed. Expected - it brakes within its limits, only the modes of commands, on the pad.
duration: 90
points:
  mid: {north: 10, east: 0, alt: 6}
  pad: {north: 30, east: 10}
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.05, do: {takeoff: 6}}
  - {name: go, when: {takeoff_done: true}, do: {goto: {north: 30, east: 0, alt: 6}}}
  - {name: brake, when: {event: go, near: {point: mid, within_m: 1.0}}, do: hold}
  - {name: stopped, when: {event: brake, speed_below: 0.2}, after: 3, do: {goto: {north: 30, east: 10, alt: 6}}}
  - {name: there, when: {event: stopped, arrived: true, speed_below: 0.2}, do: land}
  - {name: down, when: {landed: true}, do: disarm}
checks:
  # Limits: the worst value measured (embedded, seeds 0-5) with a stated margin, so a
  # regression fails: distances and angles 1.5x (at least +5 cm / +2 deg), rates 1.5x, times +10 %.
  braking: {after_event: brake, max_distance_m: 18.7, max_overshoot_m: 0.47, settle_s: 4}   # worst 12.472 m and 0.000 m from 4.99 m/s
  # (seed 0: MPC_XY_CRUISE 5 m/s, PX4's default, since #20; 2.025 m and 0.310 m from 1.81 m/s before, split 2.082 m)
  mode_changes: {only: [AUTO.TAKEOFF, AUTO.LOITER, AUTO.LAND]}
  final_position: {point: pad, within_m: 0.5}  # worst 0.307 m (arrived: within NAV_ACC_RAD 1 m and slower than 0.2 m/s; 0.5 m floor)
  altitude_overshoot: {max_m: 0.55}            # worst 0.364 m above the take-off's 6 m (seed 0, legs at cruise speed #26; was 0.179 m)
  landed_disarmed: {by_s: 43}                  # worst 35.51 s (seed 0, 5 m/s #20; 69.01 s before); +20 %: every event is the GCS's
  failsafe: none
  max_tilt_deg: 23                             # worst 15.20 deg (the brake)
