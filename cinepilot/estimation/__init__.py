"""Target estimation: parsed tracks in, filtered and predicted targets out. Pure: every
call carries its timestamp; no clock inside.

- ``localise``: a parsed track checked against the present and brought into local NED;
- ``chi2``: the chi-square gate's distribution; ``channel``: one Kalman channel (IMM or
  random walk, gated, re-acquired); ``filter``: one target's channels together;
- ``tracker``: one filter per target id, out-of-order re-filtering, the reject counters;
- ``settings`` and ``types``: the tracker's settings, its predictions and its error.
"""
