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
  # Limits: the measured value (embedded, seed 0) with a stated margin, so a regression fails:
  # distances and angles 1.5x (at least +5 cm / +2 deg), rates 1.5x, times +10 % of the flight.
  items_reached: all
  path_deviation: {max_m: 0.25}      # measured 0.164 m
  landed_disarmed: {by_s: 158}      # measured 143.51 s
  failsafe: none
  max_tilt_deg: 6.5                # measured 4.22 deg
  max_rate: {design_fraction: 0.038}  # measured 53.6 deg/s of the design's 2160 deg/s
  final_position: {within_m: 0.5}     # measured 0.001 m (landing precision: 0.5 m floor)
