"""Seed x scenario sweeps of the paper's study (`python -m sweeps.run`) and their report (`sweeps.report`)."""
