"""What a run writes per evaluation: metrics.csv, timing.csv and TensorBoard events."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path
from typing import Any

from kuka_mjx.runs.config import TrainConfig, config_to_json

GROUPS = ("all", "clean", "perturbed")


EVAL_FIELDS = tuple(f"{g}_{m}" for g in GROUPS for m in ("score", "score_std", "success", "length"))


# The losses are means over the update's minibatches (Brax's names); policy_dist_mean_std is the policy's std.
LOSS_FIELDS = ("total_loss", "policy_loss", "v_loss", "entropy_loss", "policy_dist_mean_std")
TRAIN_FIELDS = ("train_episode_score", "train_success", "kl_mean", "learning_rate", "nonfinite_resets") + LOSS_FIELDS


METRIC_FIELDS = ("env_steps", "updates") + EVAL_FIELDS + TRAIN_FIELDS


def group_sizes(config: TrainConfig) -> dict[str, int]:
    """How many robots each reporting group of `config`'s scenario has (0: its metrics are nan)."""
    perturbed = int(config.make_scenario().perturbed_mask.sum())
    return {"all": config.robots, "clean": config.robots - perturbed, "perturbed": perturbed}


def to_row(values: dict[str, Any]) -> dict[str, Any]:
    row = {}
    for k in METRIC_FIELDS:
        v = float(values[k])
        row[k] = int(v) if k in ("env_steps", "updates") else f"{v:.6g}"
    return row


@dataclasses.dataclass
class RunFiles:
    """One run's directory and open writers."""

    path: Path
    config: TrainConfig
    rows: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    def start(self, resume_steps: int | None) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        if resume_steps is None:
            (self.path / "config.json").write_text(json.dumps(config_to_json(self.config), indent=2) + "\n")
            for name, fields in (
                ("metrics.csv", METRIC_FIELDS),
                ("timing.csv", ("env_steps", "wall_s", "steps_per_s")),
            ):
                with open(self.path / name, "w", newline="") as f:
                    csv.writer(f).writerow(fields)
            return
        # Rows after the checkpoint were produced by the interrupted process: drop them.
        for name in ("metrics.csv", "timing.csv"):
            with open(self.path / name, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["env_steps"]) <= resume_steps]
                fields = list(rows[0].keys()) if rows else None
            if fields is None:
                fields = list(METRIC_FIELDS) if name == "metrics.csv" else ["env_steps", "wall_s", "steps_per_s"]
            with open(self.path / name, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=fields)
                w.writeheader()
                w.writerows(rows)
            if name == "metrics.csv":
                self.rows = rows

    def append(self, row: dict[str, Any], wall_s: float, steps_per_s: float) -> None:
        with open(self.path / "metrics.csv", "a", newline="") as f:
            csv.DictWriter(f, fieldnames=METRIC_FIELDS).writerow(row)
        with open(self.path / "timing.csv", "a", newline="") as f:
            csv.writer(f).writerow([row["env_steps"], f"{wall_s:.2f}", f"{steps_per_s:.0f}"])
        self.rows.append(row)
        _tensorboard(self.path, row, skip={g for g, n in group_sizes(self.config).items() if n == 0})


def _tensorboard(path: Path, row: dict[str, Any], skip: set[str]) -> None:
    """Append the row to the run's TensorBoard events, leaving out the groups in `skip`: a group
    without robots (base has no perturbed ones) has only nan, which metrics.csv keeps."""
    from tensorboardX import SummaryWriter

    # One events file per evaluation, named by its step: tensorboardX names files by the
    # second, so two evaluations within one second would overwrite each other's file
    # (zero-padded: the names sort in step order).
    with SummaryWriter(str(path / "tb"), filename_suffix=f".{int(row['env_steps']):012d}") as w:
        for k in EVAL_FIELDS + TRAIN_FIELDS:
            if k.split("_")[0] not in skip:
                w.add_scalar(k, float(row[k]), int(row["env_steps"]))


def last_wall(run_dir: Path) -> str:
    with open(run_dir / "timing.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return rows[-1]["wall_s"] if rows else "0"
