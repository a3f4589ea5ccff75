"""`cinepilot evaluate`: the paper's experiment in fast, seeded, offline closed loop.

The same vehicle, gimbal, lens and scene models as the simulator (``sitl``), the real
tracker, shot script and MPC, no network. Metrics are computed against the scene's
ground truth and the true camera, never against the controller's own estimates.
"""
