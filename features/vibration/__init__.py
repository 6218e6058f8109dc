"""Vibration analysis of the wheels from the ABS toothed wheels' edges (seed 002 §4): the tooth
calibration (:mod:`features.vibration.teeth`) and the torsional-mode trackers
(:mod:`features.vibration.modes`). Not yet a registered family: the family module, its decisions and its
report section come with issue 13's generated campaign."""
