"""Per-robot sensing and actuation errors, and the paper's named scenarios.

A perturbation is plain data: offsets and uniform-noise ranges added to what a robot
observes (the observation channel) and to the Cartesian displacement it commands (the
command channel, x/y/z in metres). A clean robot carries zeros. A scenario stacks one
`Perturbation` per robot on a leading axis, so one compiled step serves every scenario and
clean and perturbed robots share a batch.

The kinds are the rows of `KIND_TABLE` (paper Sec. IV-B); the table drives construction,
the scenario-name grammar, `--describe` and which robots count as perturbed:
  IF  observation, fixed:    +m on all observation elements, every step
  IV  observation, variable: +U[m, 2m] on all observation elements, drawn every step
  OF  command, fixed:        +m metres on the commanded x displacement, every step
  OV  command, variable:     +U[m, 2m] metres on the commanded x displacement, every step
with m = 0.005 by default, so IV/OV draw from the paper's [0.005, 0.01]. A new kind of an
existing channel is one row; a new channel is one `CHANNELS` entry, its `Perturbation`
fields and the call that applies them in the task.

"Perturbed" has one definition: the robot's kind is not "clean". It is stored in the
`perturbed` flag of each robot's Perturbation, set from the scenario, and every group mask
(training metrics, evaluation, plots) reads it — a robot of magnitude 0 is still in the
perturbed group.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

DEFAULT_MAGNITUDE = 0.005
DEFAULT_ROBOTS = 30
COMMAND_SIZE = 3  # the commanded Cartesian displacement: x, y, z


@dataclasses.dataclass(frozen=True)
class Kind:
    """One perturbation kind: where the error enters, how it is drawn, which elements it hits."""

    name: str
    channel: Literal["observation", "command"]
    variable: bool  # False: +m every step; True: +U[m, 2m] drawn every step
    elements: tuple[int, ...] | None  # indices into the channel's vector; None: all of them
    effect: str  # the --describe text; {m} and {m2} are m and 2m

    def describe(self, magnitude: float) -> str:
        return self.effect.format(m=magnitude, m2=2 * magnitude)


KIND_TABLE: tuple[Kind, ...] = (
    Kind("IF", "observation", False, None, "obs += {m:g} (all)"),
    Kind("IV", "observation", True, None, "obs += U[{m:g}, {m2:g}] (all, each step)"),
    Kind("OF", "command", False, (0,), "dx += {m:g} m"),
    Kind("OV", "command", True, (0,), "dx += U[{m:g}, {m2:g}] m (each step)"),
)
KINDS: tuple[str, ...] = tuple(k.name for k in KIND_TABLE)
_BY_NAME = {k.name: k for k in KIND_TABLE}
CLEAN = "clean"
# Each channel's fields in Perturbation: `<prefix>_offset`, `<prefix>_noise_low`, `<prefix>_noise_high`.
CHANNELS = {"observation": "obs", "command": "act"}


@struct.dataclass
class Perturbation:
    """One robot's errors; every field may carry leading batch axes."""

    obs_offset: jax.Array  # (obs_size,) added to every observation
    obs_noise_low: jax.Array  # (obs_size,) lower bound of uniform observation noise
    obs_noise_high: jax.Array  # (obs_size,) upper bound
    act_offset: jax.Array  # (3,) metres added to the commanded displacement
    act_noise_low: jax.Array  # (3,)
    act_noise_high: jax.Array  # (3,)
    perturbed: jax.Array  # () bool: the robot's kind is not clean (the one group definition)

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


def clean(obs_size: int) -> Perturbation:
    """The perturbation of an unperturbed robot (all zeros) of a task with `obs_size` observations."""
    zo, zc = jnp.zeros(obs_size), jnp.zeros(COMMAND_SIZE)
    return Perturbation(zo, zo, zo, zc, zc, zc, perturbed=jnp.zeros((), bool))


def make(kind: str, magnitude: float, obs_size: int) -> Perturbation:
    """One robot's perturbation of `kind` (a KIND_TABLE row) and magnitude `magnitude`."""
    if kind not in _BY_NAME:
        raise ValueError(f"unknown perturbation kind {kind!r}; expected one of {', '.join(KINDS)}")
    row = _BY_NAME[kind]
    prefix = CHANNELS[row.channel]
    size = obs_size if row.channel == "observation" else COMMAND_SIZE
    hit = np.zeros(size)
    hit[list(range(size)) if row.elements is None else list(row.elements)] = float(magnitude)
    values = (
        {f"{prefix}_noise_low": hit, f"{prefix}_noise_high": 2 * hit} if row.variable else {f"{prefix}_offset": hit}
    )
    return clean(obs_size).replace(perturbed=jnp.ones((), bool), **{k: jnp.asarray(v) for k, v in values.items()})


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Which robots are perturbed, how, and by how much.

    `kinds[i]` is CLEAN ("clean") or one of KINDS; `magnitudes[i]` is 0 for clean robots.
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
        """Which robots are perturbed: their kind is not clean, whatever the magnitude."""
        return np.array([k != CLEAN for k in self.kinds])

    def stacked(self, obs_size: int) -> Perturbation:
        """Per-robot perturbations stacked on a leading robot axis, for a task with `obs_size` observations."""
        items = [clean(obs_size) if k == CLEAN else make(k, m, obs_size) for k, m in zip(self.kinds, self.magnitudes)]
        return jax.tree.map(lambda *xs: jnp.stack(xs), *items)

    def describe(self) -> str:
        """A printable per-robot table: index, kind, magnitude."""
        n_pert = int(self.perturbed_mask.sum())
        lines = [
            f"scenario {self.name}: {self.num_robots} robots, {n_pert} perturbed, {self.num_robots - n_pert} clean",
            f"{'robot':>5}  {'kind':<6} {'magnitude':>9}  effect",
        ]
        for i, (k, m) in enumerate(zip(self.kinds, self.magnitudes)):
            effect = "-" if k == CLEAN else _BY_NAME[k].describe(m)
            lines.append(f"{i:>5}  {k:<6} {m:>9.4f}  {effect}")
        return "\n".join(lines)


# Named scenarios of the paper (Fig. 2 and Fig. 3).
_LARGE_MAGNITUDE = 0.015
_MULTI_RANGE = (0.005, 0.025)
SCENARIO_NAMES: tuple[str, ...] = (
    ("base",)
    + tuple(f"{k}{n}" for k in KINDS for n in (5, 15, 25))
    + ("IF15-large", "OF15-large", "IF25-multi", "OF25-multi")
)
# [1-9][0-9]* under re.ASCII and fullmatch: no Unicode digits (IF٥), no trailing newline, no IF0
# (that is base under another name) and no leading zeros (IF05 would be IF5 under another name).
_CUSTOM = re.compile(rf"({'|'.join(KINDS)})([1-9][0-9]*)", re.ASCII)
GRAMMAR = "{" + ",".join(KINDS) + "}<count>"


def scenario(
    name: str,
    robots: int = DEFAULT_ROBOTS,
    magnitude: float | None = None,
) -> Scenario:
    """Build a named scenario (see SCENARIO_NAMES) or a custom `<kind><count>` one (GRAMMAR).

    Perturbed robots are the last `count` indices, so robot 0 is always clean unless
    every robot is perturbed. `magnitude` overrides the default 0.005 (or 0.015 for the
    -large scenarios); the -multi scenarios spread linspace(0.005, 0.025, count).
    """
    from kuka_mjx import validate

    validate.name("scenario", name)
    validate.whole("robots", robots, 1, validate.MAX_ROBOTS)
    if magnitude is not None:
        validate.real("magnitude", magnitude, 0.0, validate.MAX_MAGNITUDE)
    base_name, _, suffix = name.partition("-")
    match = _CUSTOM.fullmatch(base_name)
    if name == "base":
        kind, count = None, 0
    elif match and suffix in ("", "large", "multi"):
        kind, count = match.group(1), int(match.group(2))
        if suffix and name not in SCENARIO_NAMES:
            raise ValueError(f"unknown scenario {name!r}; valid names: {', '.join(SCENARIO_NAMES)} or {GRAMMAR}")
    else:
        raise ValueError(f"unknown scenario {name!r}; valid names: {', '.join(SCENARIO_NAMES)} or {GRAMMAR}")
    if count > robots:
        raise ValueError(f"scenario {name} perturbs {count} robots but only {robots} robots were asked for")
    if suffix == "multi":
        lo, hi = _MULTI_RANGE
        mags = list(np.linspace(lo, hi, count)) if magnitude is None else [magnitude] * count
    else:
        default = _LARGE_MAGNITUDE if suffix == "large" else DEFAULT_MAGNITUDE
        mags = [default if magnitude is None else magnitude] * count
    n_clean = robots - count
    kinds = (CLEAN,) * n_clean + (kind,) * count
    magnitudes = (0.0,) * n_clean + tuple(float(m) for m in mags)
    return Scenario(name=name, kinds=kinds, magnitudes=magnitudes)
