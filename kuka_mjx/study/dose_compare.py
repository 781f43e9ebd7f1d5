"""The dose report's tests: each control against the shared run, and the robust method against its goal.

Every difference pairs seeds (seed k starts every run of a cell from the same rng: the same networks
where their shapes agree) and is read with stats.PAIRED; each table's p-values are adjusted together
by Holm, and a verdict is drawn only from an adjusted p-value.

The method's goal is the issue's, as stated: the perturbed group's success within `MARGIN` of the
higher of its *alone* control and the *all perturbed* run (the higher by mean over seeds), and the
clean group no worse than the shared policy's, within the same margin. Both are tests against
-MARGIN, not against 0: "within 0.05" is shown where the difference's interval lies above -0.05
(adjusted p < 0.05), refuted where it lies below, undecided otherwise.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from kuka_mjx import perturbations as pert
from kuka_mjx.study import stats
from kuka_mjx.study.controls import OBSERVING
from kuka_mjx.study.dose_grid import Cell, cell_name
from kuka_mjx.study.stats import p_text

MARGIN = 0.05  # "within 0.05" of the issue: the method's goal and the clean group's allowance
METHOD = "oversampled-history"  # study.controls: the robust method's run
# The methods judged against the goal: the method, its ablation without the history observation,
# which is a method in its own right (and does at least as well in these data), and the diagnostic
# told each robot's group (privileged: what the goal would need if the groups were told apart), and
# the calibration check a fleet could make in the flag's place, with and without the extra robots, and
# the same reading taken where the last reach ended, with and without them.
METHODS = (
    METHOD, "oversampled", "oversampled-group", "oversampled-calibration", "shared-calibration",
    "oversampled-last-reach", "shared-last-reach",
)  # fmt: skip
# (first, second): first - second, the perturbed group, for every controlled cell that has both
CONTRASTS = (
    ("shared", "alone"),
    ("shared", "alone-total"),
    ("alone-total", "alone"),
    ("shared", "independent"),
    ("oversampled-history", "shared"),  # what the method gains for the minority
    ("oversampled", "shared"),  # what the extra robots alone gain
    ("oversampled-history", "oversampled"),  # what the history observation adds to the extra robots
    ("oversampled-group", "oversampled"),  # what telling each robot its group adds to them
    ("oversampled-calibration", "oversampled"),  # what a calibration check adds to them
    ("shared-calibration", "shared"),  # what a calibration check alone adds to the shared run
    ("oversampled-calibration", "shared-calibration"),  # what the extra robots add to a calibrated policy
    ("oversampled-last-reach", "oversampled"),  # what the last reach's reading adds to the extra robots
    ("shared-last-reach", "shared"),  # what it alone adds to the shared run
    ("oversampled-last-reach", "shared-last-reach"),  # what the extra robots add to it
    ("oversampled-last-reach", "oversampled-calibration"),  # the last reach's reading against the check
    ("shared-last-reach", "shared-calibration"),  # the same without the extra robots
)


def _holm_rows(rows: Sequence[tuple[Sequence[str], stats.Difference]]) -> list[str]:
    """A table's rows: each row's leading cells, then its difference, p and Holm's p over all the rows."""
    adjusted = stats.holm([d.p for _, d in rows])
    return [
        f"| {' | '.join(cells)} | {d.text('+.2f')} ({d.n}) | {p_text(d.p)} | {p_text(adj)} |"
        for (cells, d), adj in zip(rows, adjusted)
    ]


def _arm(every: Sequence[Cell], kind: str, count: int, magnitude: float, control: str | None) -> Cell | None:
    return next(
        (c for c in every if (c.kind, c.count, c.magnitude, c.control) == (kind, count, magnitude, control)), None
    )


def paired(a: Cell, b: Cell, ga: str, gb: str, reps: int, null: float = 0.0) -> stats.Difference:
    """a's group `ga` minus b's group `gb` over the seeds both have."""
    seeds = sorted(set(a.seeds) & set(b.seeds))
    x = np.array([a.success[ga][a.seeds.index(k)] for k in seeds])
    y = np.array([b.success[gb][b.seeds.index(k)] for k in seeds])
    return stats.compare_paired([x], [y], reps, null=null)


def controls_tests(every: Sequence[Cell], reps: int = stats.REPS) -> list[str]:
    """The table of CONTRASTS with Holm over all its rows."""
    cells = sorted({(c.kind, c.count, c.magnitude) for c in every if c.control is not None})
    rows = []
    for kind, count, m in cells:
        for first, second in CONTRASTS:
            a = _arm(every, kind, count, m, None if first == "shared" else first)
            b = _arm(every, kind, count, m, None if second == "shared" else second)
            if a is not None and b is not None:
                d = paired(a, b, "perturbed", "perturbed", reps)
                rows.append(((cell_name(kind, count, m), f"{first} − {second}"), d))
    if not rows:
        return []
    return [
        "## Seed-paired tests: the controls and the method against the shared run and each other",
        "",
        f"The perturbed group's success, first arm minus second, seed-paired [{stats.PAIRED.caption()}]; "
        f"p against 0, and Holm's adjusted p over the {len(rows)} rows of this table.",
        "",
        "| cell | difference | value [interval] (seeds) | p | Holm p |",
        "|---|---|---|---|---|",
        *_holm_rows(rows),
        "",
    ]


def minority_tests(every: Sequence[Cell], robots: int = pert.DEFAULT_ROBOTS, reps: int = stats.REPS) -> list[str]:
    """A minority against a whole team under the same error: each shared cell's perturbed group
    minus the all-perturbed run's (count `robots`) at its kind and magnitude, Holm over the table."""
    rows = []
    for c in sorted(every, key=lambda c: (c.kind, c.magnitude, c.count)):
        team = _arm(every, c.kind, robots, c.magnitude, None)
        if c.control is None and c.count < robots and team is not None:
            rows.append(((cell_name(c.kind, c.count, c.magnitude),), paired(c, team, "perturbed", "perturbed", reps)))
    if not rows:
        return []
    return [
        "## A minority against a whole team under the same error",
        "",
        f"The perturbed group's success in a shared run minus the all-perturbed run's ({robots} perturbed robots) "
        f"at the same kind and magnitude, seed-paired [{stats.PAIRED.caption()}]; p against 0, and Holm's "
        f"adjusted p over the {len(rows)} rows of this table.",
        "",
        "| cell | minority − all perturbed (seeds) | p | Holm p |",
        "|---|---|---|---|",
        *_holm_rows(rows),
        "",
    ]


def clean_alone_tests(
    found: Sequence[Cell], alone: dict[int, dict[int, float]], robots: int = pert.DEFAULT_ROBOTS, reps: int = stats.REPS
) -> list[str]:
    """The clean group of each shared cell minus its clean-alone control (study.controls: the run's
    clean robots trained as a team of their own, at the same env steps per robot), Holm over the
    table. Below 0: the clean robots do worse beside the perturbed ones than alone, at the same
    samples per robot; the difference is the perturbed robots' effect on them (interference), not
    a share of the samples lost."""
    rows, teams = [], set()
    for c in sorted(found, key=lambda c: (c.kind, c.count, c.magnitude)):
        clean = robots - c.count
        by_seed = alone.get(clean, {})
        seeds = tuple(k for k in c.seeds if k in by_seed)
        if c.control is not None or c.count >= robots or not seeds:
            continue
        success = {"clean": np.array([by_seed[k] for k in seeds])}
        team = dataclasses.replace(c, seeds=seeds, success=success, control="clean-alone")
        rows.append(((cell_name(c.kind, c.count, c.magnitude), str(clean)), paired(c, team, "clean", "clean", reps)))
        teams.add(clean)
    if not rows:
        return []
    out = [
        "## The clean group against the clean robots alone",
        "",
        "The clean group's success in a shared run minus its *clean-alone* control's (the run's clean robots "
        "trained without the perturbed ones, the same env steps per robot: one run per seed serves every cell "
        f"of a count), seed-paired [{stats.PAIRED.caption()}]; p against 0, and Holm's adjusted p over the "
        f"{len(rows)} rows of this table.",
        "",
    ]
    for clean in sorted(teams):
        level = stats.estimates({"alone": np.array(list(alone[clean].values()))}, reps)["alone"]["mean"]
        out.append(f"- clean-alone, {clean} robots: {level.text('.2f')} ({level.n} seeds) [{stats.MEAN.caption()}]")
    return out + [
        "",
        "| cell | clean robots | shared − clean alone (seeds) | p | Holm p |",
        "|---|---|---|---|---|",
        *_holm_rows(rows),
        "",
    ]


def method_tests(every: Sequence[Cell], reps: int = stats.REPS) -> list[str]:
    """Each of METHODS against the goal in every cell where it ran, Holm over the table."""
    rows = []
    ran = (c for c in every if c.control in METHODS)
    for c in sorted(ran, key=lambda c: (c.kind, c.count, c.magnitude, METHODS.index(c.control))):
        cell = f"{cell_name(c.kind, c.count, c.magnitude)}, {c.control}"
        shared = _arm(every, c.kind, c.count, c.magnitude, None)
        targets = [
            t
            for t in (
                _arm(every, c.kind, c.count, c.magnitude, "alone"),
                _arm(every, c.kind, pert.DEFAULT_ROBOTS, c.magnitude, None),
            )
            if t is not None
        ]
        if targets:
            target = max(targets, key=lambda t: float(np.mean(t.success["perturbed"])))
            label = "alone" if target.control == "alone" else "all perturbed"
            d = paired(c, target, "perturbed", "perturbed", reps, -MARGIN)
            rows.append((cell, f"perturbed: method − {label} (the higher)", d))
        if shared is not None:
            rows.append((cell, "clean: method − shared", paired(c, shared, "clean", "clean", reps, -MARGIN)))
    if not rows:
        return []
    adjusted = stats.holm([d.p for *_, d in rows])
    ran_here = [m for m in METHODS if any(c.control == m for c in every)]
    own = [m for m in ran_here if m in OBSERVING]  # those observing more than the controls do
    first_layer = ""  # where the seed pairs less than every weight
    if own:
        owners, observations = _and([f"{m}'s" for m in own]), _and(list(dict.fromkeys(OBSERVING[m] for m in own)))
        first_layer = (
            f"{owners} networks differ from the controls' in their first layer (the {observations} observations), "
            "so there a seed pairs the rng, not every weight."
        )
    out = [
        f"## The robust methods ({', '.join(ran_here)}) against the goal",
        "",
        f"Goal: the perturbed group within {MARGIN} of the higher of *alone* and *all perturbed*, and the clean "
        f"group within {MARGIN} of the shared policy's (no worse). Seed-paired differences "
        f"[{stats.PAIRED.caption()}]; p against −{MARGIN}, Holm over the {len(rows)} rows. *shown*: adjusted "
        f"p < 0.05 with the difference above −{MARGIN}; *refuted*: adjusted p < 0.05 below it; else *undecided*. "
        + first_layer,
        "",
        f"| cell | difference | value [interval] (seeds) | p vs −{MARGIN} | Holm p | within {MARGIN} |",
        "|---|---|---|---|---|---|",
    ]
    by_cell: dict[str, list[str]] = {}
    for (cell, name, d), adj in zip(rows, adjusted):
        v = verdict(d, adj)
        by_cell.setdefault(cell, []).append(v)
        out.append(f"| {cell} | {name} | {d.text('+.2f')} ({d.n}) | {p_text(d.p)} | {p_text(adj)} | {v} |")
    out.append("")
    for cell, verdicts in by_cell.items():  # reached only if both of its rows are shown
        reached = len(verdicts) == 2 and all(v == "shown" for v in verdicts)
        missed = "refuted" in verdicts
        out.append(f"- {cell}: goal {'reached' if reached else 'missed' if missed else 'not decided'}.")
    return out + [""]


def decided(d: stats.Difference, adjusted_p: float) -> bool:
    """Whether a test decides: an adjusted p below 0.05 and stats.MIN_SEEDS seeds at least."""
    return d.decides and math.isfinite(adjusted_p) and adjusted_p < 0.05


def verdict(d: stats.Difference, adjusted_p: float) -> str:
    """shown / refuted / undecided for "the difference is above -MARGIN", from its adjusted p."""
    if not decided(d, adjusted_p):
        return "undecided"
    return "shown" if d.value > -MARGIN else "refuted"


def _and(words: Sequence[str]) -> str:
    """The words joined as prose: a; a and b; a, b and c."""
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} and {words[-1]}"
