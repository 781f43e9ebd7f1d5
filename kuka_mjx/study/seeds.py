"""Many seeds of one configuration, summarised as a learning claim needs: mean, min, an interval.

    python -m kuka_mjx.study.seeds NAME=EVALUATIONS.json [NAME=...] [--group clean] [--curves OUT.png]
        [--scenario OF5] [--against NAME]

Each EVALUATIONS.json is what `python -m kuka_mjx.evaluate RUN... --json` writes (the final
policies re-evaluated on many fresh episodes). Prints one Markdown row per NAME: every seed's
success, the mean with its interval over seeds (the study's one method for a mean over seeds,
kuka_mjx.study.stats.MEAN: rliable's percentile bootstrap, expanded), the interquartile mean and
the minimum. With --curves, draws each NAME's success curves
from its runs' metrics.csv: the mean over seeds, and the band from the worst to the best seed.
--scenario keeps the runs of one scenario (read from each run's config.json), so a study's
evaluations.json can be one NAME; --against NAME adds each row's difference from that row, with
the study report's two-sample bootstrap interval (stats.DIFF; bold where it excludes 0). The
table's caption line names both methods.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from kuka_mjx.runs.config import config_from_json
from kuka_mjx.runs.rundir import replace_atomic
from kuka_mjx.study import stats as study_stats


def seed_successes(evaluations: Path, group: str = "all", scenario: str | None = None) -> tuple[list[str], np.ndarray]:
    """Run directories and their final success rates in `group`, from an evaluate --json file
    (only `scenario`'s runs when given; ValueError if there are none)."""
    records = json.loads(evaluations.read_text())
    if scenario is not None:
        records = [r for r in records if config_from_json(Path(r["run"])).scenario == scenario]
        if not records:
            raise ValueError(f"{evaluations} has no run of scenario {scenario}")
    lacking = [r["run"] for r in records if group not in r]
    if lacking:  # e.g. --group perturbed on runs with no perturbed robot
        raise ValueError(f"{evaluations}: {len(lacking)} run(s) have no {group} group, the first {lacking[0]}")
    return [r["run"] for r in records], np.array([r[group]["success"] for r in records], float)


def summaries(samples: dict[str, np.ndarray], seed: int = 0, apart: bool = False) -> dict[str, dict[str, float]]:
    """summary() of each sample, their intervals in one rliable call per sample size (it is slow per
    call), or with `apart` one call per sample, so a sample's interval is the same whatever others
    are summarised beside it (stats.estimates_apart)."""
    est = (study_stats.estimates_apart if apart else study_stats.estimates)(samples, seed=seed)
    out = {}
    for name, x in samples.items():
        e = est[name]["mean"]
        low, high = (e.low, e.high) if np.isfinite(e.low) else (e.value, e.value)  # one seed: a point
        out[name] = {
            "mean": float(x.mean()),
            "ci_low": float(low),
            "ci_high": float(high),
            "iqm": float(stats.trim_mean(x, 0.25)),
            "min": float(x.min()),
        }
    return out


def summary(successes: np.ndarray, seed: int = 0) -> dict[str, float]:
    """Mean, its interval over seeds (stats.MEAN), interquartile mean and minimum."""
    return summaries({"x": np.asarray(successes, float)}, seed)["x"]


def caption(against: bool = False) -> str:
    text = f"Intervals: mean over seeds, {study_stats.MEAN.caption()}"
    return text + (f"; differences, {study_stats.DIFF.caption()}." if against else ".")


def table(named: dict[str, Path], group: str, scenario: str | None = None, against: str | None = None) -> str:
    """One Markdown row per configuration; with `against`, a column of each one minus that one."""
    successes = {name: seed_successes(path, group, scenario)[1] for name, path in named.items()}
    extra = f" − {against} [95 % interval] |" if against else ""
    lines = [
        f"| configuration | seeds | {group} success per seed (re-evaluated) | mean [95 % interval] | IQM | min "
        f"|{extra}",
        "|---|---|---|---|---|---|" + ("---|" if against else ""),
    ]
    summed = summaries(successes, apart=True)  # a row reads the same in every table (sweeps.seeds)
    for name, s in successes.items():
        m = summed[name]
        per_seed = " / ".join(f"{x:.2f}" for x in s)
        row = (
            f"| {name} | {len(s)} | {per_seed} | **{m['mean']:.3f}** [{m['ci_low']:.3f}, {m['ci_high']:.3f}] "
            f"| {m['iqm']:.3f} | {m['min']:.2f} |"
        )
        if against == name:
            row += " — |"
        elif against:
            diff = study_stats.compare([s], [successes[against]])
            row += f" **{diff.text('+.3f')}** |" if diff.sign else f" {diff.text('+.3f')} |"
        lines.append(row)
    return "\n".join([*lines, "", caption(bool(against))])


def plot_curves(named: dict[str, Path], group: str, out: Path, scenario: str | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.8))
    for name, path in named.items():
        runs, _ = seed_successes(path, group, scenario)
        curves = []
        for run in runs:
            with open(Path(run) / "metrics.csv", newline="") as f:
                rows = list(csv.DictReader(f))
            curves.append(([float(r["env_steps"]) for r in rows], [float(r[f"{group}_success"]) for r in rows]))
        n = min(len(c[0]) for c in curves)
        steps = np.array(curves[0][0][:n])
        ys = np.array([c[1][:n] for c in curves])
        (line,) = ax.plot(steps, ys.mean(0), label=f"{name} (mean of {len(runs)} seeds)")
        ax.fill_between(steps, ys.min(0), ys.max(0), color=line.get_color(), alpha=0.2)
    ax.set(xlabel="environment steps", ylabel=f"{group} success (60 episodes)", ylim=(-0.02, 1.02))
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("base on the original arm: mean over seeds, band from worst to best seed", fontsize=9)
    fig.tight_layout()
    replace_atomic(out, lambda tmp: fig.savefig(tmp, dpi=110))
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="kuka_mjx.study.seeds", description=__doc__.split("\n")[0])
    p.add_argument("named", nargs="+", metavar="NAME=EVALUATIONS.json")
    p.add_argument("--group", default="all", choices=("all", "clean", "perturbed"))
    p.add_argument("--curves", type=Path, help="also draw the success curves into this PNG")
    p.add_argument("--scenario", help="only the runs of this scenario (from each run's config.json)")
    p.add_argument("--against", metavar="NAME", help="add each row's difference from NAME's (one of the NAMEs)")
    args = p.parse_args(argv)
    named = {}
    for item in args.named:
        name, sep, path = item.partition("=")
        if not sep or not Path(path).is_file():
            p.error(f"expected NAME=EVALUATIONS.json with an existing file, got {item!r}")
        named[name] = Path(path)
    if args.against is not None and args.against not in named:
        p.error(f"--against {args.against}: not one of the NAMEs ({', '.join(named)})")
    try:
        print(table(named, args.group, args.scenario, args.against))
    except (OSError, ValueError, TypeError, KeyError) as e:  # a run's config.json missing or damaged
        print(f"kuka_mjx.study.seeds: {e}", file=sys.stderr)
        return 2
    if args.curves:
        plot_curves(named, args.group, args.curves, args.scenario)
        print(f"wrote {args.curves}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
