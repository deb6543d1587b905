name: offboard_velocity
description: Offboard at 20 Hz - a position target 5 m up (take-off), then velocity targets - 2 m/s north turning at 20 deg/s, 2 m/s east (with an acceleration feed-forward), stop; then land where it is. Plant with position and velocity noise. Expected - it lands on the point the velocities lead to.
duration: 60
plant: {position_noise_var: 1.0e-4, velocity_noise_var: 1.0e-4}
points:
  end: {north: 10.9, east: 9.23}  # the feed-forward of a repeated (v, a): +a dt / 2 on average, ~6 cm east
offboard:
  rate_hz: 20
  setpoints:
    - {t: 0, north: 0, east: 0, alt: 5}
    - {t: 10, v_north: 2, yaw_rate_deg_s: 20}
    - {t: 15, v_east: 2, a_east: 0.5}
    - {t: 20, v_north: 0, v_east: 0, v_up: 0}
timeline:
  - {at: 0.5, do: offboard}
  - {name: armed, when: {mode: OFFBOARD}, do: arm}
  - {name: land, when: {since_arming: 28}, do: land}
checks:
  # Limits: the worst value measured (embedded, seeds 0-5) with a stated margin, so a
  # regression fails: distances and angles 1.5x (at least +5 cm / +2 deg), rates 1.5x, times +10 %.
  final_position: {point: end, within_m: 0.11}  # worst 0.045 m (+5 cm: 0.095; kept 0.11)
  mode_changes: {only: [OFFBOARD, AUTO.LAND], after_event: armed}
  altitude_overshoot: {max_m: 0.56}            # worst 0.370 m above the take-off target's 5 m (seed 0, legs at cruise speed #26; was 0.220 m)
  landed_disarmed: {by_s: 55}                  # worst 45.51 s; +20 %: the land command is the GCS's (as offboard_box)
  failsafe: none
  max_tilt_deg: 23.5                           # worst 15.37 deg
