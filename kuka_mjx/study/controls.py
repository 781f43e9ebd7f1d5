"""The dose-response study's controls: what the shared policy's perturbed robots would do without
the clean ones, or without sharing (docs/dose).

Each control turns a run of the shared policy into another run, named after it with the control's
name before the seed (`OF5-m0.005-alone-s0`), so a sweep plans, batches and resumes it like any run
and the reports keep it apart from the run it controls:

  alone        the perturbed robots as a team of their own (robots = the scenario's count), each
               robot getting as many env steps as in the shared run: what they learn without the
               clean robots when they are not starved of their own experience either
  alone-total  the same team with the shared run's env steps in all (6x per robot for 5 of 30):
               what the minority learns with every sample the shared run spent
  independent  the shared run's robots and budget, one policy per robot (agent "independent"):
               what no sharing at all gives each robot
  clean-alone  the clean robots as a team of their own (base, robots = the run's clean count), each
               robot getting as many env steps as in the shared run: what the clean group learns
               without the perturbed robots. It depends on the count only, not on the kind or
               the magnitude, so one run per seed (`base15-clean-alone-s0`) controls every cell
               of that count

and one robust method, planned the same way so it pairs seed by seed with the run it tries to mend,
with its ablation:

  oversampled-history
               the clean robots as in the shared run, and the perturbed robots' error simulated on
               as many robots as the whole fleet (OF5 of 30: 25 clean + 30 OF robots), each robot
               getting the shared run's env steps (so the same updates, 55/30 of the env steps);
               with the history observation, so the one policy can tell a pushed robot from a
               clean one. In simulation the number of robots carrying a modelled error is a choice:
               this gives the minority the experience a fleet of its own would get, without taking
               any from the clean robots
  oversampled  the same without the history observation: what the extra robots alone do
  oversampled-group
               the same with the "group" observation instead (a flag: 1 on a robot that carries
               the error, 0 on a clean one): privileged, as the oracle is, so a diagnostic, not
               a method a fleet could deploy: whether one policy told its group serves both
               groups, i.e. whether telling the groups apart is what the others lack
  oversampled-calibration
               the same with the "calibration" observation instead (a check made once per episode
               at the start pose: where an external measurement places the fingertip, less where
               the robot's kinematics place it, with a camera's noise): what a fleet could measure
               in place of the flag under an encoder or base error (EF/BF), which a robot's own
               observations cannot reveal
  shared-calibration
               the shared run's robots and budget with the calibration observation and no extra
               robots (oversampled-calibration's ablation): whether telling the groups apart is
               enough, or the minority also needs the experience of a fleet
  oversampled-last-reach
               oversampled with the "last-reach" observation: the same difference, measured where
               each robot's previous reach ended (a camera watching the reaches, no check of its
               own), one episode late: the other source a fleet has, the outcomes of past reaches
  shared-last-reach
               the shared run with the last-reach observation, no extra robots (its ablation)

The *all perturbed* control is a grid's count of 30, and the physical limit a scripted
controller (kuka_mjx.envs.scripted), neither trained here.
"""

from __future__ import annotations

import dataclasses
import re

from kuka_mjx import perturbations as pert
from kuka_mjx.envs.reach_config import Observation
from kuka_mjx.runs.config import TrainConfig

CONTROLS: dict[str, str] = {
    "alone": "the perturbed robots alone, the shared run's env steps per robot",
    "alone-total": "the perturbed robots alone, the shared run's env steps in all",
    "independent": "the shared run's robots and budget, one policy per robot",
    "clean-alone": "the clean robots alone, the shared run's env steps per robot",
    "oversampled-history": "the method: the perturbed robots' error on as many robots as the fleet, "
    "the clean ones kept, the same env steps per robot, the history observation",
    "oversampled": "oversampled-history without the history observation (its ablation)",
    "oversampled-group": "oversampled with a flag telling each robot its group (privileged: a diagnostic)",
    "oversampled-calibration": "oversampled with a calibration check of each robot's kinematics at its start pose",
    "shared-calibration": "the shared run with the calibration check, no extra robots",
    "oversampled-last-reach": "oversampled with the check read where each robot's previous reach ended",
    "shared-last-reach": "the shared run with the last reach's reading, no extra robots",
}
# The oversampled controls and the observation each trains with.
OVERSAMPLED: dict[str, Observation | None] = {
    "oversampled": None,
    "oversampled-history": "history",
    "oversampled-group": "group",
    "oversampled-calibration": "calibration",
    "oversampled-last-reach": "last-reach",
}
# The controls whose policy observes more than the shared run's, and what.
SHARED_OBSERVING: dict[str, Observation] = {"shared-calibration": "calibration", "shared-last-reach": "last-reach"}
OBSERVING: dict[str, Observation] = {k: v for k, v in OVERSAMPLED.items() if v} | SHARED_OBSERVING


class ControlError(ValueError):
    """A control that does not apply to a run (alone of a run without perturbed robots)."""


def control_config(config: TrainConfig, control: str) -> TrainConfig:
    """The run that controls `config` (a shared-policy run) as `control` says."""
    if control == "independent":
        return dataclasses.replace(config, agent="independent")
    if control not in CONTROLS:
        raise ControlError(f"unknown control {control!r}; expected one of {', '.join(CONTROLS)}")
    if control == CLEAN_ALONE:
        return _clean_alone(config)
    team = config.make_scenario().group_sizes["perturbed"]
    if team == 0:
        raise ControlError(f"{config.scenario} has no perturbed robots to train alone")
    if team == config.robots:  # the run is its own alone control already
        raise ControlError(f"{config.scenario} perturbs all {config.robots} robots: it is its own '{control}'")
    if control in OVERSAMPLED:
        return _oversampled(config, team, OVERSAMPLED[control])
    if control in OBSERVING:
        return config.with_fields(observation=OBSERVING[control])
    alone = dataclasses.replace(config, robots=team)
    return alone if control == "alone-total" else _per_robot_budget(alone, config)


CLEAN_ALONE = "clean-alone"


def control_run_name(config: TrainConfig, control: str, shared_name: str) -> str:
    """The directory name of the `control` run `config` (control_config's), `shared_name` being the
    shared run's: the control's name before the seed, except clean-alone, named by its robots
    (`base15-clean-alone-s0`) because it is the same run for every kind and magnitude of a count."""
    if control == CLEAN_ALONE:
        return f"base{config.robots}-{control}-s{config.seed}"
    return f"{shared_name.removesuffix(f'-s{config.seed}')}-{control}-s{config.seed}"


def _clean_alone(config: TrainConfig) -> TrainConfig:
    sizes = config.make_scenario().group_sizes
    if sizes["perturbed"] == 0:
        raise ControlError(f"{config.scenario} has no perturbed robots: it is its own '{CLEAN_ALONE}'")
    if sizes["clean"] == 0:
        raise ControlError(f"{config.scenario} has no clean robots to train alone")
    team = dataclasses.replace(config, scenario="base", magnitude=None, robots=sizes["clean"])
    return _per_robot_budget(team, config)


def _per_robot_budget(team: TrainConfig, shared: TrainConfig) -> TrainConfig:
    """`team` (fewer robots than `shared`) at `shared`'s env steps per robot: the budget and the
    evaluation spacing shrink alike, so the number of updates stays."""
    share = team.robots / shared.robots
    return dataclasses.replace(
        team,
        total_steps=max(1, round(shared.total_steps * share)),
        eval_every=max(1, round(shared.eval_every * share)),
    )


def _oversampled(config: TrainConfig, team: int, observation: Observation | None) -> TrainConfig:
    """`config` with its one perturbed term carried by `config.robots` robots beside its clean ones,
    observing `observation` (None: as `config` does)."""
    term = re.fullmatch(rf"({'|'.join(pert.KINDS)}){team}", config.scenario)
    if term is None:  # several kinds, or a -large/-multi scenario: no one term to replicate
        raise ControlError(f"oversampling needs a one-kind scenario such as OF5, got {config.scenario}")
    robots = config.robots - team + config.robots
    scale = robots / config.robots  # the same env steps per robot, so the same updates and evaluations
    return dataclasses.replace(
        config if observation is None else config.with_fields(observation=observation),
        scenario=f"{term.group(1)}{config.robots}",
        robots=robots,
        total_steps=round(config.total_steps * scale),
        eval_every=round(config.eval_every * scale),
    )


def control_of(name: str, seed: int) -> str | None:
    """The control a run directory named `name` (of seed `seed`) was planned as, or None."""
    stem = name.removesuffix(f"-s{seed}")
    return next((c for c in sorted(CONTROLS, key=len, reverse=True) if stem.endswith(f"-{c}")), None)
