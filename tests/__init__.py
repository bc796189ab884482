"""The test suite by layer (README, "Tests"): shared helpers in tests/helpers.py, fixtures in conftest.py."""
