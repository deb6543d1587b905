name: square
description: The demo's mission. Take off to 10 m, a 20 m square (north, north-east, east corners), RTL flies the fourth side home and lands.
duration: 150
mission:
  items:
    - takeoff: {alt: 10}
    - waypoint: {north: 20, east: 0, alt: 10}
    - waypoint: {north: 20, east: 20, alt: 10}
    - waypoint: {north: 0, east: 20, alt: 10}
    - rtl
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.1, do: mission}
checks:
  # Limits: the worst value measured (embedded, seeds 0-5) with a stated margin, so a
  # regression fails: distances and angles 1.5x (at least +5 cm / +2 deg), rates 1.5x, times +10 %.
  items_reached: all
  path_deviation: {max_m: 0.25}      # worst 0.164 m
  landed_disarmed: {by_s: 158}      # worst 143.51 s
  failsafe: none
  max_tilt_deg: 7                # worst 4.35 deg
  max_rate: {design_fraction: 0.045}  # worst 63.9 deg/s of the design bound's 2160 deg/s
  final_position: {within_m: 0.5}     # worst 0.001 m (0.5 m floor: landing precision)
