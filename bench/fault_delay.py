"""Fault rejection and delay margin of the default vehicle, both inner loops, one table (issue 22).

    python bench/fault_delay.py [--tuning 1] [--skip-surveillance]

Per controller (QP_CTRL 0 LMI, 1 EKF-LQR) of the tuning (QP_TUNING, default the vehicle's 3):

- the paper's full fault (-6 N, -10 N m pitch, -13 N m yaw; rotors unlimited, the paper's
  plant) switched on in a 10 m hold: peak tilt, largest distance from the hold point, failsafe;
- the same fault during the paper's surveillance flight (at 22 s): peak tilt, largest distance
  from the reference after the fault, divergence;
- the delay margin the linearised cascade reports (`autopilot.control.cascade.delay_margin`) and the
  peak tilt of 20 s hovers (rotor limits on) with the command that many ms late and 3 ms more;
- for the LMI loop of QP_TUNING 1, the delay certificate shipped with it
  (autopilot/control/designs/delay_vehicle.npz, `autopilot.control.delay_design`); for QP_TUNING 2
  (the delay-line loop, docs/delay_design.md sec. 5) its stored certificate (delay_predictor.npz:
  per constant delay over the rate box, eq. (C1); the EKF-LQR's in ekf_tuning2_constant.npz), and
  the margin reported is the smaller of the cascade's and the checked range (the cascade's
  33 ms flips the rotor-limited flight); the EKF-LQR of QP_TUNING 2 is the delay-line one
  (`autopilot.control.ekf_predictor`, checked range 30 ms), and QP_TUNING 2 flies issue 22's
  vehicle tuning `gcs_tools.fault_delay.TUNING_2` (MPC_Z_P 5: docs/delay_design.md sec. 6);
  QP_TUNING 3 flies `gcs_tools.fault_delay.TUNING_3` (QP_TUNING 3 on the filtered angles of
  QP_ATT_SRC 1, docs/fault_tilt.md), margin checked at 30 ms as QP_TUNING 2's.

Targets of issue 22: tilt <= 25 deg, error <= 1.0 m, no failsafe; margin >= 30 ms with a
hover under 5 deg at the margin. Takes a few minutes (about ten flights).
"""
from __future__ import annotations

import argparse

from autopilot.control.cascade import delay_margin
from autopilot.vehicle.controller_assembly import default_inner_loop_factory
from gcs_tools.fault_delay import (
    TUNING_1,
    TUNING_2,
    TUNING_3,
    hover_delay,
    hover_fault,
    surveillance_fault,
    tuning_gains,
)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tuning", type=int, default=3, choices=(0, 1, 2, 3), help="QP_TUNING (default 3)")
    parser.add_argument("--skip-surveillance", action="store_true", help="leave out the surveillance flights")
    args = parser.parse_args(argv)
    rows = []
    for ctrl, kind in ((0, "lmi"), (1, "ekf_lqr")):
        params = {1: TUNING_1, 2: TUNING_2, 3: TUNING_3}.get(args.tuning, {"QP_TUNING": args.tuning, "QP_ATT_SRC": 0})
        inner = default_inner_loop_factory(kind, True, args.tuning)
        margin = delay_margin(inner.linearization(), inner.K, tuning_gains(kind, args.tuning, params))
        steps = int(round(margin / 1e-3))
        if args.tuning in (2, 3):
            from autopilot.control.delay_design import predictor_delay_design
            from autopilot.control.ekf_predictor import TUNING2_H
            steps = min(steps, predictor_delay_design().h if kind == "lmi" else TUNING2_H)
        hover = hover_fault(ctrl, params)
        surv = None if args.skip_surveillance else surveillance_fault(kind, args.tuning, params=params)
        at, beyond = hover_delay(ctrl, steps, params), hover_delay(ctrl, steps + 3, params)
        rows.append((kind, hover, surv, steps, at, beyond))
        print(f"{kind}: done", flush=True)
    print(f"\nQP_TUNING {args.tuning}, default vehicle, the paper's full fault (rotors unlimited)")
    print(f"{'controller':<10} {'hover tilt':>10} {'hover err':>9} {'fs':>3} {'surv tilt':>9} {'surv err':>8} "
          f"{'fs':>3} {'margin':>7} {'tilt @m':>8} {'tilt @m+3':>9}")
    for kind, h, s, steps, at, beyond in rows:
        st = f"{s.peak_tilt_deg:9.1f} {s.position_error_m:8.2f} {'yes' if s.failsafe else 'no':>3}" if s else \
            f"{'-':>9} {'-':>8} {'-':>3}"
        print(f"{kind:<10} {h.peak_tilt_deg:10.1f} {h.position_error_m:9.2f} {'yes' if h.failsafe else 'no':>3} {st} "
              f"{steps:5d}ms {at:8.1f} {beyond:9.1f}")
    if args.tuning in (1, 2, 3):
        from autopilot.control.delay_design import (
            predictor_delay_design,
            tuning3_delay_design,
            vehicle_delay_design,
            verify_delay_certificate,
        )
        design = {1: vehicle_delay_design, 2: predictor_delay_design, 3: tuning3_delay_design}[args.tuning]()
        print("\nLMI loop: " + str(verify_delay_certificate(design)))
        if args.tuning in (2, 3):
            from autopilot.control.ekf_predictor import verify_tuning2_constant, verify_tuning3_constant
            print("EKF-LQR loop: " + str(verify_tuning2_constant() if args.tuning == 2 else verify_tuning3_constant()))
    print("targets: tilt <= 25 deg, error <= 1.0 m, no failsafe, margin >= 30 ms, tilt @m < 5 deg")


if __name__ == "__main__":
    main()
