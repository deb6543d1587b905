"""The synthesised roll/pitch gains against the search's, linear and flown (issue 22 item 1).

    python bench/synthesis_flights.py [--skip-flights]

Both gain sets fly QP_TUNING 2's delay-line LMI loop (D_m 14, yaw as shipped) with QP_TUNING 2's
vehicle tuning (`gcs_tools.fault_delay.TUNING_2`, MPC_Z_P 5): the search gains as shipped
(`delay_design.PREDICTOR_RP`), the synthesised ones from
autopilot/control/designs/delay_synthesis.npz (`python -m autopilot.control.delay_synthesis`).
Per set:

- linear (one axis at hover, the plant on time): the pitch peak after -10 N m, the ISE of the
  synthesis objective (S6), the torque noise (S7), the largest spectral radius over the constant
  delays 0..30 at the 2 pi rate vertex, and the first unstable delay at hover and at the vertex;
- the stored per-delay certificate (C1): the range over the 2 pi box and the largest lam;
- flown (one-process SITL, lockstep, seed 0, as `gcs_tools.fault_delay`): the paper's full fault
  in a 10 m hold (rotors unlimited), peak tilt and distance; 20 s hovers with rotor limits and
  the command 30..33 ms late, peak tilt (> 90 deg stops the flight: flipped).

The inner loop is put in before arming, as docs/fault_tilt.md's measurements do. A few minutes.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np
from pymavlink.dialects.v20 import common as M

from autopilot.control import delay_design as DD
from autopilot.control import delay_synthesis as S
from autopilot.parameters import ParameterRegistry
from gcs_tools import fault_delay as F
from gcs_tools.standalone import make_simulation
from quadwire.faults import ActuatorFault

DELAYS_MS = (30, 31, 32, 33)


def _hovering(rp: DD.AxisGains, rotor_limits: bool, delay_steps: int = 0):
    """(station, simulation): the vehicle with QP_TUNING 2's loop flying `rp`, holding 10 m."""
    design = replace(DD.predictor_delay_design(), rp=rp)
    sim = make_simulation(ParameterRegistry(overrides={**F.TUNING_2, "QP_CTRL": 0}), rotor_limits=rotor_limits,
                          seed=0)
    sim.vehicle.controller.inner_loop_factory = lambda kind, prefilter, tuning: design.inner_loop(prefilter)
    sim.vehicle.controller.fc = None
    st = F._Station(sim)
    st.run(0.5)
    st.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    st.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 498.0)
    for _ in range(300):
        st.run(0.1)
        if sim.vehicle.landed_state == M.MAV_LANDED_STATE_IN_AIR and abs(sim.plant.state[2] - 10.0) < 0.05:
            break
    st.run(2.0)
    if delay_steps:
        sim.runner.answer = F._delayed(sim.vehicle.step, delay_steps)
    return st, sim


def fault_flight(rp: DD.AxisGains) -> tuple[float, float]:
    """(peak tilt [deg], largest distance from the hold point [m]) of the paper's full fault."""
    st, sim = _hovering(rp, rotor_limits=False)
    hold = sim.plant.state[0:3].copy()
    sim.plant.set_fault(ActuatorFault(t_on=sim.t, **F.PAPER_FULL_FAULT))
    tilt, err = 0.0, 0.0
    for _ in range(1000):
        st.run(0.01)
        tilt = max(tilt, F.tilt_deg(sim.plant.state))
        err = max(err, float(np.linalg.norm(sim.plant.state[0:3] - hold)))
    return tilt, err


def delay_flight(rp: DD.AxisGains, delay_steps: int) -> float:
    """Peak tilt [deg] of a 20 s hover (rotor limits) with the command `delay_steps` ms late."""
    st, sim = _hovering(rp, rotor_limits=True, delay_steps=delay_steps)
    tilt = 0.0
    for _ in range(2000):
        st.run(0.01)
        tilt = max(tilt, F.tilt_deg(sim.plant.state))
        if tilt > 90.0:
            break
    return tilt


def linear_row(theta, spec: S.SynthesisSpec) -> dict:
    """The linear figures of one gain set (module text)."""
    ax = S.hover_axis(spec)
    fig = DD.line_axis_figures(theta, spec.model_delay)
    vertex = S.spectral_radii(theta, spec)

    def first_unstable(psi_dot):
        return next(t for t in range(0, 80) if DD.line_spectral_radius(theta, spec.model_delay, t, psi_dot) >= 1.0)
    return dict(peak=fig["peak_deg"], ise=S.fault_ise(theta, ax) * spec.Ts, noise=fig["torque_noise"],
                rho=float(vertex.max()), unstable_hover=first_unstable(0.0),
                unstable_vertex=first_unstable(spec.rate_bound))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--skip-flights", action="store_true", help="linear figures and certificates only")
    args = parser.parse_args(argv)
    syn = S.SynthesisDesign.load(S.SYNTHESIS_FILE)
    sets = (("search", DD.PREDICTOR_RP, DD.predictor_delay_design()), ("synthesis", syn.delay.rp, syn.delay))
    for name, rp, design in sets:
        lin = linear_row(rp.as_array(), syn.spec)
        rep = DD.verify_delay_certificate(design)
        cert = rep.constant
        print(f"{name}: gains {np.round(rp.as_array(), 4).tolist()}\n  linear: pitch peak {lin['peak']:.2f} deg, "
              f"ISE {lin['ise']:.5f} rad^2 s, torque noise {lin['noise']:.3f} N m, rho max 0..30 at 2 pi "
              f"{lin['rho']:.6f}, first unstable delay: hover {lin['unstable_hover']} ms, 2 pi vertex "
              f"{lin['unstable_vertex']} ms\n  certificate: {cert}", flush=True)
        if args.skip_flights:
            continue
        tilt, err = fault_flight(rp)
        hovers = [delay_flight(rp, d) for d in DELAYS_MS]
        print(f"  flown: full fault {tilt:.1f} deg / {err:.2f} m; hover at "
              + ", ".join(f"{d} ms {t:.1f} deg" + (" (flips)" if t > 45 else "") for d, t in zip(DELAYS_MS, hovers)),
              flush=True)


if __name__ == "__main__":
    main()
