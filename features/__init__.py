"""Pure signal-processing functions and the per-revolution / per-window feature tables."""
