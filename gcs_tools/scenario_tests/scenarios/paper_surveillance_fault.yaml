name: paper_surveillance_fault
description: The paper's scenario 1 as the vehicle flies it (fault) - take off to 20 m, travel to 32 m north / 32 m east, land (cruise 3 m/s, climb 3 m/s, descent 2 m/s); the paper's tuning (QP_TUNING 0), measurements (QP_NAV_SRC 0, the exact position and velocity; QP_ATT_SRC 0, the noisy measured angles) and plant mode (no rotor limits) and its actuator fault (-6 N, 0, -10, -13 N m) 12 s into the travel
duration: 150
vehicle:
  params: {QP_TUNING: 0, QP_NAV_SRC: 0, QP_ATT_SRC: 0, MPC_XY_CRUISE: 3.0, MPC_TKO_SPEED: 3.0, MPC_Z_V_AUTO_DN: 2.0}
plant: {rotor_limits: false}
mission:
  items:
    - takeoff: {alt: 20}
    - waypoint: {north: 32, east: 32, alt: 20}
    - land
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.1, do: mission}
  - {name: fault, when: {reached: 0}, after: 12, do: {fault: {additive: {thrust: -6, tau_phi: 0, tau_theta: -10, tau_psi: -13}}}}
checks:
  # Limits: the worst value measured (embedded, seeds 0-5) with a stated margin, so a
  # regression fails: distances and angles 1.5x (at least +5 cm / +2 deg), rates 1.5x, times +10 %.
  items_reached: all
  path_deviation: {max_m: 0.21}      # worst 0.138 m
  landed_disarmed: {by_s: 101}      # worst 91.01 s
  failsafe: none
  max_tilt_deg: 48.5                # worst 32.04 deg
  max_rate: {design_fraction: 0.312}  # worst 448.7 deg/s of the design bound's 2160 deg/s
