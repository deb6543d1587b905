name: paper_lemniscate_fault
description: The paper's scenario 2 as the vehicle flies it (fault) - take off to 3.1 m, four turns of the lemniscate (19) of half-width 0.5 m at 1 rad/s (a 2 s rate ramp) as a mission item, land; the paper's tuning (QP_TUNING 0), measurements (QP_NAV_SRC 0, the exact position and velocity; QP_ATT_SRC 0, the noisy measured angles) and plant mode and its fault (-3 N, 0, -1, -2 N m) 10 s into the lemniscate
duration: 60
vehicle:
  params: {QP_TUNING: 0, QP_NAV_SRC: 0, QP_ATT_SRC: 0}
plant: {rotor_limits: false}
mission:
  items:
    - takeoff: {alt: 3.1}
    - lemniscate: {half_width: 0.5, turns: 4, rate: 1.0, ramp: 2.0}
    - land
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.1, do: mission}
  - {name: fault, when: {reached: 0}, after: 10, do: {fault: {additive: {thrust: -3, tau_phi: 0, tau_theta: -1, tau_psi: -2}}}}
checks:
  # Limits: the worst value measured (embedded, seeds 0-5) with a stated margin, so a
  # regression fails: distances and angles 1.5x (at least +5 cm / +2 deg), rates 1.5x, times +10 %.
  items_reached: all
  path_deviation: {max_m: 0.11}      # worst 0.051 m
  landed_disarmed: {by_s: 49}      # worst 44.01 s
  failsafe: none
  max_tilt_deg: 18                # worst 11.70 deg
  max_rate: {design_fraction: 0.061}  # worst 87.2 deg/s of the design bound's 2160 deg/s
  final_position: {within_m: 0.5}     # worst 0.001 m (0.5 m floor: landing precision)
