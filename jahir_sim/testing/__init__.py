"""Helpers for tests and benchmarks that must be importable by worker processes (no tests/ on the path)."""
