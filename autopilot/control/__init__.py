"""The paper's mathematics, pure: models, designs, controllers and trajectories.

Benzinane & Rauh (2024): the discrete quasi-linear attitude model (5), the joint LMI design of
the observer-based state feedback with fault estimation, the inner loop (6)-(7), the P/PI outer
loops (10)-(12) and their cascade (Figure 2), the Bernstein and lemniscate trajectories
(15)-(19), the EKF + LQR baseline, the cascade's stability check, and `designs/` (the shipped
LMI designs, .npz).

May import: numpy, scipy, cvxpy, clarabel, filterpy, numba, and of ours only `autopilot.frames`
and `quadwire`. Never the vehicle, logs, MAVLink, parameters or shells; no sockets, no Zenoh,
no clock.
"""
