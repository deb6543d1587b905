name: offboard_box
description: Offboard position targets at 20 Hz around a 5 m box at 4 m (PX4 style - stream first, then OFFBOARD, then arm), then land.
duration: 60
offboard:
  rate_hz: 20
  setpoints:
    - {t: 0, north: 0, east: 0, alt: 4}
    - {t: 8, north: 5, east: 0, alt: 4}
    - {t: 14, north: 5, east: 5, alt: 4}
    - {t: 20, north: 0, east: 5, alt: 4}
    - {t: 26, north: 0, east: 0, alt: 4}
timeline:
  - {at: 0.5, do: offboard}
  - {name: armed, when: {mode: OFFBOARD}, do: arm}
  - {when: {since_arming: 32}, do: land}
checks:
  # Limits: the worst value measured (embedded, seeds 0-5) with a stated margin, so a
  # regression fails: distances and angles 1.5x (at least +5 cm / +2 deg), rates 1.5x, times +10 %.
  landed_disarmed: {by_s: 57}      # worst 47.01 s embedded; +20 %: split measured 46.5-52.1 s (the land command is
                                    # the GCS's, and lands later when the GCS process is starved of CPU)
  failsafe: none
  max_tilt_deg: 23.5                # worst 15.52 deg (seed 0, legs at cruise speed #26; was 9.64 deg)
  max_rate: {design_fraction: 0.032}  # worst 45.4 deg/s of the design bound's 2160 deg/s (seed 0, legs at cruise speed #26; was 26.8 deg/s)
  final_position: {within_m: 0.5}     # worst 0.002 m (0.5 m floor: landing precision)
