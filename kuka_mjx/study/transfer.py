"""The transfer matrix: policies trained under one scenario, deployed under other errors.

    python -m sweeps.transfer RESULTS/ --out DIR [--kinds IF,IV,OF,OV] [--magnitudes 0.005,0.015]
    python -m sweeps.transfer RESULTS/ --out DIR --columns EF:0.02,GW:0.5,DI:16   # any kinds, own units
    python -m sweeps.transfer --out DIR     # TRANSFER.md and transfer.png again, from DIR/transfer.json

Rows are the training scenarios of the complete runs in RESULTS (a sweep's directory; the
seeds of one scenario are pooled). Columns are `clean` (no robot perturbed) and each kind at
each magnitude with EVERY robot under it, so a cell says how a team of new robots with that
error fares under the trained policy. A cell is the success over the seeds: the mean, with the
study's interval for a mean over seeds (stats.MEAN) from 3 seeds on, and the Wilson interval
(stats.RATE) over the pooled episodes below that; the table's caption names both. Below it,
every other row minus `base`'s (REFERENCE) in each error column, over seeds (stats.DIFF, from 3
seeds each), with p against 0 and the Benjamini-Hochberg and Holm adjusted p over those cells.

DIR/transfer.json holds every (run, column) evaluation; rerunning the same command resumes
from it (only missing runs are evaluated). DIR/TRANSFER.md is the table, DIR/transfer.png
the heat map. DIR must be new or hold only these files.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from kuka_mjx import cli, stop, validate
from kuka_mjx import perturbations as pert
from kuka_mjx import runs as run_io
from kuka_mjx.runs import RunError
from kuka_mjx.runs.evaluate import evaluate_matrix
from kuka_mjx.runs.rundir import check_writable_dir, replace_atomic, write_atomic
from kuka_mjx.study import seeds
from kuka_mjx.study import stats as study_stats

OUTPUTS = frozenset({"transfer.json", "TRANSFER.md", "transfer.png"})
REFERENCE = "base"  # the row every other is compared with: the policy trained without errors
Column = tuple[str, float | None]  # (kind or "clean", magnitude)


def columns(kinds: list[str], magnitudes: list[float]) -> list[Column]:
    """`clean`, then each kind at each magnitude."""
    return [("clean", None)] + [(k, m) for k in kinds for m in magnitudes]


# How a column's magnitude reads, by its kind's unit (perturbations.Kind.unit).
_UNIT_LABELS = {"m": (1000, " mm"), "rad": (1000, " mrad"), "": (1, ""), "steps": (1, " steps")}


def label(column: Column) -> str:
    kind, magnitude = column
    if kind == "clean":
        return "clean"
    scale, unit = _UNIT_LABELS[pert.KIND_TABLE[pert.KINDS.index(kind)].unit]
    return f"{kind} {magnitude * scale:g}{unit}"


def parse_columns(text: str) -> list[Column]:
    """`EF:0.02,DI:16` -> `clean` then each KIND:MAGNITUDE (in the kind's unit); ValueError names
    the first bad entry (an unknown kind, a magnitude the kind does not take)."""
    cols: list[Column] = [("clean", None)]
    for entry in text.split(","):
        kind, sep, value = entry.partition(":")
        if not sep or kind not in pert.KINDS:
            raise ValueError(f"{entry!r} is not KIND:MAGNITUDE with KIND one of {', '.join(pert.KINDS)}")
        try:
            magnitude = float(value)
            pert.scenario(f"{kind}1", 1, magnitude)  # the kind's own bounds (and whole steps for a delay)
        except ValueError as e:
            raise ValueError(f"{entry!r}: {e}") from None
        cols.append((kind, magnitude))
    return cols


def scenario_of(column: Column, robots: int) -> tuple[str, float | None]:
    """The column as a scenario for `robots` robots: every robot under the kind."""
    kind, magnitude = column
    return ("base", None) if kind == "clean" else (f"{kind}{robots}", magnitude)


def training_name(config: Any) -> str:
    """The row a run belongs to: its scenario (and magnitude), then each robust method it trained
    with, so that a plain and a history-observation OF5 are two rows, not one pooled row."""
    name = config.scenario if config.magnitude is None else f"{config.scenario}@{config.magnitude:g}"
    if config.magnitudes != pert.DEFAULT_MAGNITUDES and pert.differs_between_sets(
        config.scenario, config.robots, config.magnitude
    ):  # a base or IV run is the same run whichever set it names: one row
        name += f" ({config.magnitudes} magnitudes)"
    if config.env.observation != "paper":
        name += f", {config.env.observation} observation"
    if config.ppo.advantage_normalization != "batch":
        name += f", {config.ppo.advantage_normalization} advantages"
    if config.ppo.group_weighting != "none":
        name += f", {config.ppo.group_weighting} groups"
    return name


def run_transfer(
    results: Path, out: Path, cols: list[Column], episodes: int, seed: int, log: Any = print
) -> dict[str, Any]:
    """Evaluate every complete run in `results` under every column; resumable through transfer.json."""
    runs = sorted(d for d in results.iterdir() if d.is_dir() and run_io.is_complete(d))
    if not runs:
        raise RunError(f"{results} holds no complete run (a directory with config.json and final.json)")
    settings = {"episodes": episodes, "seed": seed, "columns": [list(c) for c in cols]}
    path = out / "transfer.json"
    state: dict[str, Any] = {**settings, "runs": {}}
    if path.exists():
        try:
            state = json.loads(path.read_text())
            if not isinstance(state, dict) or not isinstance(state.get("runs"), dict):
                raise ValueError("not a transfer matrix")
            for entry in state["runs"].values():  # what `cells` reads of each evaluated run
                if not isinstance(entry["training"], str) or len(entry["rows"]) != len(state.get("columns") or ()):
                    raise ValueError("an evaluated run without its training scenario or a row per column")
                _ = [(float(r["all"]["success"]), int(r["all"]["episodes"])) for r in entry["rows"]]
        except (ValueError, TypeError, KeyError) as e:  # bad JSON and bad UTF-8 included
            raise RunError(f"{path} is corrupt ({e}); remove it to start the matrix again") from e
        if {k: state.get(k) for k in settings} != settings:
            raise RunError(f"{path} was written with other --episodes/--seed/columns; choose another --out")
    configs = {d: run_io.load_resumable(d) for d in runs}
    todo: dict[Any, list[Path]] = collections.defaultdict(list)
    for d in runs:
        if str(d) not in state["runs"]:
            todo[configs[d].static_key()].append(d)

    def save(run_dir: Path, rows: list[dict[str, Any]]) -> None:
        state["runs"][str(run_dir)] = {"training": training_name(configs[run_dir]), "rows": rows}
        write_atomic(path, json.dumps(state, indent=1) + "\n")
        log(f"transfer: {run_dir.name} evaluated under {len(rows)} columns")

    for key, dirs in todo.items():
        evaluate_matrix(dirs, episodes, seed, [scenario_of(c, key.robots) for c in cols], done=save)
    return state


def _by_row(state: dict[str, Any]) -> dict[str, list[list[dict[str, Any]]]]:
    """Each training row's evaluated runs (seeds), each a list of its per-column rows."""
    by_row: dict[str, list[list[dict[str, Any]]]] = collections.defaultdict(list)
    for entry in state["runs"].values():
        by_row[entry["training"]].append(entry["rows"])
    return by_row


def cells(state: dict[str, Any]) -> tuple[list[str], list[Column], dict[tuple[str, int], dict[str, float]]]:
    """(training rows, columns, {(row, column index): mean, low, high, seeds}) of the `all` group."""
    cols = [tuple(c) for c in state["columns"]]
    by_row = _by_row(state)
    order = sorted(by_row, key=lambda n: (n != "base", n))
    table = {}
    samples = {(name, j): [r[j]["all"] for r in by_row[name]] for name in order for j in range(len(cols))}
    successes = {k: np.array([r["success"] for r in v]) for k, v in samples.items() if len(v) >= 3}
    bootstrapped = seeds.summaries(successes, apart=True)  # a cell reads the same whatever sits beside it
    for key, rows in samples.items():
        s = np.array([r["success"] for r in rows])
        if key in bootstrapped:
            low, high = bootstrapped[key]["ci_low"], bootstrapped[key]["ci_high"]
        else:  # too few seeds for a bootstrap: the pooled episodes' binomial interval
            n = sum(r["episodes"] for r in rows)
            low, high = study_stats.wilson(float(np.mean(s)), n)
        table[key] = {"mean": float(s.mean()), "low": low, "high": high, "seeds": len(s)}
    return order, cols, table


def differences(state: dict[str, Any]) -> list[tuple[str, Column, study_stats.Difference]]:
    """(row, column, row - REFERENCE) for every other row with 3 seeds and every error column.

    Unpaired (stats.DIFF): transfer.json does not say which rows' networks start alike (a history
    or oracle policy's input differs from base's), so no seed is paired with another."""
    cols = [tuple(c) for c in state["columns"]]
    by_row = {
        name: np.array([[r["all"]["success"] for r in rows] for rows in runs]) for name, runs in _by_row(state).items()
    }
    if len(by_row.get(REFERENCE, ())) < 3:
        return []
    ref = by_row[REFERENCE]
    return [
        (name, col, study_stats.compare([by_row[name][:, j]], [ref[:, j]]))
        for name in sorted(n for n in by_row if n != REFERENCE and len(by_row[n]) >= 3)
        for j, col in enumerate(cols)
        if col[0] != "clean"
    ]


def _differences_markdown(state: dict[str, Any]) -> list[str]:
    found = differences(state)
    if not found:
        return []
    bh, holm = study_stats.bh([d.p for *_, d in found]), study_stats.holm([d.p for *_, d in found])
    return [
        "",
        f"## Each row minus {REFERENCE}'s policy",
        "",
        f"Success under each error column, the row's seeds minus {REFERENCE}'s [{study_stats.DIFF.caption()}; "
        "unpaired: a row's networks may differ from base's in input size]; p against 0, and the "
        f"Benjamini-Hochberg (BH) and Holm adjusted p over the {len(found)} cells of this table.",
        "",
        "| trained under | deployed under | difference (seeds) | p | BH p | Holm p |",
        "|---|---|---|---|---|---|",
        *(
            f"| {name} | {label(col)} | {d.text('+.2f')} ({d.n}) | "
            + " | ".join(study_stats.p_text(p) for p in (d.p, b, h))
            + " |"
            for (name, col, d), b, h in zip(found, bh, holm)
        ),
    ]


def to_markdown(state: dict[str, Any]) -> str:
    rows, cols, table = cells(state)
    lines = [
        "# Transfer matrix: success of policies trained under a scenario (rows), deployed with every",
        "robot under an error (columns)",
        "",
        f"{state['episodes']} episodes per robot and column, evaluation seed {state['seed']}. Cell: mean "
        f"success over seeds [interval: from 3 seeds, {study_stats.MEAN.caption()}, each cell bootstrapped on its "
        f"own; below that, {study_stats.RATE.caption()} over the pooled episodes] (seeds).",
        "",
        "| trained under | " + " | ".join(label(c) for c in cols) + " |",
        "|---" * (len(cols) + 1) + "|",
    ]
    for name in rows:
        cells_text = []
        for j in range(len(cols)):
            c = table[(name, j)]
            cells_text.append(f"{c['mean']:.2f} [{c['low']:.2f}, {c['high']:.2f}] ({c['seeds']})")
        lines.append(f"| {name} | " + " | ".join(cells_text) + " |")
    return "\n".join(lines + _differences_markdown(state)) + "\n"


def plot(state: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, cols, table = cells(state)
    grid = np.array([[table[(r, j)]["mean"] for j in range(len(cols))] for r in rows])
    fig, ax = plt.subplots(figsize=(1.0 + 0.9 * len(cols), 1.2 + 0.45 * len(rows)))
    image = ax.imshow(grid, vmin=0, vmax=1, cmap="viridis", aspect="auto")
    for i in range(len(rows)):
        for j in range(len(cols)):
            ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=7,
                    color="white" if grid[i, j] < 0.6 else "black")  # fmt: skip
    ax.set_xticks(range(len(cols)), [label(c) for c in cols], rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(rows)), rows, fontsize=8)
    ax.set(xlabel="deployed with every robot under", ylabel="trained under")
    fig.colorbar(image, ax=ax, label="success (mean over seeds)")
    fig.tight_layout()
    replace_atomic(
        out, lambda tmp: fig.savefig(tmp, dpi=110, bbox_inches="tight")
    )  # the colour bar's label stays inside
    plt.close(fig)


def _check_out(out: Path) -> None:
    check_writable_dir(out, "--out")
    if out.is_dir():
        foreign = sorted(p.name for p in out.iterdir() if p.name not in OUTPUTS and not p.name.endswith(".tmp"))
        if foreign:
            raise RunError(
                f"--out {out} holds files this tool did not write ({', '.join(foreign[:3])}); choose another"
            )


def main(argv: list[str] | None = None) -> int:
    """sweeps.transfer; Ctrl-C or SIGTERM: exit 130 and one line on stderr (kuka_mjx.stop)."""
    return stop.command("sweeps.transfer", lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    p = cli.Parser(prog="sweeps.transfer", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "results",
        type=Path,
        nargs="?",
        help="a sweep's results directory (sweeps.run --out); without it, --out's transfer.json is rendered again",
    )
    p.add_argument("--out", type=Path, required=True, help="where transfer.json, TRANSFER.md, transfer.png go")
    p.add_argument("--kinds", default="IF,IV,OF,OV", help="comma list of perturbation kinds (default IF,IV,OF,OV)")
    p.add_argument("--magnitudes", default="0.005,0.015", help="comma list in metres (default 0.005,0.015)")
    p.add_argument(
        "--columns",
        help="instead of --kinds x --magnitudes: a comma list of KIND:MAGNITUDE, each in its kind's unit "
        "(m, rad, a fraction, control steps), e.g. EF:0.02,GW:0.5,DI:16",
    )
    p.add_argument(
        "--episodes", type=cli.bounded(1, validate.MAX_EPISODES), default=20, help="episodes per robot (default 20)"
    )
    p.add_argument(
        "--seed", type=cli.bounded(0, validate.MAX_SEED), default=1000, help="evaluation seed (default 1000)"
    )
    args = p.parse_args(argv)
    kinds = args.kinds.split(",")
    for k in kinds:
        if k not in pert.KINDS:
            p.error(f"--kinds: unknown kind {k!r}; expected some of {', '.join(pert.KINDS)}")
    try:
        magnitudes = [cli.magnitude(m) for m in args.magnitudes.split(",")]
    except (ValueError, argparse.ArgumentTypeError):
        p.error(f"--magnitudes: expected a comma list of magnitudes in metres, got {args.magnitudes!r}")
    cols = columns(kinds, magnitudes)
    if args.columns is not None:
        try:
            cols = parse_columns(args.columns)
        except ValueError as e:
            p.error(f"--columns: {e}")
    if args.results is None:
        return _render(p, args.out)
    if not args.results.is_dir():
        p.error(f"{args.results} is not a directory")
    try:
        _check_out(args.out)
        created = not args.out.exists()
        args.out.mkdir(parents=True, exist_ok=True)
        try:
            state = run_transfer(args.results, args.out, cols, args.episodes, args.seed)
        except KeyboardInterrupt:  # interrupted before its first row: leave no empty --out behind
            if created and not any(args.out.iterdir()):
                args.out.rmdir()
            raise
        write_atomic(args.out / "TRANSFER.md", to_markdown(state))
        plot(state, args.out / "transfer.png")
    except RunError as e:
        p.error(str(e))
    except OSError as e:  # /proc/x passes the writability check; a full disk; transfer.json keeps what was done
        p.error(f"cannot write --out {args.out} ({e.strerror or e}{': ' + str(e.filename) if e.filename else ''})")
    print(f"wrote {args.out / 'TRANSFER.md'} and {args.out / 'transfer.png'}")
    return 0


def _render(p: cli.Parser, out: Path) -> int:
    """TRANSFER.md and transfer.png again from OUT/transfer.json, nothing evaluated."""
    path = out / "transfer.json"
    try:
        state = json.loads(path.read_text())
        rows = _by_row(state)  # to_markdown bootstraps every cell: once, and only for a matrix with runs
        text = to_markdown(state) if rows else ""
    except FileNotFoundError:
        p.error(f"{path} does not exist: give RESULTS to evaluate a matrix first")
    except (OSError, ValueError, TypeError, KeyError, IndexError) as e:  # bad JSON and bad UTF-8 included
        p.error(f"{path} is not a transfer matrix ({e})")
    if not rows:
        p.error(f"{path} holds no evaluated run")
    try:
        write_atomic(out / "TRANSFER.md", text)
        plot(state, out / "transfer.png")
    except OSError as e:
        p.error(f"cannot write --out {out} ({e.strerror or e})")
    print(f"wrote {out / 'TRANSFER.md'} and {out / 'transfer.png'} from {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
