"""Behaviour guard: the tiny run's metrics.csv must match a stored copy byte for byte.

The stored file was written by the code before the issue-15 restructuring; any change to
the task, the perturbations, PPO or the loop that moves a single number shows up here.
Floats are deterministic for one machine and jax/XLA build (same seed, same file); another
CPU or XLA version may round differently, and then this file needs regenerating:

    MUJOCO_GL=osmesa .venv/bin/python tests/test_regression.py
"""

from __future__ import annotations

from pathlib import Path

FIXTURE = Path(__file__).parent / "data" / "tiny_metrics.csv"


def test_tiny_run_metrics_unchanged(tiny_run):
    out, _ = tiny_run
    assert (out / "metrics.csv").read_text() == FIXTURE.read_text()


if __name__ == "__main__":
    import tempfile

    from conftest import TINY  # noqa: I001 (run from tests/ as a script)

    from kuka_mjx import runs
    from kuka_mjx.runs.config import TrainConfig

    with tempfile.TemporaryDirectory() as tmp:
        runs.train_runs([TrainConfig.of(**TINY)], [Path(tmp) / "tiny"], log=lambda _: None)
        FIXTURE.write_text((Path(tmp) / "tiny" / "metrics.csv").read_text())
    print(f"wrote {FIXTURE}")
