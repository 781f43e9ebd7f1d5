"""Training runs on disk: config, checkpoints, metrics, plots and the loop that drives a learner (kuka_mjx.agents).

`from kuka_mjx import runs` gives the public API of the submodules in one namespace. The
names load lazily, so `kuka_mjx.agents` may import `kuka_mjx.runs.config` without pulling in
the loop (which imports the agent back).
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "enable_compilation_cache": "cache",
    "load_config": "checkpoint",
    "load_resumable": "checkpoint",
    "restore_latest": "checkpoint",
    "DEFAULT_PRESET": "config",
    "PRESETS": "config",
    "RunError": "config",
    "TrainConfig": "config",
    "check_new_run_dir": "config",
    "config_from_json": "config",
    "config_to_json": "config",
    "default_out_dir": "config",
    "is_complete": "config",
    "train_runs": "loop",
    "EVAL_FIELDS": "metrics",
    "GROUPS": "metrics",
    "METRIC_FIELDS": "metrics",
    "TRAIN_FIELDS": "metrics",
    "group_sizes": "metrics",
    "plot_curves": "plots",
    "check_writable_dir": "rundir",
    "check_writable_file": "rundir",
    "lock_runs": "rundir",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'kuka_mjx.runs' has no attribute {name!r}")
    return getattr(importlib.import_module(f"kuka_mjx.runs.{_WHERE[name]}"), name)
