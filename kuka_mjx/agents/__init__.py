"""Algorithms; each in its own package (kuka_mjx.agents.ppo)."""
