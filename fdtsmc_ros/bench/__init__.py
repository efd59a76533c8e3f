"""Benchmarks that print figures (``fdtsmc bench``); not tests. docs/benchmarks.md."""
