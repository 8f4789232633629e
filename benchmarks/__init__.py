"""Compatibility package: the benchmarks live in :mod:`bsel.bench`."""
