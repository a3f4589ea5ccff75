"""Pure math: arrays (or CasADi symbols) in, arrays out. No I/O, no clock, no logging."""
