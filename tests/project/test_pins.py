"""The installed numerical stack is the one pinned in pyproject.toml.

A cheap guard against the dependency trap of BENCHMARKS.md: on jax >= 0.7 XLA:CPU's new
fusion emitters run MJX's programs 100x+ slower (google-deepmind/mujoco issue 2957,
jax-ml/jax issue 33761), so a venv that resolved a newer jax "works" but trains at a
crawl. Speed itself is guarded by `python -m kuka_mjx.bench`, not by a timed test.
"""

from __future__ import annotations

import importlib.metadata
import re
import tomllib

import pytest

from tests.helpers import ROOT

PINNED = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax")

REGRESSION = (
    "jax >= 0.7 runs MJX on the CPU 100x+ slower: XLA:CPU's new fusion emitters (google-deepmind/mujoco issue 2957, "
    "jax-ml/jax issue 33761). BENCHMARKS.md measured vmapped mjx.step at 30 robots at ~75 env-steps/s on jax 0.10.2 "
    "versus ~45,000-54,000 on the pinned jax 0.6.2; XLA_FLAGS=--xla_cpu_use_fusion_emitters=false recovers most of "
    "the env step but PPO training stays ~2x slower than on the pins. Reinstall the pinned set: pip install -e ."
)


def pins() -> dict[str, str]:
    """`name==version` requirements of [project].dependencies, by lower-case name."""
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    out = {}
    for dep in deps:
        m = re.fullmatch(r"\s*([A-Za-z0-9_.\-]+)\s*==\s*([^\s;,]+)\s*", dep)
        if m:
            out[m.group(1).lower()] = m.group(2)
    return out


def test_core_packages_are_pinned_exactly():
    missing = [p for p in PINNED if p not in pins()]
    assert not missing, f"pyproject.toml must pin {missing} with '=='; {REGRESSION}"


@pytest.mark.parametrize("package", PINNED)
def test_installed_version_is_the_pinned_one(package):
    wanted = pins()[package]
    installed = importlib.metadata.version(package)
    assert installed == wanted, f"{package} {installed} is installed but pyproject.toml pins {wanted}. {REGRESSION}"
