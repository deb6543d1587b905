"""What bounds the fault-estimator speed of the delay-line LMI loop: the angle noise (issue 22,
docs/fault_tilt.md), one table.

    python bench/fault_noise.py [--quick]

Per roll/pitch gain set (QP_TUNING 2's, gain set B of docs/delay_design.md sec. 6, QP_TUNING 3's),
flown on QP_TUNING 2's loop (D_m 14, MPC_Z_P 5) in the one-process SITL (lockstep, seed 0):

- the peak tilt after the paper's full fault in a 10 m hold (rotors unlimited), and
- the peak tilt of 20 s hovers with rotor limits and the command 30..33 ms late (> 45: flipped),

at the plant's white angle noise of 0.34 deg std (the paper's) down to none, then on the
vehicle's complementary attitude filter (QP_ATT_SRC 1, QP_ATT_TAU 0.1 and 0.5 s) at the paper's
noise. Flights of about a second each; the whole table about two minutes.
"""
from __future__ import annotations

import argparse

from autopilot import parameters as P
from autopilot.control.delay_design import PREDICTOR_RP, TUNING3_RP
from gcs_tools.fault_delay import GAIN_SET_B, TUNING_2, hover_delay, hover_fault, lmi_gains, noise_of

DELAYS_MS = (30, 31, 32, 33)


def row(label: str, rp, params: dict, plant: dict) -> str:
    inner = lmi_gains(rp)
    f = hover_fault(0, params, plant=plant, inner=inner)
    hovers = [hover_delay(0, d, params, plant=plant, inner=inner) for d in DELAYS_MS]
    return f"{label:<34} {f.peak_tilt_deg:6.1f} {f.position_error_m:5.2f} " + " ".join(f"{x:6.1f}" for x in hovers)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="only the paper's noise, 0.03 deg and the filter")
    args = parser.parse_args(argv)
    stds = (0.34, 0.03) if args.quick else (0.34, 0.2, 0.1, 0.05, 0.03, 0.0)
    print(f"{'gains, angles':<34} {'fault':>6} {'err':>5} " + " ".join(f"{d:4d}ms" for d in DELAYS_MS))
    for name, rp in (("QP_TUNING 2", PREDICTOR_RP), ("B", GAIN_SET_B), ("QP_TUNING 3", TUNING3_RP)):
        for std in stds:
            print(row(f"{name}, white {std:.2f} deg", rp, TUNING_2, noise_of(std)), flush=True)
        for tau in (0.1, 0.5):
            params = {**TUNING_2, P.QP_ATT_SRC: 1, P.QP_ATT_TAU: tau}
            print(row(f"{name}, filter tau {tau} s", rp, params, {}), flush=True)
    print("targets: fault tilt <= 25 deg, error <= 1.0 m; hover < 5 deg at 30 ms")


if __name__ == "__main__":
    main()
