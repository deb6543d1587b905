"""The plant: the paper's nonlinear quadrotor, its rotors, actuator faults and sensors."""
