"""Target estimation: validated tracks in, filtered and predicted targets out. Pure: every
call carries its timestamp; no clock inside."""
