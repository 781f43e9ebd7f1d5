"""A run's config on disk (config.json, with package versions) and its directory rules."""

from __future__ import annotations

import dataclasses
import datetime
import importlib.metadata
import json
from pathlib import Path
from typing import Any

from kuka_mjx import perturbations as pert
from kuka_mjx.envs.reach import IIWA14_MAX_JOINT_SPEED, ReachConfig


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run. Defaults: the paper's released configuration where Brax allows,
    except the network width (the `paper` preset restores it; README, "Learning")."""

    scenario: str = "IV25"
    robots: int = 30
    magnitude: float | None = None
    seed: int = 0
    total_steps: int = 4_000_000
    action_mode: str = "full"
    max_episode_steps: int = 1200
    max_joint_speed: tuple[float, ...] = IIWA14_MAX_JOINT_SPEED
    # PPO (the paper: TF-Agents KL-penalty PPO; here Brax's clipped PPO, see README)
    learning_rate: float = 1e-4
    adaptive_kl: bool = True  # Brax's ADAPTIVE_KL schedule, nearest to the paper's KL target
    desired_kl: float = 0.01
    max_learning_rate: float = 1e-2  # ceiling of the adaptive schedule (Brax's default)
    discounting: float = 0.995
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    entropy_cost: float = 0.0
    reward_scaling: float = 0.01  # rewards of +-1000 would swamp a (40, 20) value net
    max_grad_norm: float = 1.0
    unroll_length: int = 20
    unrolls_per_update: int = 8  # sequences per robot per update
    num_minibatches: int = 4
    update_epochs: int = 4
    # Wider than the paper's (40, 20) (`--preset paper`): on `base`, six seeds of those ended
    # at 0.77 mean success, one never learning; (64, 64) at 0.95 (README, "Learning").
    policy_hidden: tuple[int, ...] = (64, 64)
    value_hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    init_log_std: float = -1.0
    # Scale of the policy's output layer at init: near zero, so the first policy does not
    # push every robot's (unobserved, accumulating) target off to one workspace corner.
    init_mean_scale: float = 0.01
    # evaluation and bookkeeping
    eval_every: int = 400_000  # env steps
    eval_episodes: int = 2  # deterministic episodes per robot per evaluation
    checkpoint_every: int = 1  # evaluations

    @property
    def steps_per_update(self) -> int:
        return self.robots * self.unroll_length * self.unrolls_per_update

    @property
    def num_updates(self) -> int:
        return max(1, -(-self.total_steps // self.steps_per_update))

    @property
    def updates_per_eval(self) -> int:
        return max(1, min(self.num_updates, round(self.eval_every / self.steps_per_update)))

    def reach_config(self) -> ReachConfig:
        return ReachConfig(
            action_mode=self.action_mode,  # type: ignore[arg-type]
            max_episode_steps=self.max_episode_steps,
            max_joint_speed=self.max_joint_speed,
        )

    def make_scenario(self) -> pert.Scenario:
        return pert.scenario(self.scenario, self.robots, self.magnitude)

    def static_key(self) -> tuple[Any, ...]:
        """What must agree for runs to share one compiled program (all but seed/scenario)."""
        d = dataclasses.asdict(self)
        for k in ("scenario", "magnitude", "seed"):
            d.pop(k)
        return tuple(sorted(d.items()))


PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    # Every hyperparameter the paper gives, its (40, 20) networks included.
    "paper": {"policy_hidden": (40, 20), "value_hidden": (40, 20)},
    # Tuned on `base`: the default algorithm on half the budget (README, "Learning"):
    # a faster look, not the paper's protocol.
    "fast": {"total_steps": 2_000_000},
}

DEFAULT_PRESET = "default"


PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax", "orbax-checkpoint", "numpy")


class RunError(Exception):
    """A run directory that cannot be used as asked (exists, no checkpoint, mismatch)."""


def default_out_dir(config: TrainConfig, root: Path = Path("runs")) -> Path:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return root / f"{config.scenario}-s{config.seed}-{stamp}"


def config_to_json(config: TrainConfig) -> dict[str, Any]:
    return {
        "config": dataclasses.asdict(config),
        "versions": {p: importlib.metadata.version(p) for p in PACKAGES},
    }


def config_from_json(path: Path) -> TrainConfig:
    raw = json.loads((path / "config.json").read_text())["config"]
    fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in raw.items() if k in fields}
    return TrainConfig(**kwargs)


def is_complete(run_dir: Path) -> bool:
    return (run_dir / "final.json").is_file()


def check_new_run_dir(run_dir: Path) -> None:
    if run_dir.exists() and any(run_dir.iterdir()):
        raise RunError(f"{run_dir} already exists and is not empty; pass --resume {run_dir} or choose another --out")
