name: takeoff_hover_land
description: Take off to 5 m, hover 5 s, land at home (mission of three items).
duration: 40
mission:
  items:
    - takeoff: {alt: 5}
    - loiter_time: {seconds: 5}
    - land
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.1, do: mission}
checks:
  # Limits: the measured value (embedded, seed 0) with a stated margin, so a regression fails:
  # distances and angles 1.5x (at least +5 cm / +2 deg), rates 1.5x, times +10 % of the flight.
  items_reached: all
  path_deviation: {max_m: 0.11}      # measured 0.053 m
  landed_disarmed: {by_s: 33}      # measured 29.51 s
  failsafe: none
  max_tilt_deg: 5                # measured 2.94 deg
  max_rate: {design_fraction: 0.050}  # measured 70.6 deg/s of the design's 2160 deg/s
  final_position: {within_m: 0.5}     # measured 0.000 m (landing precision: 0.5 m floor)
