name: motor_failure
description: Motor 1 off in a 10 m hover. A quadrotor cannot fly on three rotors; what PX4 does - the failure detector sees roll/pitch beyond FD_FAIL_R/P for FD_FAIL_*_TTRI and terminates the flight (QP_FD_ACT = 1, set here explicitly); the vehicle falls, lands and disarms.
duration: 40
vehicle:
  params: {QP_FD_ACT: 1}
mission:
  items:
    - takeoff: {alt: 10}
    - loiter_time: {seconds: 30}
    - land
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.1, do: mission}
  - {name: motor_off, when: {reached: 0}, after: 2, do: {fault: {motor: {instance: 1, fraction: 0}}}}
checks:
  # Limits: the worst value measured (embedded, seeds 0-5) with a stated margin, so a
  # regression fails: distances and angles 1.5x (at least +5 cm / +2 deg), rates 1.5x, times +10 %.
  failsafe: {expect: attitude_failure, after_event: motor_off, within_s: 1.5}   # worst 0.81 s (QP_TUNING 1; was 0.67 s); FD_FAIL_*_TTRI 0.3 s + the roll-over
  landed_disarmed: {by_s: 18}      # worst 16.01 s (seed 0, legs at cruise speed #26; was 23.51 s)
  statustext: {allow: ["Attitude failure", "Flight termination", "Crash", "[Mm]otor", "rotor authority"]}   # the rotors left cannot realise the command (issue 22)
