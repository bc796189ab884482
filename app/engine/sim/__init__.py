"""Simulators for tests and benchmarks: :mod:`.imu_signal` (a foot-mounted IMU's signals from a known
foot trajectory)."""
