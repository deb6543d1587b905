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
  path_deviation: {max_m: 1.36}      # worst 0.907 m (seed 0, corners flown through at 5 m/s cruise #20: the blend cuts each
                                     # corner by 0.25 m; was 0.678 m at 2 m/s with stops, 0.237 m before #26)
  landed_disarmed: {by_s: 63}      # worst 57.51 s (seed 0, fly-through corners at 5 m/s #20; was 73.51 s, 143.51 s before #26)
  failsafe: none
  max_tilt_deg: 23.5                # worst 16.82 deg (seed 0, 5 m/s #20; 15.69 deg at 2 m/s #26, 3.15 deg before)
  max_rate: {design_fraction: 0.039}  # worst 55.6 deg/s of the design bound's 2160 deg/s (was 63.9 deg/s; 49.2 deg/s at 5 m/s #20)
  final_position: {within_m: 0.5}     # worst 0.001 m (0.5 m floor: landing precision)
