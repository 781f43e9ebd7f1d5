"""Orbax checkpoints of the whole training state, each with a digest of its files.

The digest is written after orbax's atomic save, so a resume can tell a complete
checkpoint from one cut off (no digest: the previous one is used) or damaged later
(digest mismatch: an error)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp

from kuka_mjx.agents.ppo.train import PPO, TrainState
from kuka_mjx.runs.config import RunError, TrainConfig, config_from_json


def load_resumable(run_dir: Path) -> TrainConfig:
    """The config of a run that can be resumed, or a RunError saying why not."""
    if not (run_dir / "config.json").is_file():
        raise RunError(f"{run_dir} is not a run directory (no config.json)")
    try:
        config = config_from_json(run_dir)
    except (ValueError, TypeError, KeyError) as e:
        raise RunError(f"{run_dir}/config.json is corrupt: {e}") from e
    verified_step(run_dir)
    return config


def manager(run_dir: Path) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=2, create=True, enable_async_checkpointing=False)
    return ocp.CheckpointManager((run_dir / "checkpoints").absolute(), options=options)


def _digest(step_dir: Path) -> dict[str, str]:
    return {
        str(f.relative_to(step_dir)): hashlib.sha256(f.read_bytes()).hexdigest()
        for f in sorted(step_dir.rglob("*"))
        if f.is_file()
    }


def write_digest(run_dir: Path, step: int, mgr: ocp.CheckpointManager) -> None:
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


def verified_step(run_dir: Path, mgr: ocp.CheckpointManager | None = None) -> int:
    """The newest checkpoint whose files match the digest written when it was saved.

    A checkpoint without a digest was cut off between orbax's atomic save and the digest
    (a SIGKILL at that instant): the previous one is used. A digest that does not match
    means the files were damaged afterwards: that is an error, never silently skipped.
    Without `mgr` the step folders are listed directly, so nothing is created.
    """
    folder = run_dir / "checkpoints"
    if mgr is not None:
        steps = list(mgr.all_steps())
    elif folder.is_dir():
        steps = [int(d.name) for d in folder.iterdir() if d.is_dir() and d.name.isascii() and d.name.isdigit()]
    else:
        steps = []
    for step in sorted(steps, reverse=True):
        record = run_dir / "checkpoint_digests" / f"{step}.json"
        if not record.is_file():
            continue
        try:
            saved = json.loads(record.read_text())
        except (OSError, ValueError) as e:  # ValueError covers bad JSON and bad UTF-8
            reason = type(e).__name__
            raise RunError(f"{record} is corrupt ({reason}); delete it to resume from an older checkpoint") from e
        if saved != _digest(folder / str(step)):
            raise RunError(
                f"checkpoint {step} in {run_dir} is corrupt (its files changed since it was saved); "
                f"delete {run_dir / 'checkpoints' / str(step)} to resume from an older one"
            )
        return step
    raise RunError(f"{run_dir} has no complete checkpoint to resume from")


def saveable(ts: TrainState) -> dict[str, Any]:
    """The state as {leaf index: array}; orbax refuses zero-size arrays (MJX has some)."""
    return {str(i): x for i, x in enumerate(jax.tree.leaves(ts)) if x.size > 0}


def _restore(mgr: ocp.CheckpointManager, step: int, abstract: TrainState) -> TrainState:
    leaves, treedef = jax.tree.flatten(abstract)
    saved = mgr.restore(step, args=ocp.args.StandardRestore(saveable(abstract)))
    return treedef.unflatten([saved.get(str(i), jnp.zeros(x.shape, x.dtype)) for i, x in enumerate(leaves)])


def restore_newest(run_dir: Path, mgr: ocp.CheckpointManager, abstract: TrainState) -> TrainState:
    """The newest checkpoint whose digest matches, or a RunError saying why there is none."""
    step = verified_step(run_dir, mgr)
    try:
        return _restore(mgr, step, abstract)
    except Exception as e:  # orbax raises many types for a checkpoint it cannot read
        reason = str(e).splitlines()[0][:160]
        raise RunError(f"checkpoint {step} in {run_dir} cannot be restored ({type(e).__name__}: {reason})") from e


def restore_latest(run_dir: Path, algo: PPO, config: TrainConfig) -> TrainState:
    """The run's newest verified checkpoint as a TrainState of `algo` (for evaluation)."""
    abstract = jax.eval_shape(
        algo.init, jax.random.PRNGKey(config.seed), config.make_scenario().stacked(algo.env.observation_size)
    )
    return restore_newest(run_dir, manager(run_dir), abstract)


def index(tree: Any, i: int) -> Any:
    return jax.tree.map(lambda x: x[i], tree)
