"""PPO (Brax's clipped-PPO pieces, PureJaxRL-style): networks.py, train.py (updates and evaluation)."""
