"""Checkpoints survive a change of the environment state's layout (a new perturbation kind
adds fields): leaves are stored by name, and the first, positional checkpoints still load."""

from __future__ import annotations

import shutil

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest

from kuka_mjx.runs import RunError, checkpoint
from kuka_mjx.runs.config import make_algo


@pytest.fixture(scope="module")
def restored(tiny_run, tiny_config):
    run_dir, _ = tiny_run
    algo = make_algo(tiny_config)
    abstract = jax.eval_shape(algo.init, jax.random.PRNGKey(0), tiny_config.make_scenario().stacked(9))
    return run_dir, abstract, checkpoint.restore_newest(run_dir, checkpoint.manager(run_dir), abstract)


def _with_new_env_field(abstract):
    """The abstract state as a later version might have it: one more per-robot env field."""
    info = dict(abstract.env_state.info)
    info["added_later"] = jax.ShapeDtypeStruct((abstract.env_state.obs.shape[0], 2), jnp.float32)
    return abstract.replace(env_state=abstract.env_state.replace(info=info))


def _same(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def test_named_checkpoint_restores_into_a_state_with_a_new_field(restored):
    run_dir, abstract, ts = restored
    later = checkpoint.restore_newest(run_dir, checkpoint.manager(run_dir), _with_new_env_field(abstract))
    assert _same(later.params, ts.params) and int(later.env_steps) == int(ts.env_steps)
    assert np.array_equal(later.env_state.info["added_later"], np.zeros_like(later.env_state.info["added_later"]))
    assert _same(later.env_state.info["perturbation"], ts.env_state.info["perturbation"])


def _positional_copy(run_dir, ts, tmp_path):
    """The run with its newest checkpoint rewritten in the first, positional format."""
    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    shutil.rmtree(old / "checkpoints")
    shutil.rmtree(old / "checkpoint_digests")
    mgr = checkpoint.manager(old)
    positions = {str(i): x for i, x in enumerate(jax.tree.leaves(ts)) if x.size > 0}
    mgr.save(int(ts.updates), args=ocp.args.StandardSave(positions), force=True)
    checkpoint.write_digest(old, int(ts.updates), mgr)
    return old


def test_positional_checkpoint_restores_exactly(restored, tmp_path):
    run_dir, abstract, ts = restored
    old = _positional_copy(run_dir, ts, tmp_path)
    assert _same(checkpoint.restore_newest(old, checkpoint.manager(old), abstract), ts)


def test_positional_checkpoint_of_another_env_layout_evaluates_but_does_not_resume(restored, tmp_path):
    run_dir, abstract, ts = restored
    old = _positional_copy(run_dir, ts, tmp_path)
    later = _with_new_env_field(abstract)
    for_eval = checkpoint.restore_newest(old, checkpoint.manager(old), later, resume=False)
    assert _same(for_eval.params, ts.params) and _same(for_eval.normalizer, ts.normalizer)
    assert int(for_eval.env_steps) == int(ts.env_steps) and int(for_eval.updates) == int(ts.updates)
    with pytest.raises(RunError, match="can be evaluated, but not resumed"):
        checkpoint.restore_newest(old, checkpoint.manager(old), later)
