"""Benchmark scripts, run as `.venv/bin/python bench/<script>.py`; a package so tests can import them."""
