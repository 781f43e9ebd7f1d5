"""`import kuka_mjx.gym` registers KukaReach-v0 (README's command); the code is kuka_mjx.deploy.gym."""

from kuka_mjx.deploy.gym import ENV_ID, KukaReachEnv

__all__ = ["ENV_ID", "KukaReachEnv"]
