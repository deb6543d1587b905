name: ekf_square
description: The square mission flown on the navigation EKF (QP_NAV_SRC 1, issue 21) with the default raw sensors in calm air; the outer loops fly the estimate, the inner loop its own observer of the angles.
duration: 150
vehicle:
  params: {QP_NAV_SRC: 1}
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
  # Limits: the worst value measured (embedded, seeds 0-5, on the EKF) with the shipped files' margins
  # (distances and angles 1.5x, rates 1.5x, times +10 %).
  items_reached: all
  path_deviation: {max_m: 1.17}       # worst 0.780 m (seed 2; square on the exact state: 0.907 m)
  landed_disarmed: {by_s: 63}         # worst 58.01 s (every seed)
  failsafe: none
  max_tilt_deg: 26.0                  # worst 17.30 deg (seed 5)
  max_rate: {design_fraction: 0.040}  # worst 56.6 deg/s of the design bound's 2160 deg/s (seed 2)
  final_position: {within_m: 0.5}     # worst 0.287 m (seed 3; the estimate's error at touchdown; 0.5 m floor)
  # Seeds 1, 2, 3, 5: 1-3 'Fault beyond rotor authority: pitch short 0.6-1.8 Nm' in the last 2.5 s
  # before touchdown's disarm (t = 55.6-55.8 s of 58): on the ground the estimate is a few cm off
  # the truth and the position loop pushes against the ground contact at the thrust floor.
  statustext: {allow: ["Fault beyond rotor authority"]}
