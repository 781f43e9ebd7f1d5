"""Training runs on disk: the loop that drives a learner (`kuka_mjx.agents.Agent`), and what a run leaves behind.

`train_runs` trains a batch of runs that share one compiled program (train.py passes a
batch of one; sweeps/ passes many seeds and scenarios) and writes each run's directory:

  config.json     everything needed to rerun it, package versions included
  metrics.csv     one row per evaluation: all / clean / perturbed groups (deterministic:
                  same seed, same machine, same file)
  timing.csv      wall-clock seconds and throughput per evaluation (not deterministic)
  tb/             TensorBoard events of the metrics
  checkpoints/    orbax checkpoints of the whole training state (atomic saves)
  curves.png      learning curves of both groups
  policy/         the exported policy (kuka_mjx.deploy.policy)
  final.json      the last evaluation, written when the run completes
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from kuka_mjx.agents import Agent
from kuka_mjx.agents.ppo.train import TrainState
from kuka_mjx.deploy import policy as policy_io
from kuka_mjx.runs.checkpoint import (
    index,
    load_resumable,
    manager,
    restore_latest,
    restore_newest,
    save,
    saveable,
    verified_step,
    write_digest,
)
from kuka_mjx.runs.config import RunError, TrainConfig, is_complete, make_algo
from kuka_mjx.runs.metrics import RunFiles, last_wall, to_row
from kuka_mjx.runs.plots import plot_curves
from kuka_mjx.runs.rundir import check_new_run_dir, lock_runs, naming, write_atomic
from kuka_mjx.stop import STOP


def _progress(runs: list[RunFiles], steps: int, total: int, rate: float, metrics: dict[str, np.ndarray]) -> str:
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
def _compiled(static_key: TrainConfig) -> tuple[Agent, Callable, Callable, Callable]:
    """The algorithm and its jitted, run-vmapped programs, shared by every batch of one config.

    Seed, scenario and magnitude are data, so runs differing only in them reuse the same
    compiled programs within a process (and the persistent compilation cache across).
    """
    algo = make_algo(static_key)
    init = jax.jit(jax.vmap(algo.init))
    update = jax.jit(jax.vmap(algo.train_updates, in_axes=(0, None)))
    evaluate = jax.jit(jax.vmap(algo.evaluate))
    return algo, init, update, evaluate


def train_runs(
    configs: Sequence[TrainConfig],
    run_dirs: Sequence[Path],
    resume: bool = False,
    log: Callable[[str], None] = print,
    lock: bool = True,
) -> list[dict[str, float]]:
    """Train runs sharing one static config as one vmapped program; returns final metrics.

    Each run's perturbations and seed are data on the leading run axis. With `resume`,
    every run continues from its newest checkpoint (they must all be at the same step).
    `lock=False`: another process holds the directories' locks for this one (a sweep, for the
    worker processes it trains its groups in).
    Ctrl-C or SIGTERM writes a checkpoint of every run before raising KeyboardInterrupt. Non-finite
    parameters or statistics raise `Diverged` (a RunError) before that state is written anywhere.
    """
    if len({c.static_key() for c in configs}) != 1:
        raise ValueError("runs batched together must differ only in scenario, magnitude and seed")
    for c in configs:
        c.check()
    # Held to the end: a second process on one of these directories stops with a RunError naming this one.
    with lock_runs([Path(d) for d in run_dirs]) if lock else contextlib.nullcontext(), STOP:
        STOP.log = log
        return _train_locked(list(configs), [Path(d) for d in run_dirs], resume, log)


def _train_locked(
    configs: list[TrainConfig], run_dirs: list[Path], resume: bool, log: Callable[[str], None]
) -> list[dict[str, float]]:
    cfg = configs[0]
    runs = [RunFiles(d, c) for d, c in zip(run_dirs, configs)]
    for r in runs:  # checked again under the lock: another process may have written it meanwhile
        if resume and is_complete(r.path):
            raise RunError(f"{r.path} is already complete (final.json); nothing to resume")
        if not resume:
            check_new_run_dir(r.path)
        if resume:
            verified_step(r.path)  # before manager() creates checkpoints/ in a directory without one
    algo, init, update, evaluate = _compiled(cfg.static_key())
    perts = jax.tree.map(lambda *xs: jnp.stack(xs), *[c.make_scenario().stacked(algo.env.sensor_size) for c in configs])
    keys = jnp.stack([jax.random.PRNGKey(c.seed) for c in configs])

    t_start = time.perf_counter()
    if resume:
        managers = [manager(r.path) for r in runs]
        abstract = jax.eval_shape(algo.init, keys[0], index(perts, 0))
        restored = [restore_newest(r.path, mgr, abstract) for r, mgr in zip(runs, managers)]
        if len({int(t.env_steps) for t in restored}) != 1:
            raise RunError("runs resumed together must be at the same step")
        step = int(restored[0].env_steps)
        for r in runs:  # every run's CSVs are checked before any is rewritten
            r.reconcile(step)
        STOP.raise_if_requested()
        ts = jax.tree.map(lambda *xs: jnp.stack(xs), *restored)
        for r in runs:
            r.start(step)
        log(f"resumed {len(runs)} run(s) at {step:,} env steps")
    else:
        ts = init(keys, perts)
        STOP.raise_if_requested()  # before anything is written: an early Ctrl-C leaves no half-made run
        for r in runs:
            r.start(None)
        managers = [manager(r.path) for r in runs]

    def checkpoint(ts: TrainState) -> None:
        for i, mgr in enumerate(managers):
            if mgr.latest_step() == int(ts.updates[i]):
                continue
            save(mgr, runs[i].path, int(ts.updates[i]), saveable(index(ts, i)))
        for r, mgr, step in zip(runs, managers, ts.updates):
            write_digest(r.path, int(step), mgr)

    evals_done = len(runs[0].rows)
    wall_base = float(last_wall(runs[0].path)) if resume else 0.0
    complete = ts  # the newest state whose evaluation rows are all written
    try:
        while int(ts.updates[0]) < cfg.num_updates:
            n = min(cfg.updates_per_eval, cfg.num_updates - int(ts.updates[0]))
            steps_before, t0 = int(ts.env_steps[0]), time.perf_counter()
            ts, train_metrics = update(ts, n)
            finite = _finite_runs(ts)
            if not finite.all():
                bad = [r.path.name for r, ok in zip(runs, finite) if not ok]
                raise Diverged(
                    f"training diverged (non-finite policy parameters or normaliser statistics) in {', '.join(bad)} "
                    f"before {int(ts.env_steps[0]):,} env steps; nothing of it was written, the newest checkpoint "
                    f"is the last finite state (a smaller --magnitude keeps it finite)"
                )
            eval_keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(keys, ts.updates[0])
            metrics = jax.device_get({**evaluate(ts, eval_keys), **train_metrics})
            steps = int(ts.env_steps[0])
            wall = wall_base + time.perf_counter() - t_start
            rate = (steps - steps_before) / (time.perf_counter() - t0)
            for i, r in enumerate(runs):
                values = {k: v[i] for k, v in metrics.items()}
                r.append(to_row({**values, "env_steps": steps, "updates": ts.updates[i]}), wall, rate)
            complete = ts
            evals_done += 1
            log(_progress(runs, steps, cfg.num_updates * cfg.steps_per_update, rate, metrics))
            if evals_done % cfg.checkpoint_every == 0 or STOP.requested is not None:
                checkpoint(ts)
            STOP.raise_if_requested()
    except KeyboardInterrupt:
        if evals_done:
            log("interrupted: checkpoint of the last completed evaluation written")
            checkpoint(complete)
        raise
    checkpoint(ts)
    finals = []
    for i, r in enumerate(runs):
        export_policy(r.path, algo, r.config, index(ts, i))
        with naming(r.path / "curves.png"):
            plot_curves(r.path)
        final = {k: float(v) for k, v in r.rows[-1].items()}
        final["wall_s"] = wall_base + time.perf_counter() - t_start
        write_atomic(r.path / "final.json", json.dumps(final, indent=2) + "\n")
        finals.append(final)
    return finals


def policy_meta(algo: Agent, config: TrainConfig, env_steps: int) -> dict[str, Any]:
    """policy.json's metadata: the network's shape, the task it was trained on, and by what."""
    return {
        "observation_size": algo.env.observation_size,
        "action_size": algo.env.action_size,
        "hidden_sizes": list(config.ppo.policy_hidden),
        "activation": config.ppo.activation,
        "env": dataclasses.asdict(algo.env.config),
        "trained_on": {"scenario": config.scenario, "seed": config.seed, "env_steps": env_steps, "agent": config.agent},
    }


def export_policy(run_dir: Path, algo: Agent, config: TrainConfig, state: TrainState) -> None:
    """Write run_dir/policy from one run's state: what rollout, export and the Gymnasium env load.

    An agent with one policy per robot writes each to policy/<name> (policy/robot-00, ...)."""
    meta = policy_meta(algo, config, int(state.env_steps))
    for name, (params, normalizer) in algo.policies(state).items():
        path = run_dir / "policy" / name if name else run_dir / "policy"
        params, normalizer = jax.device_get((params, normalizer))
        with naming(path):
            policy_io.export(path, params, normalizer, meta)


def reexport_policy(run_dir: Path) -> Path:
    """A complete run's policy/ written again from its newest verified checkpoint (after it was deleted)."""
    config = load_resumable(run_dir)
    algo = make_algo(config)
    export_policy(run_dir, algo, config, restore_latest(run_dir, algo, config))
    return run_dir / "policy"


def _finite_runs(ts: TrainState) -> np.ndarray:
    """Per run: are all policy/value parameters and normaliser statistics finite?"""
    leaves = jax.tree.leaves((ts.params, ts.normalizer))
    floats = [x.reshape(x.shape[0], -1) for x in leaves if jnp.issubdtype(x.dtype, jnp.inexact)]
    flags = [jnp.isfinite(x).all(axis=1) for x in floats]
    return np.asarray(jax.device_get(jnp.all(jnp.stack(flags), axis=0)))


class Diverged(RunError):
    """Training produced non-finite parameters or statistics; nothing of that state was written."""
