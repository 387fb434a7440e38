"""Answers for the cell designer from the core: motor sizing, payload, cycle time, load spectra."""
