"""cinepilot: a flight companion that films like a cinematographer.

Layout:
- ``cinepilot.core``: pure math (optics, camera, geometry, dynamics, costs): numbers or
  CasADi expressions in, the same out. No I/O, no clock, no logging.
- ``cinepilot.control``: the CineMPC optimal-control problem, built once, solved often.
- ``cinepilot.tools``: command-line tools that are not the daemon (dof, bench).
"""

__version__ = "0.1.0"
