"""Benchmarks of the suite (``kite-bench``): figures printed and written as JSON, never timed tests."""
