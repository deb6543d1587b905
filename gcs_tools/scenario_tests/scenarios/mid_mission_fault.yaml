name: mid_mission_fault
description: An additive actuator fault (-0.4 N thrust, -0.06 N m pitch and yaw torques) switched on mid-mission (5 s after item 1), flown by both inner loops (a sweep over the controller) with rotor limits.
duration: 90
mission:
  items:
    - takeoff: {alt: 8}
    - waypoint: {north: 15, east: 0, alt: 8}
    - waypoint: {north: 15, east: 15, alt: 8}
    - land
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.1, do: mission}
  - {name: fault, when: {reached: 1}, after: 5, do: {fault: {additive: {thrust: -0.4, tau_theta: -0.06, tau_psi: -0.06}}}}
checks:
  # Limits: the worst value measured (embedded, both controllers, seeds 0-5) with a stated margin, so a
  # regression fails: distances and angles 1.5x (at least +5 cm / +2 deg), rates 1.5x, times +10 %.
  items_reached: all
  path_deviation: {max_m: 0.99}      # worst 0.658 m (seed 0, the corner flown through at 5 m/s #20; 0.553 m at 2 m/s #26, 0.191 m before)
  landed_disarmed: {by_s: 39}      # worst 35.51 s (seed 0, 5 m/s fly-through #20; 41.01 s at 2 m/s #26, 74.01 s before)
  failsafe: none
  max_tilt_deg: 25                # worst 18.59 deg (EKF-LQR, seed 0, 5 m/s #20; 16.47 deg #26, 4.15 deg before)
  max_rate: {design_fraction: 0.040}  # worst 56.9 deg/s of the design bound's 2160 deg/s (was 81.8 deg/s)
sweep:
  controller: [lmi, ekf_lqr]
