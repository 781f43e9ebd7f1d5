"""Orbax checkpoints of the whole training state, each with a digest of its files.

The digest is written after orbax's atomic save, so a resume can tell a complete
checkpoint from one cut off (no digest: the previous one is used) or damaged later
(digest mismatch: an error)."""

from __future__ import annotations

import contextlib
import errno
import gc
import hashlib
import io
import json
import logging
import os
import re
import shutil
import sys
import tempfile
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp

from kuka_mjx.agents import Agent
from kuka_mjx.agents.ppo.train import TrainState
from kuka_mjx.runs.config import RunError, TrainConfig, config_from_json
from kuka_mjx.runs.rundir import write_atomic


def load_resumable(run_dir: Path) -> TrainConfig:
    """The config of a run that can be resumed, or a RunError saying why not."""
    config = load_config(run_dir)
    verified_step(run_dir)
    return config


def load_config(run_dir: Path) -> TrainConfig:
    """The run's config.json, checked as a resume checks it (its checkpoints are not looked at)."""
    if not (run_dir / "config.json").is_file():
        raise RunError(f"{run_dir} is not a run directory (no config.json)")
    try:
        config = config_from_json(run_dir)
        config.check()  # types, choices and the bounds every option has: robots=10**12 would not fit in memory
    except (OSError, ValueError, TypeError, KeyError) as e:  # ValueError covers bad JSON and bad UTF-8
        raise RunError(f"{run_dir / 'config.json'} is corrupt ({e}); it cannot be resumed or evaluated") from e
    return config


def manager(run_dir: Path) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=2, create=True, enable_async_checkpointing=False)
    # Orbax reads every step's metadata here and logs (absl, ERROR) one it cannot parse, then
    # carries on: the step used is checked against its digest, and a failure is one RunError
    # line, which such a log on stderr would turn into several.
    with _quiet("absl"):
        return ocp.CheckpointManager((run_dir / "checkpoints").absolute(), options=options)


@contextlib.contextmanager
def _quiet(*loggers: str) -> Iterator[None]:
    """Orbax reports through absl (and asyncio, for its failed writes' futures) on stderr; every
    failure it reports reaches us as an exception, which a command turns into its one line."""
    held = [(logging.getLogger(n), logging.getLogger(n).level) for n in loggers]
    for logger, _ in held:
        logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for logger, level in held:
            logger.setLevel(level)


@contextlib.contextmanager
def _held_stderr() -> Iterator[None]:
    """Standard error (the file descriptor and sys.stderr) held while orbax writes: for a failed
    write its tensorstore threads print tracebacks ("Event loop is closed") past any Python
    handler. Replayed when the block succeeds; dropped, once they stop coming, when it fails
    (its exception is the report)."""
    sys.stderr.flush()
    python = io.StringIO()
    with tempfile.TemporaryFile() as held, contextlib.redirect_stderr(python) as _:
        saved = os.dup(2)
        os.dup2(held.fileno(), 2)

        def size() -> int:
            return os.fstat(held.fileno()).st_size + len(python.getvalue())

        ok = False
        try:
            yield
            ok = True
        finally:
            quiet_for, waited = 0.0, 0.0
            while not ok and quiet_for < 0.5 and waited < 5.0:  # the failed writes' threads finish
                before = size()
                time.sleep(0.05)
                waited += 0.05
                quiet_for = quiet_for + 0.05 if size() == before else 0.0
            if not ok:
                with warnings.catch_warnings():
                    # the failed write's unstarted coroutines warn when collected: the exception reports it
                    warnings.filterwarnings("ignore", "coroutine .* was never awaited", RuntimeWarning)
                    gc.collect()  # orbax's failed futures log "exception was never retrieved" when collected
            os.dup2(saved, 2)
            os.close(saved)
            if ok:
                held.seek(0)
                os.write(2, held.read())
    if ok:
        sys.stderr.write(python.getvalue())


def save(mgr: ocp.CheckpointManager, run_dir: Path, step: int, tree: dict[str, Any]) -> None:
    """Save `tree` as checkpoint `step`. A failed write (a full disk: orbax raises tensorstore's
    ValueError "RESOURCE_EXHAUSTED ... os_error_code=28") is an OSError naming the checkpoint,
    with orbax's temporary folder removed and nothing on stderr; the checkpoint before stays the
    newest complete one (orbax renames a step into place only once it is whole, and its digest
    comes after)."""
    path = run_dir / "checkpoints" / str(step)
    try:
        with _quiet("absl", "asyncio"), _held_stderr():
            code = None
            try:
                mgr.save(step, args=ocp.args.StandardSave(tree), force=True)
                mgr.wait_until_finished()
            except (OSError, ValueError) as e:
                found = re.search(r"os_error_code='?([0-9]+)", str(e))
                code = e.errno if isinstance(e, OSError) and e.errno else int(found[1]) if found else errno.EIO
            if code is not None:  # raised outside the except clause: orbax's error and its futures can be collected
                raise OSError(code, os.strerror(code), str(path))
    except OSError:
        # Removed only once _held_stderr has waited out the failed write's threads: removed before,
        # while one still wrote, the folder was once left behind (a fresh clone's disk-full test).
        for tmp in path.parent.glob(f"{step}.orbax-checkpoint-tmp*"):
            _remove_tree(tmp)
        raise


def _remove_tree(folder: Path, attempts: int = 20) -> None:
    """shutil.rmtree, again while a straggling writer thread still adds files (0.05 s apart)."""
    for _ in range(attempts):
        shutil.rmtree(folder, ignore_errors=True)
        if not folder.exists():
            return
        time.sleep(0.05)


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
    write_atomic(folder / f"{step}.json", json.dumps(_digest(run_dir / "checkpoints" / str(step)), indent=1))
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
        try:
            files = _digest(folder / str(step))
        except OSError as e:
            raise RunError(f"checkpoint {step} in {run_dir} cannot be read ({e.strerror}: {e.filename})") from e
        if saved != files:
            raise RunError(
                f"checkpoint {step} in {run_dir} is corrupt (its files changed since it was saved); "
                f"delete {run_dir / 'checkpoints' / str(step)} to resume from an older one"
            )
        return step
    raise RunError(f"{run_dir} has no complete checkpoint to resume from")


def leaf_name(path: tuple[Any, ...]) -> str:
    """A leaf's place in the state, e.g. `env_state.info.perturbation.obs_offset`."""
    parts = []
    for key in path:
        for attr in ("name", "key", "idx"):  # GetAttrKey, DictKey, SequenceKey / FlattenedIndexKey
            if hasattr(key, attr):
                parts.append(str(getattr(key, attr)))
                break
        else:
            parts.append(str(key))
    return ".".join(parts)


def saveable(ts: TrainState) -> dict[str, Any]:
    """The state as {leaf name: array}; orbax refuses zero-size arrays (MJX has some).

    Named leaves, not positions: a later version that adds a field to the state (a new
    perturbation kind, say) can still restore this checkpoint, the new leaf taking its default.
    """
    return {leaf_name(path): x for path, x in jax.tree_util.tree_flatten_with_path(ts)[0] if x.size > 0}


# The first checkpoints (before 2026-12-15's named leaves) keyed leaves by position.
_TAIL = 3  # rng, env_steps, updates: the TrainState fields after env_state
# The environment-state leaves the error kinds (docs/kinds) added (the Perturbation's fields after
# `perturbed`, the readings' error, the latency buffers). A positional checkpoint written before
# them holds every other env leaf in today's order, so it maps leaf for leaf once these are left
# out; they restore as zeros, which is what a robot of the paper's kinds carries.
ISSUE13_ENV_LEAVES = frozenset(
    f"env_state.info.{name}"
    for name in (
        "encoder_error", "obs_history", "action_history",
        *(f"perturbation.{field}" for field in (
            "enc_offset", "enc_noise_low", "enc_noise_high", "gain_offset", "gain_noise_low", "gain_noise_high",
            "base_offset", "obs_delay", "act_delay",
        )),
    )
)  # fmt: skip


def _restore(mgr: ocp.CheckpointManager, step: int, abstract: TrainState, resume: bool) -> TrainState:
    paths, treedef = jax.tree_util.tree_flatten_with_path(abstract)
    names = [leaf_name(p) for p, _ in paths]
    saved = mgr.restore(step, args=ocp.args.StandardRestore())
    if all(k.isdigit() for k in saved):
        saved = _from_positions(saved, abstract, names, resume)
    missing = [n for n, (_, x) in zip(names, paths) if n not in saved and x.size > 0]
    if any(not n.startswith("env_state.") for n in missing):
        raise RunError(f"the checkpoint has no {missing[0]}: it was written for another network or optimiser")
    leaves = []
    for name, (_, x) in zip(names, paths):
        value = saved.get(name)
        if value is None:
            # A field a later version added to the environment state: zeros are its clean,
            # empty value (no error, an empty history), so the run goes on as it was.
            leaves.append(jnp.zeros(x.shape, x.dtype))
        elif tuple(value.shape) != tuple(x.shape) and name.startswith("env_state.") and not resume:
            leaves.append(jnp.zeros(x.shape, x.dtype))  # evaluation never reads the episode state
        elif tuple(value.shape) != tuple(x.shape):
            raise RunError(f"checkpoint leaf {name} has shape {tuple(value.shape)}, this configuration {x.shape}")
        else:
            leaves.append(jnp.asarray(value, x.dtype))
    return jax.tree.unflatten(treedef, leaves)


def _from_positions(saved: dict[str, Any], abstract: TrainState, names: list[str], resume: bool) -> dict[str, Any]:
    """A positional checkpoint as named leaves. Networks, optimiser and normaliser come first
    and the counters last, in every version; the environment state between them is taken
    only if its layout still has the same number of leaves."""
    leaves = jax.tree.leaves(abstract)
    head = len(jax.tree.leaves((abstract.params, abstract.opt_state, abstract.normalizer)))
    old_total = max(int(k) for k in saved) + 1
    # Before the error kinds: today's leaves less theirs, numbered in order.
    before_13 = {i: j for j, i in enumerate(i for i, n in enumerate(names) if n not in ISSUE13_ENV_LEAVES)}
    out = {}
    for i, name in enumerate(names):
        if i < head:
            j = i
        elif i >= len(leaves) - _TAIL:
            j = i - len(leaves) + old_total
        elif old_total == len(leaves):
            j = i
        elif old_total == len(before_13) and i in before_13:
            j = before_13[i]
        elif old_total == len(before_13):
            continue  # one of the kinds' leaves: not in the checkpoint, zeros (see ISSUE13_ENV_LEAVES)
        elif resume:
            raise RunError(
                "the checkpoint was written by an older kuka_mjx whose environment state had another "
                "layout: it can be evaluated, but not resumed"
            )
        else:
            continue  # evaluation starts fresh episodes: the environment state is not read
        if str(j) in saved:
            out[name] = saved[str(j)]
    if not resume:  # leave nothing of env_state missing-but-required: zeros stand in, unused
        out.update({n: jnp.zeros(x.shape, x.dtype) for n, x in zip(names, leaves) if n not in out})
    return out


def restore_newest(run_dir: Path, mgr: ocp.CheckpointManager, abstract: TrainState, resume: bool = True) -> TrainState:
    """The newest checkpoint whose digest matches, or a RunError saying why there is none.

    `resume=False` (evaluation) also accepts a checkpoint whose environment state cannot be
    mapped onto today's: evaluation starts fresh episodes and never reads it.
    """
    step = verified_step(run_dir, mgr)
    try:
        return _restore(mgr, step, abstract, resume)
    except RunError as e:
        raise RunError(f"checkpoint {step} in {run_dir}: {e}") from e
    except Exception as e:  # orbax raises many types for a checkpoint it cannot read
        reason = str(e).splitlines()[0][:160]
        raise RunError(f"checkpoint {step} in {run_dir} cannot be restored ({type(e).__name__}: {reason})") from e


def restore_latest(run_dir: Path, algo: Agent, config: TrainConfig) -> TrainState:
    """The run's newest verified checkpoint as a TrainState of `algo` (for evaluation)."""
    abstract = jax.eval_shape(
        algo.init, jax.random.PRNGKey(config.seed), config.make_scenario().stacked(algo.env.sensor_size)
    )
    return restore_newest(run_dir, manager(run_dir), abstract, resume=False)


def index(tree: Any, i: int) -> Any:
    return jax.tree.map(lambda x: x[i], tree)
