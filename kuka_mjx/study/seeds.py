"""Many seeds of one configuration, summarised as a learning claim needs: mean, min, an interval.

    python -m kuka_mjx.study.seeds NAME=EVALUATIONS.json [NAME=...] [--group clean] [--curves OUT.png]

Each EVALUATIONS.json is what `python -m kuka_mjx.evaluate RUN... --json` writes (the final
policies re-evaluated on many fresh episodes). Prints one Markdown row per NAME: every seed's
success, the mean with a 95 % bootstrap confidence interval over seeds (scipy.stats.bootstrap,
BCa), the interquartile mean and the minimum. With --curves, draws each NAME's success curves
from its runs' metrics.csv: the mean over seeds, and the band from the worst to the best seed.
"""

from __future__ import annotations

import argparse
import csv
import json
import warnings
from pathlib import Path

import numpy as np
from scipy import stats


def seed_successes(evaluations: Path, group: str = "all") -> tuple[list[str], np.ndarray]:
    """Run directories and their final success rates in `group`, from an evaluate --json file."""
    records = json.loads(evaluations.read_text())
    return [r["run"] for r in records], np.array([r[group]["success"] for r in records], float)


def summary(successes: np.ndarray, seed: int = 0) -> dict[str, float]:
    """Mean, its 95 % bootstrap interval over seeds, interquartile mean and minimum."""
    with warnings.catch_warnings():  # all seeds equal: BCa is undefined (handled below), not news
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        ci = stats.bootstrap((successes,), np.mean, confidence_level=0.95, method="BCa", random_state=seed)
    low, high = ci.confidence_interval
    if not np.isfinite(low):  # BCa is undefined when every seed has the same value
        low = high = float(successes.mean())
    return {
        "mean": float(successes.mean()),
        "ci_low": float(low),
        "ci_high": float(high),
        "iqm": float(stats.trim_mean(successes, 0.25)),
        "min": float(successes.min()),
    }


def table(named: dict[str, Path], group: str) -> str:
    lines = [
        f"| configuration | seeds | {group} success per seed (re-evaluated) | mean [95 % CI] | IQM | min |",
        "|---|---|---|---|---|---|",
    ]
    for name, path in named.items():
        _, s = seed_successes(path, group)
        m = summary(s)
        per_seed = " / ".join(f"{x:.2f}" for x in s)
        lines.append(
            f"| {name} | {len(s)} | {per_seed} | **{m['mean']:.3f}** [{m['ci_low']:.3f}, {m['ci_high']:.3f}] "
            f"| {m['iqm']:.3f} | {m['min']:.2f} |"
        )
    return "\n".join(lines)


def plot_curves(named: dict[str, Path], group: str, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.8))
    for name, path in named.items():
        runs, _ = seed_successes(path, group)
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
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="kuka_mjx.study.seeds", description=__doc__.split("\n")[0])
    p.add_argument("named", nargs="+", metavar="NAME=EVALUATIONS.json")
    p.add_argument("--group", default="all", choices=("all", "clean", "perturbed"))
    p.add_argument("--curves", type=Path, help="also draw the success curves into this PNG")
    args = p.parse_args(argv)
    named = {}
    for item in args.named:
        name, sep, path = item.partition("=")
        if not sep or not Path(path).is_file():
            p.error(f"expected NAME=EVALUATIONS.json with an existing file, got {item!r}")
        named[name] = Path(path)
    print(table(named, args.group))
    if args.curves:
        plot_curves(named, args.group, args.curves)
        print(f"wrote {args.curves}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
