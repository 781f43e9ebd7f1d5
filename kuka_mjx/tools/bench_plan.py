"""What one benchmark run measures (`Plan`: sizes and durations), the scenario each size runs,
and the targets and placeholders its report compares against (kuka_mjx.tools.bench)."""

from __future__ import annotations

import dataclasses

from kuka_mjx import perturbations as pert

# Targets of the foundation issue, at 1024 robots.
TARGET_VS_PYBULLET = 30.0
TARGET_VS_CMUJOCO = 0.40
SKIPPED_PYBULLET = "skipped (install .[compare])"
SKIPPED_PPO = "skipped (not in this plan)"


@dataclasses.dataclass(frozen=True)
class Plan:
    """Sizes and durations of one benchmark run."""

    env_robots: tuple[int, ...] = (1, 30, 1024, 4096)
    env_steps: int = 100  # steps per compiled call (one lax.scan)
    env_seconds: float = 4.0  # timed wall-clock per size, after compilation
    ppo_robots: int = 30
    ppo_updates_per_call: int = 4
    ppo_seconds: float = 15.0
    ppo_batched_runs: int = 17  # one seed of the paper's 17 scenarios in one program; 0: skip
    ppo_processes: bool = True  # one run per core in that many processes at once
    cmujoco_seconds: float = 4.0
    pybullet_seconds: float = 12.0  # long enough for several episodes (resets, scripted grasps)
    profile_robots: int = 1024
    arm_robots: int = 1024  # the kinematic (default) and the dynamic arm, measured side by side
    profile_steps: int = 50
    profile_seconds: float = 1.5
    # Parts of the breakdown to run (keys of `profile_parts`); None: all of them. Each costs
    # a compile, so the unit test picks a cheap few.
    profile_only: tuple[str, ...] | None = None
    ppo: bool = True  # the PPO section (its compile alone takes ~30-50 s)

    @classmethod
    def quick(cls) -> Plan:
        """The smoke test of `--quick`: 1 and 30 robots, short timings, the profile at 30 robots."""
        return cls(
            env_robots=(1, 30),
            env_steps=10,
            env_seconds=0.3,
            ppo_updates_per_call=1,
            ppo_seconds=0.5,
            ppo_batched_runs=2,
            cmujoco_seconds=0.3,
            pybullet_seconds=0.5,
            profile_robots=30,
            arm_robots=30,
            profile_steps=5,
            profile_seconds=0.2,
        )


def scenario_for(robots: int) -> pert.Scenario:
    """IV25 (25 robots with per-step observation noise) when it fits, else all clean."""
    return pert.scenario("IV25", robots=robots) if robots >= 25 else pert.scenario("base", robots=robots)
