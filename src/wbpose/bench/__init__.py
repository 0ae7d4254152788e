"""Benchmarks: ``python -m wbpose.bench sim``."""
