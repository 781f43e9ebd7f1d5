"""Sweeps of many runs and the study report over their results."""
