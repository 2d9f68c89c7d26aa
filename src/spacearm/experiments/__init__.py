"""Experiments: studies and sweeps built on the runners (nothing below imports this layer)."""
