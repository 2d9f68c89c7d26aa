"""Shared test helpers (not test modules): robot generators, the MuJoCo harness, golden runs."""
