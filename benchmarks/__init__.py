"""Benchmarks of tirepipe's hot paths, each against a baseline measured in the same process."""
