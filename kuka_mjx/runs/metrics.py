"""What a run writes per evaluation: metrics.csv, timing.csv and TensorBoard events."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from kuka_mjx.runs.config import RunError, TrainConfig, config_to_json
from kuka_mjx.runs.rundir import naming, write_atomic

GROUPS = ("all", "clean", "perturbed")


EVAL_FIELDS = tuple(f"{g}_{m}" for g in GROUPS for m in ("score", "score_std", "success", "length"))


# The losses are means over the update's minibatches (Brax's names); policy_dist_mean_std is the policy's std.
LOSS_FIELDS = ("total_loss", "policy_loss", "v_loss", "entropy_loss", "policy_dist_mean_std")
TRAIN_FIELDS = ("train_episode_score", "train_success", "kl_mean", "learning_rate", "nonfinite_resets") + LOSS_FIELDS


METRIC_FIELDS = ("env_steps", "updates") + EVAL_FIELDS + TRAIN_FIELDS
CSV_FIELDS: dict[str, tuple[str, ...]] = {
    "metrics.csv": METRIC_FIELDS,
    "timing.csv": ("env_steps", "wall_s", "steps_per_s"),
}


def group_sizes(config: TrainConfig) -> dict[str, int]:
    """How many robots each reporting group of `config`'s scenario has (0: its metrics are nan)."""
    return config.make_scenario().group_sizes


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
        """Write the new run's config.json and CSV headers; or, resuming from the checkpoint at
        `resume_steps`, cut metrics.csv and timing.csv back to it (call `reconcile` first)."""
        self.path.mkdir(parents=True, exist_ok=True)
        if resume_steps is None:
            write_atomic(self.path / "config.json", json.dumps(config_to_json(self.config), indent=2) + "\n")
            for name, fields in CSV_FIELDS.items():
                write_atomic(self.path / name, _csv_text(fields, []))
            return
        for name, (fields, rows) in self.reconcile(resume_steps).items():
            # Atomic: a crash during this rewrite leaves the previous file, which the next resume cuts again.
            write_atomic(self.path / name, _csv_text(fields, rows))
            if name == "metrics.csv":
                self.rows = rows
        self._rebuild_tensorboard()

    def _rebuild_tensorboard(self) -> None:
        """tb/ written again from metrics.csv's kept rows: the interrupted process may have left events
        past the checkpoint (duplicates once resumed) or a file cut off mid-write. One file per row,
        as `append` writes them; metrics.csv is the record, tb/ a view of it."""
        tb = self.path / "tb"
        with naming(tb):
            for f in tb.glob("events.out.tfevents.*") if tb.is_dir() else []:
                f.unlink()
            skip = {g for g, n in group_sizes(self.config).items() if n == 0}
            for row in self.rows:
                _tensorboard(self.path, row, skip)

    def reconcile(self, resume_steps: int) -> dict[str, tuple[list[str], list[dict[str, str]]]]:
        """Each CSV's header and the rows the checkpoint at `resume_steps` accounts for; writes nothing.

        Rows after the checkpoint were written by the interrupted process and are dropped. The
        rows kept must be exactly the evaluations up to the checkpoint: a missing or damaged
        row is a RunError naming the file, never a silently shorter history.
        """
        expected = [s for s in eval_steps(self.config) if s <= resume_steps]
        out = {}
        for name, fields in CSV_FIELDS.items():
            header, rows = read_rows(self.path / name, fields)
            kept = [r for r in rows if int(r["env_steps"]) <= resume_steps]
            have = [int(r["env_steps"]) for r in kept]
            if have != expected:
                missing = sorted(set(expected) - set(have))
                what = f"no row at env step {missing[0]:,}" if missing else f"rows at env steps {have}"
                raise RunError(
                    f"{self.path / name} does not match the checkpoint at {resume_steps:,} env steps ({what}; "
                    f"expected one row per evaluation at {expected}); it cannot be resumed"
                )
            out[name] = (header, kept)
        return out

    def append(self, row: dict[str, Any], wall_s: float, steps_per_s: float) -> None:
        # Append-only: a crash mid-write leaves a last line without its newline, which
        # read_rows drops (that row's checkpoint was not written yet either).
        with naming(self.path / "metrics.csv"), open(self.path / "metrics.csv", "a", newline="") as f:
            csv.DictWriter(f, fieldnames=METRIC_FIELDS, lineterminator="\n").writerow(row)
        with naming(self.path / "timing.csv"), open(self.path / "timing.csv", "a", newline="") as f:
            csv.writer(f, lineterminator="\n").writerow([row["env_steps"], f"{wall_s:.2f}", f"{steps_per_s:.0f}"])
        self.rows.append(row)
        with naming(self.path / "tb"):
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


def eval_steps(config: TrainConfig) -> list[int]:
    """The env steps at which the loop evaluates `config` (and so writes a row and a checkpoint)."""
    steps, updates = [], 0
    while updates < config.num_updates:
        updates += min(config.updates_per_eval, config.num_updates - updates)
        steps.append(updates * config.steps_per_update)
    return steps


def _csv_text(fields: Sequence[str], rows: Sequence[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def read_rows(path: Path, fields: Sequence[str]) -> tuple[list[str], list[dict[str, str]]]:
    """(header, rows) of a CSV written by `RunFiles`; a RunError naming the file if it is unusable.

    A last line without its newline was cut off mid-append (a crash after the row's
    evaluation, before its checkpoint) and is dropped; every other row must be whole, with a
    number in every column. The header may hold more columns than `fields` (older runs fewer
    losses), but never fewer.
    """
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise RunError(f"{path} is missing; the run cannot be resumed") from None
    except (OSError, UnicodeDecodeError) as e:
        raise RunError(f"{path} cannot be read ({getattr(e, 'strerror', None) or 'not text'})") from None
    lines = text.split("\n")[:-1]  # the last piece is '' after a final newline, else a partial row
    table = list(csv.reader(lines))
    if not table or not set(("env_steps",)) <= set(table[0]) or len(set(table[0])) != len(table[0]):
        raise RunError(f"{path} is corrupt (no valid header); the run cannot be resumed")
    header = table[0]
    required = [f for f in fields if f in ("env_steps", "updates", "wall_s")]
    if not set(required) <= set(header):
        raise RunError(f"{path} is corrupt (its header lacks {sorted(set(required) - set(header))})")
    rows = []
    for i, cells in enumerate(table[1:], 2):
        try:
            if len(cells) != len(header):
                raise ValueError
            for c in cells:
                float(c)
            row = dict(zip(header, cells))
            if str(int(row["env_steps"])) != row["env_steps"]:
                raise ValueError
        except ValueError:
            raise RunError(f"{path} is corrupt (line {i} is not a whole row of numbers); cannot resume") from None
        rows.append(row)
    return header, rows


def last_wall(run_dir: Path) -> str:
    """The wall-clock seconds of timing.csv's last row ('0' when it has none)."""
    _, rows = read_rows(run_dir / "timing.csv", CSV_FIELDS["timing.csv"])
    return rows[-1]["wall_s"] if rows else "0"
