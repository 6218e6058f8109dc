"""Regressions, HTML report and Rerun recordings over the feature tables."""
