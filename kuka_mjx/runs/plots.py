"""A run's learning curves (curves.png) from its metrics.csv."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from kuka_mjx.runs.config import config_from_json
from kuka_mjx.runs.metrics import group_sizes
from kuka_mjx.runs.rundir import replace_atomic


def plot_curves(run_dir: Path, title: str | None = None) -> Path:
    """curves.png: score and success of the clean and the perturbed group vs env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(run_dir / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    config = config_from_json(run_dir)
    sizes = group_sizes(config)
    steps = np.array([float(r["env_steps"]) for r in rows])
    fig, (ax_s, ax_r) = plt.subplots(1, 2, figsize=(10, 3.6))
    for group, color in (("clean", "tab:blue"), ("perturbed", "tab:red")):
        mean = np.array([float(r[f"{group}_score"]) for r in rows])
        if not np.isfinite(mean).any():
            continue
        std = np.array([float(r[f"{group}_score_std"]) for r in rows])
        ax_s.plot(steps, mean, color=color, label=f"{group} ({sizes[group]} robots)")
        ax_s.fill_between(steps, mean - std, mean + std, color=color, alpha=0.2)
        ax_r.plot(steps, [float(r[f"{group}_success"]) for r in rows], color=color, label=group)
    ax_s.set(xlabel="environment steps", ylabel="episode score (mean ± std)")
    ax_r.set(xlabel="environment steps", ylabel="success rate", ylim=(-0.02, 1.02))
    ax_s.legend(loc="lower right", fontsize=8)
    n_pert = sizes["perturbed"]
    fig.suptitle(title or f"{config.scenario}: {n_pert} of {config.robots} robots perturbed (seed {config.seed})")
    fig.tight_layout()
    out = run_dir / "curves.png"
    replace_atomic(out, lambda tmp: fig.savefig(tmp, dpi=110))
    plt.close(fig)
    return out
