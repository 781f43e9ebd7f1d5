"""A run's config (TrainConfig = run settings + the task's ReachConfig + PPOConfig), presets,
config.json (with package versions) and the run directory's rules."""

from __future__ import annotations

import dataclasses
import datetime
import functools
import importlib.metadata
import json
import platform
import re
import subprocess
from pathlib import Path
from typing import Any

from kuka_mjx import agents, envs, validate
from kuka_mjx import perturbations as pert
from kuka_mjx.agents.ppo.config import PPOConfig
from kuka_mjx.envs.reach import ReachConfig, check_fields
from kuka_mjx.runs.rundir import RunError  # noqa: F401 (re-exported: the runs' one error type)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run: which robots and scenario, how long, how it is evaluated, plus the
    task's config (`env`, a ReachConfig: its defaults are the task's own) and PPO's (`ppo`).

    Options and presets name fields flat (`max_episode_steps`, `policy_hidden`): every name
    belongs to exactly one of the three parts, and `of` / `with_fields` / `get` find it.
    """

    scenario: str = "IV25"
    robots: int = 30
    magnitude: float | None = None
    # Named default magnitudes (perturbations.MAGNITUDE_SETS): "paper" (its text) or "code" (its
    # released code). Absent from config.json files written before it: "paper", what they ran.
    magnitudes: str = pert.DEFAULT_MAGNITUDES
    # perturbations.OFFSETS: "same" (the paper's: every perturbed robot of a term alike) or
    # "per-robot" (each its own signs). Absent from older config.json: "same", what they ran.
    offsets: str = pert.DEFAULT_OFFSETS
    seed: int = 0
    total_steps: int = 4_000_000
    eval_every: int = 400_000  # env steps
    eval_episodes: int = 2  # deterministic episodes per robot per evaluation
    checkpoint_every: int = 1  # evaluations
    # The learner (kuka_mjx.agents.AGENTS): "ppo", one policy shared by every robot, or
    # "independent", one per robot. Absent from config.json files before it: "ppo", what they ran.
    agent: str = "ppo"
    # The task (kuka_mjx.envs.NAMES); its config is `env`. Absent from older config.json: "reach".
    task: str = "reach"
    env: ReachConfig = dataclasses.field(default_factory=ReachConfig)
    ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)

    @classmethod
    def of(cls, **fields: Any) -> TrainConfig:
        """The defaults with `fields` (flat names) replaced."""
        return cls().with_fields(**fields)

    def with_fields(self, **fields: Any) -> TrainConfig:
        """A copy with `fields` (flat names, e.g. max_episode_steps=150) replaced."""
        parts: dict[str, dict[str, Any]] = {"": {}, "env": {}, "ppo": {}}
        for name, value in fields.items():
            if name not in _PART:
                raise TypeError(f"TrainConfig has no field {name!r}")
            parts[_PART[name]][name] = value
        return dataclasses.replace(
            self,
            **parts[""],
            env=dataclasses.replace(self.env, **parts["env"]),
            ppo=dataclasses.replace(self.ppo, **parts["ppo"]),
        )

    def get(self, name: str) -> Any:
        """A field's value by its flat name."""
        part = _PART[name]
        return getattr(getattr(self, part) if part else self, name)

    def flat(self) -> dict[str, Any]:
        """Every field by its flat name."""
        return {name: self.get(name) for name in _PART}

    @property
    def steps_per_update(self) -> int:
        return self.robots * self.ppo.unroll_length * self.ppo.unrolls_per_update

    @property
    def num_updates(self) -> int:
        return max(1, -(-self.total_steps // self.steps_per_update))

    @property
    def updates_per_eval(self) -> int:
        return max(1, min(self.num_updates, round(self.eval_every / self.steps_per_update)))

    def make_scenario(self) -> pert.Scenario:
        return pert.scenario(self.scenario, self.robots, self.magnitude, self.magnitudes, self.offsets)

    def check(self) -> None:
        """Every field of its declared type, every number and name the commands take within its bound
        (validate.CONFIG_BOUNDS), the task's and the agent's own checks; ValueError or TypeError."""
        for flag, (field, lo, hi) in validate.CONFIG_BOUNDS.items():  # first: their messages name the option
            validate.whole(flag, self.get(field), lo, hi)
        validate.check_types(self.flat(), field_types())
        check_fields(dataclasses.asdict(self.env))
        if self.agent not in agents.NAMES:
            raise ValueError(f"agent must be one of {', '.join(agents.NAMES)}, got {self.agent!r}")
        agents.AGENTS[self.agent].check(self.ppo)
        validate.name("--scenario", self.scenario)
        if self.task not in envs.NAMES:
            raise ValueError(f"task must be one of {', '.join(envs.NAMES)}, got {self.task!r}")
        if self.magnitude is not None:  # each kind's own bound is the scenario's check, below
            validate.real("--magnitude", self.magnitude, 0.0, pert.MAX_ANY_MAGNITUDE)
        self.make_scenario()  # unknown scenario or magnitude set, more perturbed robots than robots

    def static_key(self) -> TrainConfig:
        """What must agree for runs to share one compiled program: all but seed and scenario (its
        perturbations, magnitudes included, are data)."""
        return dataclasses.replace(
            self,
            scenario="base",
            magnitude=None,
            magnitudes=pert.DEFAULT_MAGNITUDES,
            offsets=pert.DEFAULT_OFFSETS,
            seed=0,
        )


_TOP = tuple(f.name for f in dataclasses.fields(TrainConfig) if f.name not in ("env", "ppo"))
# flat name -> the part that holds it ("" for TrainConfig's own fields)
_PART: dict[str, str] = {
    **{n: "" for n in _TOP},
    **{f.name: "env" for f in dataclasses.fields(ReachConfig)},
    **{f.name: "ppo" for f in dataclasses.fields(PPOConfig)},
}
assert len(_PART) == len(_TOP) + len(dataclasses.fields(ReachConfig)) + len(dataclasses.fields(PPOConfig)), (
    "a field name is shared between TrainConfig, ReachConfig and PPOConfig"
)


def make_algo(config: TrainConfig) -> agents.Agent:
    """The learner of `config` (config.agent) on its task (config.task, envs.make), evaluating config.eval_episodes."""
    return agents.AGENTS[config.agent](config.ppo, envs.make(config.task, config.env), config.eval_episodes,
                                       config.total_steps)  # fmt: skip


PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    # Every hyperparameter the paper gives, its (40, 20) networks included.
    "paper": {"policy_hidden": (40, 20), "value_hidden": (40, 20)},  # flat names: TrainConfig.with_fields
    # Tuned on `base`: the default algorithm on half the budget (README, "Learning"):
    # a faster look, not the paper's protocol.
    "fast": {"total_steps": 2_000_000},
    # Advantages normalised per robot (a perturbed minority should not steer the policy: docs/results.md).
    "robot-advantages": {"advantage_normalization": "robot"},
    # The perturbed group's transitions weigh as much as the clean group's (docs/results.md: the
    # minority's experience, not its information, is what OF5's plain policy lacks).
    "balanced-groups": {"group_weighting": "balanced"},
    # One policy per robot, nothing shared (the dose study's control: what sharing does).
    "independent": {"agent": "independent"},
}

DEFAULT_PRESET = "default"


PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax", "orbax-checkpoint", "numpy")


def default_out_dir(config: TrainConfig, root: Path = Path("runs")) -> Path:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return root / f"{config.scenario}-s{config.seed}-{stamp}"


def config_to_json(config: TrainConfig) -> dict[str, Any]:
    """config.json's document. Readers use "config" only: "versions" (absent from old files,
    and growing over time) only records what ran."""
    return {"config": dataclasses.asdict(config), "versions": versions()}


def versions() -> dict[str, str | None]:
    """What produced a run: kuka_mjx's version, its git commit (None outside a git checkout),
    Python's version and the numerical packages'."""
    return {
        "kuka_mjx": importlib.metadata.version("kuka_mjx"),
        "git_commit": git_commit(),
        "python": platform.python_version(),
        **{p: importlib.metadata.version(p) for p in PACKAGES},
    }


@functools.cache
def git_commit() -> str | None:
    """HEAD of the git checkout kuka_mjx is imported from (an editable install), with "-dirty"
    when tracked files differ from it; None for an installed package or without git."""
    root = Path(__file__).resolve().parents[2]
    try:
        top = subprocess.run(["git", "-C", str(root), "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, timeout=10)  # fmt: skip
        if top.returncode != 0 or Path(top.stdout.strip()).resolve() != root:  # some other repository's
            return None
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)  # fmt: skip
        dirty = subprocess.run(["git", "-C", str(root), "diff", "--quiet", "HEAD", "--"], capture_output=True,
                               timeout=30)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    commit = head.stdout.strip()
    if head.returncode != 0 or not re.fullmatch(r"[0-9a-f]{40}", commit):
        return None
    return commit + ("-dirty" if dirty.returncode == 1 else "")


def config_from_json(path: Path) -> TrainConfig:
    """The run's config.json: nested (env, ppo) as written now, or flat as round one wrote it (docs/ holds such files).

    Every field must have its declared type (TypeError naming it otherwise): a damaged file
    must not reach the algorithm as, say, robots="x" or a dict of layer sizes.
    """
    doc = json.loads((path / "config.json").read_text())
    raw = doc.get("config") if isinstance(doc, dict) else None
    if not isinstance(raw, dict):
        raise TypeError("its 'config' is not an object")
    parts = [raw, raw.get("env", {}), raw.get("ppo", {})]  # a flat config has neither
    if not all(isinstance(part, dict) for part in parts):
        raise TypeError("its 'env' or 'ppo' is not an object")
    flat = {k: v for part in parts for k, v in part.items() if k in _PART}
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in flat.items()}
    validate.check_types(fields, field_types())
    return TrainConfig.of(**fields)


@functools.cache
def field_types() -> dict[str, Any]:
    """Each flat field's declared type (Literal choices included)."""
    hints = validate.declared_types(TrainConfig, ReachConfig, PPOConfig)
    return {name: hints[name] for name in _PART}


def is_complete(run_dir: Path) -> bool:
    return (run_dir / "final.json").is_file()


def check_new_run_dir(run_dir: Path) -> None:
    if run_dir.exists() and any(run_dir.iterdir()):
        raise RunError(f"{run_dir} already exists and is not empty; pass --resume {run_dir} or choose another --out")
