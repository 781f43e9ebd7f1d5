"""The report's figures: learning curves laid out like the paper's Fig. 2 and 3, final success per
scenario, and rliable's performance profiles, each group's band or interval from study/stats.py."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from kuka_mjx.runs.rundir import replace_atomic
from kuka_mjx.study import stats
from kuka_mjx.study.claims import SUCCESS_MIN
from kuka_mjx.study.results import FIG2, FIG2_COUNTS, FIG2_ROWS, FIG3, GROUPS, RunData, Study


def _curve_matrix(runs: Sequence[RunData], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Steps and the seeds x evaluations matrix of one curve (on the evaluations all seeds share)."""
    n = min(len(r.steps) for r in runs)
    return runs[0].steps[:n], np.stack([r.metrics[key][:n] for r in runs])


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


COLORS = {"clean": "tab:blue", "perturbed": "tab:red"}


def plot_grid(
    study: Study, layout: Sequence[Sequence[str | None]], metric: str, title: str, out: Path,
    bands: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> Path:  # fmt: skip
    """One panel per scenario: clean and perturbed group, mean over seeds and its 95 % band."""
    plt = _pyplot()
    from matplotlib.lines import Line2D

    rows, cols = len(layout), max(len(r) for r in layout)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.9 * rows), squeeze=False, sharex=True, sharey=True)
    for i, row in enumerate(layout):
        for j in range(cols):
            ax = axes[i][j]
            name = row[j] if j < len(row) else None
            if name is None:
                ax.set_axis_off()
                continue
            if name not in study.sums or not study.sums[name].has_curves:
                ax.text(0.5, 0.5, f"{name}: not run", ha="center", va="center", transform=ax.transAxes, color="gray")
                ax.set_title(name, fontsize=9)
                continue
            s = study.sums[name]
            steps, _ = _curve_matrix(s.runs, f"all_{metric}")
            for group, color in COLORS.items():
                mean, low, high = bands[(name, f"{group}_{metric}")]
                if not np.isfinite(mean).any():
                    continue  # base has no perturbed robots
                ax.plot(steps, mean, color=color)
                ax.fill_between(steps, low, high, color=color, alpha=0.2)
            ax.set_title(f"{name} ({s.n} seed{'s' if s.n != 1 else ''})", fontsize=9)
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("environment steps")
    for row in axes:
        row[0].set_ylabel("success rate" if metric == "success" else "episode score")
    label = "robots: mean, 95 % bootstrap band over seeds"
    handles = [Line2D([], [], color=c, label=f"{g} {label}") for g, c in COLORS.items()]
    fig.legend(handles=handles, loc="upper right", fontsize=9)
    fig.suptitle(title)
    # fixed margins: tight_layout measured every label of the 15 panels and took most of the time
    fig.subplots_adjust(left=0.07, right=0.98, bottom=1.0 / (2.9 * rows), top=1 - 0.9 / (2.9 * rows), hspace=0.35)
    replace_atomic(out, lambda tmp: fig.savefig(tmp, dpi=100))  # never a 0-byte figure on a full disk
    plt.close(fig)
    return out


def _curve_bands(study: Study) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    curves = {}
    for name, s in study.sums.items():
        if not s.has_curves:
            continue
        for group in COLORS:
            for metric in ("score", "success"):
                key = f"{group}_{metric}"
                curves[(name, key)] = _curve_matrix(s.runs, key)[1]
    return stats.curve_bands(curves, reps=study.reps)


def plot_final(study: Study, out: Path) -> Path:
    """Each scenario's final success per group: mean (dot) and IQM (diamond) with their intervals."""
    plt = _pyplot()
    names = list(study.sums)
    height = 0.32 * len(names) + 1.6
    fig, axes = plt.subplots(1, 3, figsize=(13, height), sharey=True, squeeze=False)
    y = np.arange(len(names))[::-1]
    for ax, group in zip(axes[0], GROUPS):
        for k, (stat, marker, dy) in enumerate((("mean", "o", 0.15), ("iqm", "D", -0.15))):
            e = [study.est[(n, group, "success")][stat] for n in names]
            v = np.array([x.value for x in e])
            lo, hi = np.array([x.low for x in e]), np.array([x.high for x in e])
            ok = np.isfinite(v)
            err = np.nan_to_num(np.stack([v - lo, hi - v]), nan=0.0)[:, ok]
            ax.errorbar(v[ok], y[ok] + dy, xerr=err, fmt=marker, ms=4, capsize=2, color=f"C{k}", label=stat.upper())
        ax.axvline(SUCCESS_MIN, color="gray", ls=":", lw=1)
        ax.set(title=f"{group} robots", xlabel="final success", xlim=(-0.02, 1.02))
        ax.grid(alpha=0.3, axis="x")
    axes[0][0].set_yticks(y, [f"{n} ({study.sums[n].n})" for n in names], fontsize=8)
    axes[0][0].legend(loc="lower left", fontsize=8)
    fig.suptitle("Final success over seeds (seeds in brackets): mean and IQM, 95 % expanded bootstrap intervals")
    fig.subplots_adjust(left=0.12, right=0.98, bottom=0.7 / height, top=1 - 0.75 / height, wspace=0.08)
    replace_atomic(out, lambda tmp: fig.savefig(tmp, dpi=100))  # never a 0-byte figure on a full disk
    plt.close(fig)
    return out


PROFILE_PANELS = (
    ("IF", ("base", "IF5", "IF15", "IF25")),
    ("IV", ("base", "IV5", "IV15", "IV25")),
    ("OF", ("base", "OF5", "OF15", "OF25")),
    ("OV", ("base", "OV5", "OV15", "OV25")),
    ("Fig. 3", ("base",) + FIG3),
)


def plot_profiles(study: Study, out: Path) -> Path:
    """rliable performance profiles of final success: clean (top) and perturbed (bottom) robots."""
    plt = _pyplot()
    from rliable import plot_utils

    taus = np.linspace(0.0, 1.0, 101)
    others = [s for s in study.sums if s not in FIG2 + FIG3]
    panels = list(PROFILE_PANELS) + ([("other", ("base", *others))] if others else [])
    fig, axes = plt.subplots(2, len(panels), figsize=(3.6 * len(panels), 6.4), squeeze=False, sharey=True)
    for row, group in enumerate(("clean", "perturbed")):
        samples = {n: study.sums[n].success(group) for n in study.sums}
        # base has no perturbed robots: its clean group is the reference in both rows
        if "base" in study.sums:
            samples["base"] = study.sums["base"].success("clean")
        prof = stats.profiles(samples, taus, reps=study.reps)
        for col, (title, names) in enumerate(panels):
            ax = axes[row][col]
            shown = [n for n in names if n in prof]
            if shown:
                colors = {n: f"C{i}" for i, n in enumerate(shown)}
                plot_utils.plot_performance_profiles(
                    {n: prof[n][0] for n in shown}, taus, {n: prof[n][1] for n in shown}, ax=ax, colors=colors,
                    xlabel="final success (tau)" if row else "", ylabel="", labelsize="small", ticklabelsize="small",
                )  # fmt: skip
                ax.legend(fontsize=7, loc="lower left")
            ax.set_title(f"{title}: {group}", fontsize=9)
    for row, group in enumerate(("clean", "perturbed")):
        axes[row][0].set_ylabel(f"fraction of seeds, {group} robots,\nwith final success > tau", fontsize=8)
    fig.suptitle("Performance profiles (rliable) of final success, 95 % bands; base's clean robots in both rows")
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.09, top=0.9, wspace=0.08, hspace=0.3)
    replace_atomic(out, lambda tmp: fig.savefig(tmp, dpi=100))  # never a 0-byte figure on a full disk
    plt.close(fig)
    return out


def write_figures(study: Study, results: Path) -> list[Path]:
    paths = []
    if any(s.has_curves for s in study.sums.values()):
        bands = _curve_bands(study)
        fig2 = [["base", None, None]] + [[f"{k}{n}" for n in FIG2_COUNTS] for k in FIG2_ROWS]
        fig3 = [list(FIG3[:2]), list(FIG3[2:])]
        others = [s for s in study.sums if s not in FIG2 + FIG3]
        layouts = [("fig2", fig2, "Fig. 2 layout: base and 12 scenarios")]
        layouts.append(("fig3", fig3, "Fig. 3 layout: large and per-robot (multi) perturbations"))
        if others:
            layouts.append(("other", [others[i : i + 3] for i in range(0, len(others), 3)], "Other scenarios"))
        for stem, layout, title in layouts:
            for metric in ("score", "success"):
                out = results / f"{stem}_{metric}.png"
                paths.append(plot_grid(study, layout, metric, f"{title}: {metric}", out, bands))
    paths.append(plot_final(study, results / "final_success.png"))
    paths.append(plot_profiles(study, results / "profiles.png"))
    return paths
