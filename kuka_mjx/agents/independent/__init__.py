"""Independent learners: one PPO policy per robot, nothing shared (train.py)."""
