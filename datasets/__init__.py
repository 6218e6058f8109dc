"""The synthetic test-campaign generator: physics with ground truth, written in real log formats."""
