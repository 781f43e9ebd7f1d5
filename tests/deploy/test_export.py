"""The exported policy acts as Brax's deterministic policy, and its ONNX graph as the exported policy."""

from __future__ import annotations

import subprocess
import sys

import jax
import numpy as np
import pytest

from kuka_mjx.deploy import export
from kuka_mjx.deploy import policy as policy_io
from kuka_mjx.envs.mujoco_reach import MujocoReach


@pytest.fixture(scope="module")
def observations(exported_run) -> np.ndarray:
    """Observations the policy meets in the task, and ones spread over the normaliser's range."""
    sim = MujocoReach(seed=0)
    obs = [sim.reset()]
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs.append(sim.step(rng.uniform(-1, 1, 4))[0])
    norm = exported_run.normalizer
    spread = np.asarray(norm.mean) + np.asarray(norm.std) * rng.normal(0.0, 2.0, (200, len(obs[0])))
    return np.concatenate([np.asarray(obs), spread]).astype(np.float32)


def test_exported_policy_matches_brax_inference_fn(exported_run, observations):
    run = exported_run
    brax_policy = run.algo.make_policy((run.normalizer, run.params), deterministic=True)
    brax_mean = np.asarray(jax.jit(brax_policy)(observations, jax.random.PRNGKey(0))[0])
    # Brax's deterministic action is the raw Gaussian mean; the env clips it to [-1, 1].
    expected = np.clip(brax_mean, -1.0, 1.0)
    inside = np.abs(brax_mean) < 1.0
    assert 0.2 < inside.mean() < 1.0, "compare both clipped and unclipped actions"
    policy = policy_io.load(run.path)
    np.testing.assert_allclose(policy(observations), expected, atol=1e-5)
    np.testing.assert_allclose(np.stack([policy(o) for o in observations]), expected, atol=1e-5)


def test_onnx_model_matches_exported_policy(exported_run, observations, tmp_path):
    import onnx
    import onnxruntime

    out = tmp_path / "policy.onnx"
    assert export.main([str(exported_run.path), "--onnx", str(out)]) == 0
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    (action,) = session.run(["action"], {"obs": observations})
    policy = policy_io.load(exported_run.path)
    assert action.shape == (len(observations), policy.action_size)
    np.testing.assert_allclose(action, policy(observations), atol=1e-5)
    assert action.min() >= -1.0 and action.max() <= 1.0
    (one,) = session.run(None, {"obs": observations[:1]})
    np.testing.assert_allclose(one[0], policy(observations[0]), atol=1e-5)
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert '"action_size": 4' in meta["kuka_mjx.policy"]


def test_export_bad_input_is_one_line_exit_2(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "kuka_mjx.export", str(tmp_path), "--onnx", str(tmp_path / "p.onnx")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no exported policy" in lines[0], proc.stderr
