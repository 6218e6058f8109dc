"""Vibration analysis of the wheels (issue 13): the tire's torsional mode in the ABS toothed wheel's
speed, the tooth calibration and imbalance (seed 002 §4), and the corners' unsprung resonance in the hub
accelerations (seed 000 §2.2). The family is :data:`features.vibration.family.FAMILY`."""
