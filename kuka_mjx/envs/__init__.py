"""Tasks (a file each, e.g. reach.py, its config and observations beside it: reach_config.py,
reach_observation.py), the arm (ik.py, arm.py), the C-MuJoCo twin and the Brax-style wrappers.

`make(name, config)` builds a registered task: a new task is one file plus one row here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from brax.envs.base import Env

from kuka_mjx.envs import reach

# name -> (env class, its default_config): what `make` and a task's config lookup need.
_REGISTRY: dict[str, tuple[Callable[..., Env], Callable[[], Any]]] = {
    "reach": (reach.ReachEnv, reach.default_config),
}
NAMES: tuple[str, ...] = tuple(_REGISTRY)


def make(name: str, config: Any = None) -> Env:
    """The task `name` with `config` (default: the task's default_config())."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}; expected one of {', '.join(NAMES)}")
    cls, default = _REGISTRY[name]
    return cls(config if config is not None else default())


def default_config(name: str) -> Any:
    """The default config of task `name`."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}; expected one of {', '.join(NAMES)}")
    return _REGISTRY[name][1]()
