"""Simulation: closed loops on the linear models, and the high-fidelity plant with its actuators."""
