"""Training runs on disk: the loop that drives `ppo.PPO`, and what a run leaves behind.

`train_runs` trains a batch of runs that share one compiled program (train.py passes a
batch of one; sweeps/ passes many seeds and scenarios) and writes each run's directory:

  config.json     everything needed to rerun it, package versions included
  metrics.csv     one row per evaluation: all / clean / perturbed groups (deterministic:
                  same seed, same machine, same file)
  timing.csv      wall-clock seconds and throughput per evaluation (not deterministic)
  tb/             TensorBoard events of the metrics
  checkpoints/    orbax checkpoints of the whole training state (atomic saves)
  curves.png      learning curves of both groups
  policy/         the exported policy (kuka_mjx.policy)
  final.json      the last evaluation, written when the run completes
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import functools
import hashlib
import importlib.metadata
import json
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from kuka_mjx import policy as policy_io
from kuka_mjx.ppo import PPO, TrainConfig, TrainState

GROUPS = ("all", "clean", "perturbed")
EVAL_FIELDS = tuple(f"{g}_{m}" for g in GROUPS for m in ("score", "score_std", "success", "length"))
TRAIN_FIELDS = ("train_episode_score", "train_success", "kl_mean", "learning_rate", "nonfinite_resets")
METRIC_FIELDS = ("env_steps", "updates") + EVAL_FIELDS + TRAIN_FIELDS
PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax", "orbax-checkpoint", "numpy")


def group_sizes(config: TrainConfig) -> dict[str, int]:
    """How many robots each reporting group of `config`'s scenario has (0: its metrics are nan)."""
    perturbed = int(config.make_scenario().perturbed_mask.sum())
    return {"all": config.robots, "clean": config.robots - perturbed, "perturbed": perturbed}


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


def load_resumable(run_dir: Path) -> TrainConfig:
    """The config of a run that can be resumed, or a RunError saying why not."""
    if not (run_dir / "config.json").is_file():
        raise RunError(f"{run_dir} is not a run directory (no config.json)")
    try:
        config = config_from_json(run_dir)
    except (ValueError, TypeError, KeyError) as e:
        raise RunError(f"{run_dir}/config.json is corrupt: {e}") from e
    _verified_step(run_dir, _checkpoints(run_dir))
    return config


def _checkpoints(run_dir: Path) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=2, create=True, enable_async_checkpointing=False)
    return ocp.CheckpointManager((run_dir / "checkpoints").absolute(), options=options)


def _digest(step_dir: Path) -> dict[str, str]:
    return {
        str(f.relative_to(step_dir)): hashlib.sha256(f.read_bytes()).hexdigest()
        for f in sorted(step_dir.rglob("*"))
        if f.is_file()
    }


def _write_digest(run_dir: Path, step: int, mgr: ocp.CheckpointManager) -> None:
    """Record the checkpoint's file hashes, so a damaged one is caught before orbax reads it."""
    folder = run_dir / "checkpoint_digests"
    folder.mkdir(exist_ok=True)
    tmp = folder / f"{step}.json.tmp"
    tmp.write_text(json.dumps(_digest(run_dir / "checkpoints" / str(step)), indent=1))
    tmp.replace(folder / f"{step}.json")
    kept = {f"{s}.json" for s in mgr.all_steps()}
    for old in folder.glob("*.json"):
        if old.name not in kept:  # its checkpoint was rotated out by max_to_keep
            old.unlink()


def _verified_step(run_dir: Path, mgr: ocp.CheckpointManager) -> int:
    """The newest checkpoint whose files match the digest written when it was saved.

    A checkpoint without a digest was cut off between orbax's atomic save and the digest
    (a SIGKILL at that instant): the previous one is used. A digest that does not match
    means the files were damaged afterwards: that is an error, never silently skipped.
    """
    for step in sorted(mgr.all_steps(), reverse=True):
        record = run_dir / "checkpoint_digests" / f"{step}.json"
        if not record.is_file():
            continue
        if json.loads(record.read_text()) != _digest(run_dir / "checkpoints" / str(step)):
            raise RunError(
                f"checkpoint {step} in {run_dir} is corrupt (its files changed since it was saved); "
                f"delete {run_dir / 'checkpoints' / str(step)} to resume from an older one"
            )
        return step
    raise RunError(f"{run_dir} has no complete checkpoint to resume from")


def _saveable(ts: TrainState) -> dict[str, Any]:
    """The state as {leaf index: array}; orbax refuses zero-size arrays (MJX has some)."""
    return {str(i): x for i, x in enumerate(jax.tree.leaves(ts)) if x.size > 0}


def _restore(mgr: ocp.CheckpointManager, step: int, abstract: TrainState) -> TrainState:
    leaves, treedef = jax.tree.flatten(abstract)
    saved = mgr.restore(step, args=ocp.args.StandardRestore(_saveable(abstract)))
    return treedef.unflatten([saved.get(str(i), jnp.zeros(x.shape, x.dtype)) for i, x in enumerate(leaves)])


def _restore_newest(run_dir: Path, mgr: ocp.CheckpointManager, abstract: TrainState) -> TrainState:
    """The newest checkpoint whose digest matches, or a RunError saying why there is none."""
    step = _verified_step(run_dir, mgr)
    try:
        return _restore(mgr, step, abstract)
    except Exception as e:  # orbax raises many types for a checkpoint it cannot read
        reason = str(e).splitlines()[0][:160]
        raise RunError(f"checkpoint {step} in {run_dir} cannot be restored ({type(e).__name__}: {reason})") from e


def restore_latest(run_dir: Path, algo: PPO, config: TrainConfig) -> TrainState:
    """The run's newest verified checkpoint as a TrainState of `algo` (for evaluation)."""
    abstract = jax.eval_shape(algo.init, jax.random.PRNGKey(config.seed), config.make_scenario().stacked())
    return _restore_newest(run_dir, _checkpoints(run_dir), abstract)


def _index(tree: Any, i: int) -> Any:
    return jax.tree.map(lambda x: x[i], tree)


def _to_row(values: dict[str, Any]) -> dict[str, Any]:
    row = {}
    for k in METRIC_FIELDS:
        v = float(values[k])
        row[k] = int(v) if k in ("env_steps", "updates") else f"{v:.6g}"
    return row


@dataclasses.dataclass
class _RunFiles:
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

    with SummaryWriter(str(path / "tb")) as w:
        for k in EVAL_FIELDS + TRAIN_FIELDS:
            if k.split("_")[0] not in skip:
                w.add_scalar(k, float(row[k]), int(row["env_steps"]))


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
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _progress(runs: list[_RunFiles], steps: int, total: int, rate: float, metrics: dict[str, np.ndarray]) -> str:
    eta = (total - steps) / max(rate, 1e-9)

    def success(group: str) -> str:  # a group with no robots (e.g. perturbed in `base`) is nan
        values = np.asarray(metrics[f"{group}_success"], float)
        return f"{np.nanmean(values):.2f}" if np.isfinite(values).any() else "-"

    label = runs[0].config.scenario if len(runs) == 1 else f"{len(runs)} runs"
    return (
        f"[{label}] steps {steps:,}/{total:,}  {rate * len(runs):,.0f} env-steps/s  ETA {eta:,.0f}s  "
        f"success clean {success('clean')} perturbed {success('perturbed')}  "
        f"score {np.nanmean(metrics['all_score']):.0f}"
    )


@functools.lru_cache(maxsize=4)
def _compiled(static_key: tuple[Any, ...]) -> tuple[PPO, Callable, Callable, Callable]:
    """The algorithm and its jitted, run-vmapped programs, shared by every batch of one config.

    Seed, scenario and magnitude are data, so runs differing only in them reuse the same
    compiled programs within a process (and the persistent compilation cache across).
    """
    algo = PPO(TrainConfig(**dict(static_key)))
    init = jax.jit(jax.vmap(algo.init))
    update = jax.jit(jax.vmap(algo.train_updates, in_axes=(0, None)))
    evaluate = jax.jit(jax.vmap(algo.evaluate))
    return algo, init, update, evaluate


def enable_compilation_cache(path: Path | None = None) -> None:
    """Reuse XLA programs across processes: a second `train.py` starts in seconds."""
    path = path or Path(os.environ.get("KUKA_MJX_CACHE", Path.home() / ".cache" / "kuka_mjx" / "xla"))
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def train_runs(
    configs: Sequence[TrainConfig],
    run_dirs: Sequence[Path],
    resume: bool = False,
    log: Callable[[str], None] = print,
) -> list[dict[str, float]]:
    """Train runs sharing one static config as one vmapped program; returns final metrics.

    Each run's perturbations and seed are data on the leading run axis. With `resume`,
    every run continues from its newest checkpoint (they must all be at the same step).
    Ctrl-C writes a checkpoint of every run before re-raising KeyboardInterrupt.
    """
    if len({c.static_key() for c in configs}) != 1:
        raise ValueError("runs batched together must differ only in scenario, magnitude and seed")
    cfg = configs[0]
    algo, init, update, evaluate = _compiled(cfg.static_key())
    perts = jax.tree.map(lambda *xs: jnp.stack(xs), *[c.make_scenario().stacked() for c in configs])
    keys = jnp.stack([jax.random.PRNGKey(c.seed) for c in configs])
    runs = [_RunFiles(Path(d), c) for d, c in zip(run_dirs, configs)]
    managers = [_checkpoints(r.path) for r in runs]

    t_start = time.perf_counter()
    if resume:
        abstract = jax.eval_shape(algo.init, keys[0], _index(perts, 0))
        restored = [_restore_newest(r.path, mgr, abstract) for r, mgr in zip(runs, managers)]
        if len({int(t.env_steps) for t in restored}) != 1:
            raise RunError("runs resumed together must be at the same step")
        ts = jax.tree.map(lambda *xs: jnp.stack(xs), *restored)
        for r in runs:
            r.start(int(restored[0].env_steps))
        log(f"resumed {len(runs)} run(s) at {int(restored[0].env_steps):,} env steps")
    else:
        ts = init(keys, perts)
        for r in runs:
            r.start(None)

    def checkpoint(ts: TrainState) -> None:
        for i, mgr in enumerate(managers):
            if mgr.latest_step() == int(ts.updates[i]):
                continue
            mgr.save(int(ts.updates[i]), args=ocp.args.StandardSave(_saveable(_index(ts, i))), force=True)
        for r, mgr, step in zip(runs, managers, ts.updates):
            mgr.wait_until_finished()
            _write_digest(r.path, int(step), mgr)

    evals_done = len(runs[0].rows)
    wall_base = float(_last_wall(runs[0].path)) if resume else 0.0
    complete = ts  # the newest state whose evaluation rows are all written
    with _StopOnCtrlC(log) as stop:
        try:
            while int(ts.updates[0]) < cfg.num_updates:
                n = min(cfg.updates_per_eval, cfg.num_updates - int(ts.updates[0]))
                steps_before, t0 = int(ts.env_steps[0]), time.perf_counter()
                ts, train_metrics = update(ts, n)
                eval_keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(keys, ts.updates[0])
                metrics = jax.device_get({**evaluate(ts, eval_keys), **train_metrics})
                steps = int(ts.env_steps[0])
                wall = wall_base + time.perf_counter() - t_start
                rate = (steps - steps_before) / (time.perf_counter() - t0)
                for i, r in enumerate(runs):
                    values = {k: v[i] for k, v in metrics.items()}
                    r.append(_to_row({**values, "env_steps": steps, "updates": ts.updates[i]}), wall, rate)
                complete = ts
                evals_done += 1
                log(_progress(runs, steps, cfg.num_updates * cfg.steps_per_update, rate, metrics))
                if evals_done % cfg.checkpoint_every == 0 or stop.requested:
                    checkpoint(ts)
                if stop.requested:
                    raise KeyboardInterrupt
        except KeyboardInterrupt:
            log("interrupted: checkpoint of the last completed evaluation written")
            checkpoint(complete)
            raise
    checkpoint(ts)
    finals = []
    for i, r in enumerate(runs):
        single = _index(ts, i)
        meta = {
            "observation_size": algo.env.observation_size,
            "action_size": algo.env.action_size,
            "hidden_sizes": list(cfg.policy_hidden),
            "activation": cfg.activation,
            "env": dataclasses.asdict(algo.env.config),
            "trained_on": {"scenario": r.config.scenario, "seed": r.config.seed, "env_steps": int(single.env_steps)},
        }
        policy_io.export(
            r.path / "policy", jax.device_get(single.params.policy), jax.device_get(single.normalizer), meta
        )
        plot_curves(r.path)
        final = {k: float(v) for k, v in r.rows[-1].items()}
        final["wall_s"] = wall_base + time.perf_counter() - t_start
        (r.path / "final.json").write_text(json.dumps(final, indent=2) + "\n")
        finals.append(final)
    return finals


class _StopOnCtrlC:
    """The first Ctrl-C asks the loop to stop after the current evaluation, so a checkpoint
    is never interrupted half-way; a second one interrupts at once."""

    def __init__(self, log: Callable[[str], None]):
        self.log = log
        self.requested = False
        self._previous: Any = None

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        self.log("Ctrl-C: stopping after the current evaluation (Ctrl-C again to stop now)")

    def __enter__(self) -> _StopOnCtrlC:
        if threading.current_thread() is threading.main_thread():  # signals reach only the main thread
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def _last_wall(run_dir: Path) -> str:
    with open(run_dir / "timing.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return rows[-1]["wall_s"] if rows else "0"
