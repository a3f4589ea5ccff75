"""The CineMPC optimal-control problem: settings, references, the solver and plans."""
