"""Per-robot sensing, actuation and calibration errors, and the paper's named scenarios.

A perturbation is plain data on the robot axis: offsets and uniform-noise ranges, a base
displacement and delays. A clean robot carries zeros. A scenario stacks one `Perturbation`
per robot on a leading axis, so one compiled step serves every scenario and clean and
perturbed robots share a batch.

The kinds are the rows of `KIND_TABLE`; the table drives construction, the scenario-name
grammar, `--describe` and which robots count as perturbed. The paper's four (Sec. IV-B):
  IF  observation, fixed:    +m on all observation elements, every step
  IV  observation, variable: +U[m, 2m] on all observation elements, drawn every step
  OF  command, fixed:        +m metres on the commanded x displacement, every step
  OV  command, variable:     +U[m, 2m] metres on the commanded x displacement, every step
with m = 0.005 by default (`MAGNITUDE_SETS`: "paper" is the paper's text, "code" its
released code). The errors of real arms (docs/kinds), each in its own unit:
  EF/EV  joint encoders: the arm believes joint i is at q_i + m (EV: + U[m, 2m] each step)
         rad; its IK and its observation use the believed angles, the arm moves by the true
  GF/GW/GV  actuator gain: every joint's motion x (1 + m), x (1 - m), x (1 + U[m, 2m])
  BF     base calibration: the true base sits +m metres away in x and y from where the
         robot's kinematics put it
  DI/DO  latency: the observation arrives m control steps late / the command is applied
         m control steps late (ring buffers of MAX_DELAY + 1 slots in the env state)
A scenario name is one or more `<kind><count>` terms joined by '+' (GRAMMAR); each term
perturbs the last `count` robots, so `IF5+EF5` gives the same five robots both errors and
`IF5+DI2` gives the last two both and the three before them IF only.

Every perturbed robot of a term carries the same error, as in the paper (`offsets="same"`). With
`offsets="per-robot"` each robot's error takes its own signs instead: every element the kind hits
is +-m with the sign fixed by the robot's index (`offset_signs`), so BF's base sits in one of four
directions and EF's seven encoders take one of 128 patterns; the size of every element is the
same. Delays keep their sign (a delay is >= 0).

A new kind of an existing channel is one row; a new channel is one `CHANNELS` entry, its
`Perturbation` fields and the call that applies them in the task.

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

from kuka_mjx import validate

DEFAULT_MAGNITUDE = 0.005
DEFAULT_ROBOTS = 30
COMMAND_SIZE = 3  # the commanded Cartesian displacement: x, y, z
JOINTS = 7  # the arm's joints: encoder and gain errors are sized by it
BASE_SIZE = 3  # the base displacement: x, y, z
# Latency, in control steps: 16 steps are 67 ms at the task's 240 Hz, more than a real arm's
# control loop adds. The env's ring buffers hold MAX_DELAY + 1 entries whatever the scenario.
MAX_DELAY = 16
# Bounds of the new kinds' magnitudes, each with its reason (the paper's kinds keep
# validate.MAX_MAGNITUDE, 1 m):
MAX_ENCODER_OFFSET = 0.5  # rad: 29 degrees, far beyond a calibration error; 2m stays < 1 rad
MAX_GAIN = 0.9  # GW's 1 - m must stay > 0 (a joint that still moves the way it is told)
MAX_BASE_OFFSET = 0.1  # m: a mounting error, not another cell (the block stays within reach)
MAX_ANY_MAGNITUDE = float(MAX_DELAY)  # the largest magnitude any kind takes (a --magnitude's outer bound)
# How the perturbed robots of a term differ (the module's docstring): "same", the paper's, or
# "per-robot" signs.
OFFSETS = ("same", "per-robot")
DEFAULT_OFFSETS = "same"
_SIGN_STREAM = 26  # the signs' numpy stream, with the robot's index: fixed data, not a training rng

Channel = Literal["observation", "command", "encoder", "gain", "base", "observation delay", "command delay"]


def magnitude_text(m: float) -> str:
    """A magnitude as a name fragment: positional, shortest round-trip digits (0.00025, 2), never 2.5e-04."""
    return np.format_float_positional(float(m), trim="-")


@dataclasses.dataclass(frozen=True)
class Kind:
    """One perturbation kind: where the error enters, how it is drawn, which elements it hits."""

    name: str
    channel: Channel
    variable: bool  # False: +m every step; True: +U[m, 2m] drawn every step
    elements: tuple[int, ...] | None  # indices into the channel's vector; None: all of them
    effect: str  # the --describe text; {m} and {m2} are m and 2m
    unit: str = "m"  # of the magnitude: m, rad, "" (a fraction) or steps
    default: float = DEFAULT_MAGNITUDE  # magnitude when the scenario gives none (see MAGNITUDE_SETS)
    limit: float = 1.0  # largest magnitude (validate.MAX_MAGNITUDE for the paper's kinds)
    sign: float = 1.0  # the error is sign x m (GW: a weaker joint)
    paper: bool = False  # one of the paper's four kinds

    def describe(self, magnitude: float) -> str:
        return self.effect.format(m=magnitude, m2=2 * magnitude)


KIND_TABLE: tuple[Kind, ...] = (
    Kind("IF", "observation", False, None, "obs += {m:g} (all)", paper=True),
    Kind("IV", "observation", True, None, "obs += U[{m:g}, {m2:g}] (all, each step)", paper=True),
    Kind("OF", "command", False, (0,), "dx += {m:g} m", paper=True),
    Kind("OV", "command", True, (0,), "dx += U[{m:g}, {m2:g}] m (each step)", paper=True),
    Kind("EF", "encoder", False, None, "encoders read q + {m:g} rad (all joints)", "rad", limit=MAX_ENCODER_OFFSET),
    Kind(
        "EV", "encoder", True, None, "encoders read q + U[{m:g}, {m2:g}] rad (all joints, each step)", "rad",
        limit=MAX_ENCODER_OFFSET / 2,
    ),
    Kind("GF", "gain", False, None, "joint motion x (1 + {m:g}) (all joints)", "", 0.1, MAX_GAIN),
    Kind("GW", "gain", False, None, "joint motion x (1 - {m:g}) (all joints)", "", 0.1, MAX_GAIN, sign=-1.0),
    Kind("GV", "gain", True, None, "joint motion x (1 + U[{m:g}, {m2:g}]) (each joint, each step)", "", 0.1, 0.5),
    Kind("BF", "base", False, (0, 1), "true base at +{m:g} m in x and y, unknown to its kinematics", "m", 0.005,
         MAX_BASE_OFFSET),
    Kind("DI", "observation delay", False, None, "observation {m:g} control steps late", "steps", 4, MAX_DELAY),
    Kind("DO", "command delay", False, None, "command applied {m:g} control steps late", "steps", 4, MAX_DELAY),
)  # fmt: skip
KINDS: tuple[str, ...] = tuple(k.name for k in KIND_TABLE)
PAPER_KINDS: tuple[str, ...] = tuple(k.name for k in KIND_TABLE if k.paper)
KIND_BY_NAME = {k.name: k for k in KIND_TABLE}
CLEAN = "clean"
# Each channel's fields in Perturbation: `<prefix>_offset`, `<prefix>_noise_low`, `<prefix>_noise_high`
# (the base has an offset only); a delay channel's field is `<prefix>` itself, control steps.
CHANNELS = {
    "observation": "obs",
    "command": "act",
    "encoder": "enc",
    "gain": "gain",
    "base": "base",
    "observation delay": "obs_delay",
    "command delay": "act_delay",
}
DELAY_CHANNELS = ("observation delay", "command delay")
_SIZES = {"command": COMMAND_SIZE, "encoder": JOINTS, "gain": JOINTS, "base": BASE_SIZE}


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
    # Issue 13's kinds (after the paper's, so a checkpoint's older leaves keep their places).
    enc_offset: jax.Array  # (7,) rad the encoders add to every joint angle
    enc_noise_low: jax.Array  # (7,)
    enc_noise_high: jax.Array  # (7,)
    gain_offset: jax.Array  # (7,) each joint moves (1 + gain) times as far as commanded
    gain_noise_low: jax.Array  # (7,)
    gain_noise_high: jax.Array  # (7,)
    base_offset: jax.Array  # (3,) metres from the believed to the true base position
    obs_delay: jax.Array  # () int32: control steps the observation arrives late
    act_delay: jax.Array  # () int32: control steps the command is applied late

    def corrupt_observation(self, obs: Array, rng: Rng) -> Array:
        return obs + self.obs_offset + _uniform(rng, np.shape(obs), self.obs_noise_low, self.obs_noise_high)

    def corrupt_displacement(self, dxyz: Array, rng: Rng) -> Array:
        return dxyz + self.act_offset + _uniform(rng, np.shape(dxyz), self.act_noise_low, self.act_noise_high)

    def joint_errors(self, rng: Rng) -> tuple[Array, Array]:
        """This step's (encoder error, gain factor), (7,) each: readings minus true joint angles (rad),
        and how far each joint moves per commanded radian. Exactly 0 and 1 for a clean robot.

        One draw serves both (a clean step pays for one random draw, not two).
        """
        low = _stack([self.enc_noise_low, self.gain_noise_low], rng)
        high = _stack([self.enc_noise_high, self.gain_noise_high], rng)
        noise = _uniform(rng, np.shape(low), low, high)
        return self.enc_offset + noise[0], 1.0 + self.gain_offset + noise[1]

    def reset_encoder_error(self) -> Array:
        """The readings' error at a reset: the middle of the EV range, no draw. (The auto-reset
        resets every robot at every step, so a draw there would cost every step; 0 when clean.)"""
        return self.enc_offset + 0.5 * (self.enc_noise_low + self.enc_noise_high)


def in_use(perturbations: Perturbation) -> dict[str, jax.Array]:
    """Which of the error kinds' machinery any robot of `perturbations` (any leading axes) needs, as
    scalar flags: "joint_noise" (EV/GV draws), "encoder" (EF/EV: the true fingertip differs
    from the believed one), "delay" (DI/DO ring buffers).

    The batched env branches on them (`lax.cond` on a flag of the whole batch, so one branch
    runs): a batch of the paper's kinds pays for none of it and computes exactly what it did
    before these kinds existed; when any robot needs one, every robot runs it on its own data,
    zeros included, which gives a clean robot the same values up to float rounding (XLA fuses
    the program differently). Runs vmapped together (a sweep's group) share the flags.
    """
    p = perturbations
    return {
        "joint_noise": jnp.any(p.enc_noise_high != p.enc_noise_low) | jnp.any(p.gain_noise_high != p.gain_noise_low),
        "encoder": jnp.any(p.enc_offset != 0) | jnp.any(p.enc_noise_low != 0) | jnp.any(p.enc_noise_high != 0),
        "delay": jnp.any(p.obs_delay != 0) | jnp.any(p.act_delay != 0),
    }


# The same errors serve the MJX task (jax arrays, a PRNG key) and the plain-MuJoCo env
# (numpy leaves, a numpy Generator), so the formula lives here once.
Array = jax.Array | np.ndarray
Rng = jax.Array | np.random.Generator


def _stack(arrays: list[Array], rng: Rng) -> Array:
    return np.stack(arrays) if isinstance(rng, np.random.Generator) else jnp.stack(arrays)


def _uniform(rng: Rng, shape: tuple[int, ...], low: Array, high: Array) -> Array:
    if isinstance(rng, np.random.Generator):
        return rng.uniform(low, high, size=shape)
    return jax.random.uniform(rng, shape, minval=low, maxval=high)


def clean(obs_size: int) -> Perturbation:
    """The perturbation of an unperturbed robot (all zeros) of a task with `obs_size` observations."""
    zo, zc, zj = jnp.zeros(obs_size), jnp.zeros(COMMAND_SIZE), jnp.zeros(JOINTS)
    zero_steps = jnp.zeros((), jnp.int32)
    return Perturbation(
        obs_offset=zo, obs_noise_low=zo, obs_noise_high=zo, act_offset=zc, act_noise_low=zc, act_noise_high=zc,
        perturbed=jnp.zeros((), bool), enc_offset=zj, enc_noise_low=zj, enc_noise_high=zj, gain_offset=zj,
        gain_noise_low=zj, gain_noise_high=zj, base_offset=jnp.zeros(BASE_SIZE), obs_delay=zero_steps,
        act_delay=zero_steps,
    )  # fmt: skip


def offset_signs(robot: int, size: int) -> np.ndarray:
    """Robot `robot`'s signs (+-1, `size` of them) under per-robot offsets: the same for that index
    in every scenario and on every machine (numpy's PCG64 stream, not a float computation)."""
    return np.random.default_rng([_SIGN_STREAM, robot]).choice([-1.0, 1.0], size)


def make(kind: str, magnitude: float, obs_size: int, robot: int | None = None) -> Perturbation:
    """One robot's perturbation of `kind` (a KIND_TABLE row) and magnitude `magnitude`; with `robot`
    (an index) the elements' signs are that robot's `offset_signs`, else all +.

    A delay kind's magnitude is rounded to whole control steps (`scenario` refuses fractions).
    """
    if kind not in KIND_BY_NAME:
        raise ValueError(f"unknown perturbation kind {kind!r}; expected one of {', '.join(KINDS)}")
    row = KIND_BY_NAME[kind]
    prefix = CHANNELS[row.channel]
    if row.channel in DELAY_CHANNELS:
        values = {prefix: np.asarray(round(float(magnitude)), np.int32)}
    else:
        size = obs_size if row.channel == "observation" else _SIZES[row.channel]
        hit = np.zeros(size)
        hit[list(range(size)) if row.elements is None else list(row.elements)] = row.sign * float(magnitude)
        if robot is not None:
            hit = hit * offset_signs(robot, size)
        if row.variable:
            values = {f"{prefix}_noise_low": hit, f"{prefix}_noise_high": 2 * hit}
        else:
            values = {f"{prefix}_offset": hit}
    return clean(obs_size).replace(perturbed=jnp.ones((), bool), **{k: jnp.asarray(v) for k, v in values.items()})


def combine(terms: tuple[tuple[str, float], ...], obs_size: int, robot: int | None = None) -> Perturbation:
    """One robot carrying every (kind, magnitude) of `terms`: their errors add (clean if none);
    `robot`: with that robot's signs (`make`)."""
    out = clean(obs_size)
    for kind, magnitude in terms:
        one = make(kind, magnitude, obs_size, robot)
        out = jax.tree.map(lambda a, b: a | b if a.dtype == bool else a + b, out, one)
    return out


@dataclasses.dataclass(frozen=True)
class MagnitudeSet:
    """Default magnitudes of a scenario's kinds: the paper's text or its released code (MAGNITUDE_SETS)."""

    name: str
    description: str
    kinds: dict[str, float]  # kind -> default magnitude, where it differs from Kind.default
    multi: dict[str, tuple[float, float]]  # -multi scenario -> its linspace range
    large: float = 0.015


MAGNITUDE_SETS: dict[str, MagnitudeSet] = {
    "paper": MagnitudeSet(
        "paper",
        "the paper's text: OF 0.005 m, IF25-multi 0.005-0.025",
        {},
        {"IF25-multi": (0.005, 0.025), "OF25-multi": (0.005, 0.025)},
    ),
    # NoisyKukaReacher (the released code): KukaEnvOutputFix adds 0.0005 to dx, KukaEnvInputFixMultiNoise
    # samples from linspace(0.005, 0.25, 25), KukaEnvOutputFixMultiNoise from linspace(0.005, 0.025, 25);
    # IF, IV and OV are the text's. The code has no -large env: 0.015 as the text.
    "code": MagnitudeSet(
        "code",
        "the released code: OF 0.0005 m, IF25-multi 0.005-0.25",
        {"OF": 0.0005},
        {"IF25-multi": (0.005, 0.25), "OF25-multi": (0.005, 0.025)},
    ),
}
DEFAULT_MAGNITUDES = "paper"


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Which robots are perturbed, how, and by how much.

    `terms[i]` is robot i's (kind, magnitude) pairs, () for a clean robot. `kinds[i]` is
    CLEAN ("clean"), a kind of KINDS, or several joined by '+'; `magnitudes[i]` is its
    (first) kind's magnitude, 0 for clean robots. Robot i's perturbation is tied to its
    index, never to an rng key.
    """

    name: str
    terms: tuple[tuple[tuple[str, float], ...], ...]
    magnitude_set: str = dataclasses.field(default=DEFAULT_MAGNITUDES, compare=False)
    offsets: str = DEFAULT_OFFSETS  # OFFSETS: every robot of a term alike, or per-robot signs

    @property
    def kinds(self) -> tuple[str, ...]:
        return tuple("+".join(k for k, _ in t) if t else CLEAN for t in self.terms)

    @property
    def magnitudes(self) -> tuple[float, ...]:
        return tuple(t[0][1] if t else 0.0 for t in self.terms)

    @property
    def num_robots(self) -> int:
        return len(self.terms)

    @property
    def perturbed_mask(self) -> np.ndarray:
        """Which robots are perturbed: their kind is not clean, whatever the magnitude."""
        return np.array([k != CLEAN for k in self.kinds])

    @property
    def group_sizes(self) -> dict[str, int]:
        """How many robots each reporting group has (0: its metrics are nan)."""
        perturbed = int(self.perturbed_mask.sum())
        return {"all": self.num_robots, "clean": self.num_robots - perturbed, "perturbed": perturbed}

    def label(self, robot: int) -> str:
        """Robot `robot`'s errors in a few characters: 'clean', 'OF 0.005', 'IF 0.005 + DI 4'."""
        return " + ".join(f"{k} {m:g}" for k, m in self.terms[robot]) or CLEAN

    def stacked(self, obs_size: int) -> Perturbation:
        """Per-robot perturbations stacked on a leading robot axis, for a task with `obs_size` observations."""
        per_robot = self.offsets == "per-robot"
        items = [combine(t, obs_size, i if per_robot else None) for i, t in enumerate(self.terms)]
        return jax.tree.map(lambda *xs: jnp.stack(xs), *items)

    def describe(self) -> str:
        """A printable per-robot table: index, kind, magnitude, effect."""
        n_pert = int(self.perturbed_mask.sum())
        mags = MAGNITUDE_SETS[self.magnitude_set]
        lines = [
            f"scenario {self.name}: {self.num_robots} robots, {n_pert} perturbed, {self.num_robots - n_pert} clean; "
            f"magnitudes {mags.name} ({mags.description})"
            + (
                "; per-robot offsets: each element's sign fixed by the robot's index"
                if self.offsets == "per-robot"
                else ""
            ),
            f"{'robot':>5}  {'kind':<6} {'magnitude':>9}  effect",
        ]
        for i, (k, t) in enumerate(zip(self.kinds, self.terms)):
            effect = "; ".join(self._effect(i, kind, m) for kind, m in t) or "-"
            magnitude = "+".join(f"{m:.4f}" for _, m in t) or f"{0.0:.4f}"
            lines.append(f"{i:>5}  {k:<6} {magnitude:>9}  {effect}")
        return "\n".join(lines)

    def _effect(self, robot: int, kind: str, magnitude: float) -> str:
        """The KIND_TABLE row's text, with the robot's signs where they are its own."""
        row = KIND_BY_NAME[kind]
        if self.offsets != "per-robot" or row.channel in DELAY_CHANNELS:
            return row.describe(magnitude)
        if row.channel == "observation":  # sized by the task, which a scenario does not know
            return f"{row.describe(magnitude)}, each element's sign the robot's own"
        signs = offset_signs(robot, _SIZES[row.channel])
        hit = range(len(signs)) if row.elements is None else row.elements
        return f"{row.describe(magnitude)}, signs {''.join('+' if signs[j] > 0 else '-' for j in hit)}"


# Named scenarios of the paper (Fig. 2 and Fig. 3).
SCENARIO_NAMES: tuple[str, ...] = (
    ("base",)
    + tuple(f"{k}{n}" for k in PAPER_KINDS for n in (5, 15, 25))
    + ("IF15-large", "OF15-large", "IF25-multi", "OF25-multi")
)
# [1-9][0-9]* under re.ASCII and fullmatch: no Unicode digits (IF٥), no trailing newline, no IF0
# (that is base under another name) and no leading zeros (IF05 would be IF5 under another name).
_TERM = re.compile(rf"({'|'.join(KINDS)})([1-9][0-9]*)", re.ASCII)
GRAMMAR = (
    "{" + ",".join(PAPER_KINDS) + "}<count> or {" + ",".join(k for k in KINDS if k not in PAPER_KINDS) + "}<count>, "
    "terms joined by '+' (e.g. IF5+EF5)"
)


def _unknown(name: str) -> ValueError:
    return ValueError(f"unknown scenario {name!r}; valid names: {', '.join(SCENARIO_NAMES)} or {GRAMMAR}")


def _check_magnitude(kind: Kind, magnitude: float) -> float:
    validate.real("magnitude", magnitude, 0.0, kind.limit)
    if kind.unit == "steps" and magnitude != int(magnitude):
        raise ValueError(f"magnitude of {kind.name} is a whole number of control steps, got {magnitude!r}")
    return float(magnitude)


def differs_between_sets(name: str, robots: int = DEFAULT_ROBOTS, magnitude: float | None = None) -> bool:
    """Whether the magnitude set changes scenario `name` (OF and IF25-multi; not base, IF, IV,
    OV, -large, OF25-multi): runs of the others are the same whichever set they name."""
    first, *others = (scenario(name, robots, magnitude, m) for m in MAGNITUDE_SETS)
    return any(other != first for other in others)  # Scenario equality ignores the set's name


def scenario(
    name: str,
    robots: int = DEFAULT_ROBOTS,
    magnitude: float | None = None,
    magnitudes: str = DEFAULT_MAGNITUDES,
    offsets: str = DEFAULT_OFFSETS,
) -> Scenario:
    """Build a named scenario (see SCENARIO_NAMES) or a custom one of `<kind><count>` terms (GRAMMAR).

    Each term perturbs the last `count` robots, so robot 0 is clean unless a term covers every
    robot. `magnitude` overrides every term's default magnitude (the terms must then share one
    unit); otherwise each kind takes its default from the `magnitudes` set (MAGNITUDE_SETS), and
    the -large and -multi scenarios theirs: 0.015, and linspace over the set's range. `offsets`
    (OFFSETS): every perturbed robot of a term alike, or each with its own signs.
    """
    validate.name("scenario", name)
    validate.whole("robots", robots, 1, validate.MAX_ROBOTS)
    if magnitudes not in MAGNITUDE_SETS:
        raise ValueError(f"unknown magnitude set {magnitudes!r}; expected one of {', '.join(MAGNITUDE_SETS)}")
    if offsets not in OFFSETS:
        raise ValueError(f"offsets must be one of {', '.join(OFFSETS)}, got {offsets!r}")
    mags = MAGNITUDE_SETS[magnitudes]
    body, _, suffix = name.partition("-")
    terms: list[tuple[Kind, int]] = []
    if name != "base":
        for part in body.split("+"):
            match = _TERM.fullmatch(part)
            if not match or suffix not in ("", "large", "multi") or (suffix and name not in SCENARIO_NAMES):
                raise _unknown(name)
            terms.append((KIND_BY_NAME[match.group(1)], int(match.group(2))))
        kinds = [k.name for k, _ in terms]
        if len(set(kinds)) != len(kinds):
            raise ValueError(f"scenario {name} names a kind twice; give each kind one term")
    for _, count in terms:
        if count > robots:
            raise ValueError(f"scenario {name} perturbs {count} robots but only {robots} robots were asked for")
    if magnitude is not None:
        if len({k.unit for k, _ in terms}) > 1:
            units = ", ".join(f"{k.name} in {k.unit or 'a fraction'}" for k, _ in terms)
            raise ValueError(f"a magnitude sets every term of {name}, whose units differ ({units}); leave it out")
        for kind, _ in terms:
            _check_magnitude(kind, magnitude)
        if not terms:
            validate.real("magnitude", magnitude, 0.0, validate.MAX_MAGNITUDE)
    per_robot: list[list[tuple[str, float]]] = [[] for _ in range(robots)]
    for kind, count in terms:
        if suffix == "multi":
            lo, hi = mags.multi[name]
            values = list(np.linspace(lo, hi, count)) if magnitude is None else [magnitude] * count
        else:
            default = mags.large if suffix == "large" else mags.kinds.get(kind.name, kind.default)
            values = [default if magnitude is None else magnitude] * count
        for robot, value in zip(range(robots - count, robots), values):
            per_robot[robot].append((kind.name, float(value)))
    return Scenario(name=name, terms=tuple(tuple(t) for t in per_robot), magnitude_set=magnitudes, offsets=offsets)
