"""Readers of raw test-car logs into the canonical Parquet dataset (see CONTRACT.md)."""
