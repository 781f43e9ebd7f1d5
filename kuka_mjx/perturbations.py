"""Per-robot sensing and actuation errors, and the paper's named scenarios.

A perturbation is plain data: offsets and uniform-noise ranges added to what a robot
observes (input, 9 elements) and to the Cartesian displacement it commands (output,
x/y/z in metres). A clean robot carries zeros. A scenario stacks one `Perturbation` per
robot on a leading axis, so one compiled step serves every scenario and clean and
perturbed robots share a batch.

Kinds (paper Sec. IV-B):
  IF  input fixed:     +m on all 9 observation elements, every step
  IV  input variable:  +U[m, 2m] on all 9 elements, drawn every step
  OF  output fixed:    +m metres on the commanded x displacement, every step
  OV  output variable: +U[m, 2m] metres on the commanded x displacement, every step
with m = 0.005 by default, so IV/OV draw from the paper's [0.005, 0.01].
"""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

OBS_SIZE = 9
DEFAULT_MAGNITUDE = 0.005
DEFAULT_ROBOTS = 30
KINDS = ("IF", "IV", "OF", "OV")


@struct.dataclass
class Perturbation:
    """One robot's errors; every field may carry leading batch axes."""

    obs_offset: jax.Array  # (9,) added to every observation
    obs_noise_low: jax.Array  # (9,) lower bound of uniform observation noise
    obs_noise_high: jax.Array  # (9,) upper bound
    act_offset: jax.Array  # (3,) metres added to the commanded displacement
    act_noise_low: jax.Array  # (3,)
    act_noise_high: jax.Array  # (3,)

    def corrupt_observation(self, obs: Array, rng: Rng) -> Array:
        return obs + self.obs_offset + _uniform(rng, np.shape(obs), self.obs_noise_low, self.obs_noise_high)

    def corrupt_displacement(self, dxyz: Array, rng: Rng) -> Array:
        return dxyz + self.act_offset + _uniform(rng, np.shape(dxyz), self.act_noise_low, self.act_noise_high)


# The same errors serve the MJX task (jax arrays, a PRNG key) and the plain-MuJoCo env
# (numpy leaves, a numpy Generator), so the formula lives here once.
Array = jax.Array | np.ndarray
Rng = jax.Array | np.random.Generator


def _uniform(rng: Rng, shape: tuple[int, ...], low: Array, high: Array) -> Array:
    if isinstance(rng, np.random.Generator):
        return rng.uniform(low, high, size=shape)
    return jax.random.uniform(rng, shape, minval=low, maxval=high)


def clean() -> Perturbation:
    """The perturbation of an unperturbed robot (all zeros)."""
    z9, z3 = jnp.zeros(OBS_SIZE), jnp.zeros(3)
    return Perturbation(z9, z9, z9, z3, z3, z3)


def make(kind: str, magnitude: float) -> Perturbation:
    """One robot's perturbation of `kind` (IF, IV, OF, OV) and magnitude `magnitude`."""
    if kind not in KINDS:
        raise ValueError(f"unknown perturbation kind {kind!r}; expected one of {', '.join(KINDS)}")
    p = clean()
    m = float(magnitude)
    all9 = jnp.full(OBS_SIZE, m)
    x_only = jnp.array([m, 0.0, 0.0])
    if kind == "IF":
        return p.replace(obs_offset=all9)
    if kind == "IV":
        return p.replace(obs_noise_low=all9, obs_noise_high=2 * all9)
    if kind == "OF":
        return p.replace(act_offset=x_only)
    return p.replace(act_noise_low=x_only, act_noise_high=2 * x_only)


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Which robots are perturbed, how, and by how much.

    `kinds[i]` is "clean" or one of KINDS; `magnitudes[i]` is 0 for clean robots.
    Robot i's perturbation is tied to its index, never to an rng key.
    """

    name: str
    kinds: tuple[str, ...]
    magnitudes: tuple[float, ...]

    @property
    def num_robots(self) -> int:
        return len(self.kinds)

    @property
    def perturbed_mask(self) -> np.ndarray:
        return np.array([k != "clean" for k in self.kinds])

    def stacked(self) -> Perturbation:
        """Per-robot perturbations stacked on a leading robot axis."""
        items = [clean() if k == "clean" else make(k, m) for k, m in zip(self.kinds, self.magnitudes)]
        return jax.tree.map(lambda *xs: jnp.stack(xs), *items)

    def describe(self) -> str:
        """A printable per-robot table: index, kind, magnitude."""
        n_pert = int(self.perturbed_mask.sum())
        lines = [
            f"scenario {self.name}: {self.num_robots} robots, {n_pert} perturbed, {self.num_robots - n_pert} clean",
            f"{'robot':>5}  {'kind':<6} {'magnitude':>9}  effect",
        ]
        for i, (k, m) in enumerate(zip(self.kinds, self.magnitudes)):
            lines.append(f"{i:>5}  {k:<6} {m:>9.4f}  {_EFFECT[k].format(m=m, m2=2 * m)}")
        return "\n".join(lines)


_EFFECT = {
    "clean": "-",
    "IF": "obs += {m:g} (all 9)",
    "IV": "obs += U[{m:g}, {m2:g}] (all 9, each step)",
    "OF": "dx += {m:g} m",
    "OV": "dx += U[{m:g}, {m2:g}] m (each step)",
}

# Named scenarios of the paper (Fig. 2 and Fig. 3).
_LARGE_MAGNITUDE = 0.015
_MULTI_RANGE = (0.005, 0.025)
SCENARIO_NAMES: tuple[str, ...] = (
    ("base",)
    + tuple(f"{k}{n}" for k in KINDS for n in (5, 15, 25))
    + ("IF15-large", "OF15-large", "IF25-multi", "OF25-multi")
)
_CUSTOM = re.compile(r"^(I|O)(F|V)(\d+)$")


def scenario(
    name: str,
    robots: int = DEFAULT_ROBOTS,
    magnitude: float | None = None,
) -> Scenario:
    """Build a named scenario (see SCENARIO_NAMES) or a custom `{I,O}{F,V}<count>` one.

    Perturbed robots are the last `count` indices, so robot 0 is always clean unless
    every robot is perturbed. `magnitude` overrides the default 0.005 (or 0.015 for the
    -large scenarios); the -multi scenarios spread linspace(0.005, 0.025, count).
    """
    if robots < 1:
        raise ValueError(f"robots must be >= 1, got {robots}")
    if magnitude is not None and not (magnitude >= 0 and np.isfinite(magnitude)):
        raise ValueError(f"magnitude must be a finite number >= 0, got {magnitude}")
    base_name, _, suffix = name.partition("-")
    match = _CUSTOM.match(base_name)
    if name == "base":
        kind, count = None, 0
    elif match and suffix in ("", "large", "multi"):
        kind, count = match.group(1) + match.group(2), int(match.group(3))
        if suffix and name not in SCENARIO_NAMES:
            raise ValueError(
                f"unknown scenario {name!r}; valid names: {', '.join(SCENARIO_NAMES)} or {{I,O}}{{F,V}}<count>"
            )
    else:
        raise ValueError(
            f"unknown scenario {name!r}; valid names: {', '.join(SCENARIO_NAMES)} or {{I,O}}{{F,V}}<count>"
        )
    if count > robots:
        raise ValueError(f"scenario {name} perturbs {count} robots but only {robots} robots were asked for")
    if suffix == "multi":
        lo, hi = _MULTI_RANGE
        mags = list(np.linspace(lo, hi, count)) if magnitude is None else [magnitude] * count
    else:
        default = _LARGE_MAGNITUDE if suffix == "large" else DEFAULT_MAGNITUDE
        mags = [default if magnitude is None else magnitude] * count
    n_clean = robots - count
    kinds = ("clean",) * n_clean + (kind,) * count
    magnitudes = (0.0,) * n_clean + tuple(float(m) for m in mags)
    return Scenario(name=name, kinds=kinds, magnitudes=magnitudes)
