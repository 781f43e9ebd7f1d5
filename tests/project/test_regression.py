"""Behaviour guard: the tiny default-configuration run must reproduce a stored copy of its metrics.csv.

Counts and step numbers must match exactly; every other number within `RTOL` of the stored one
(`ATOL` near zero). One machine and XLA build gives the same file byte for byte
(test_the_same_run_twice_is_byte_identical); another CPU does not: float32 rounding moves with
the instruction set (FMA or not) and the core count (XLA splits its loops by thread), and three
PPO updates carry it forward. Measured with `--measure` (a fresh process and compile per
variant, on a 2-core AMD EPYC; the stored file is that machine's), the largest relative
differences were: 1 core 4e-5, AVX without FMA 8e-4 and SSE4.2 9e-4 of a score's std (1e-6 of
the score it is the spread of, the scale `scale` compares it on), and an Intel-written file
checked on this AMD CPU 2e-5 (the legacy run below). Changes of behaviour measured the same way
move far more: the reward's distance weight 10 -> 10.1 moves 22 cells (up to 1.8e-2), the
sign of the observation offset 27 (up to 1.1e-1), PPO's clipping epsilon 0.2 -> 0.19 12 (up
to 5.2e-2).

From the checkout's root (a module of the tests package, so that it imports tests.helpers):

    MUJOCO_GL=osmesa .venv/bin/python -m tests.project.test_regression            # rewrite the stored copy
    MUJOCO_GL=osmesa .venv/bin/python -m tests.project.test_regression --measure  # spread across ISAs / cores
    MUJOCO_GL=osmesa .venv/bin/python -m tests.project.test_regression --measure "AVX (no FMA)"  # one of them
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest

from tests.helpers import DATA, ROOT, metric_differences, read_csv

FIXTURE = DATA / "tiny_metrics.csv"
# Round one's configuration (the MuJoCo-servo arm at the iiwa's rated joint speeds, Brax's loss
# with GAE(0.95) recomputed in every minibatch of 20-step unrolls), the only run of that arm and
# loss in the suite. Written on an Intel CPU at b83f426 and checked here on any other: the
# cross-CPU case itself. (Its `--preset legacy` is retired; these fields are what it set.)
LEGACY_FIXTURE = DATA / "tiny_metrics_legacy.csv"
LEGACY_TINY = {
    "scenario": "IF2", "robots": 4, "total_steps": 3200, "eval_every": 1280, "eval_episodes": 1,
    "max_episode_steps": 150,
    "arm": "dynamic", "gae_lambda": 0.95, "recompute_advantages": True,
    "unroll_length": 20, "unrolls_per_update": 8, "update_epochs": 4, "max_learning_rate": 1e-2,
    "anneal_learning_rate": False,
}  # fmt: skip
# Integers and episode counts: a float reordering cannot change them without a behaviour change
# big enough to flip an episode's outcome, which is what this guard is for.
EXACT = (
    {"env_steps", "updates", "nonfinite_resets"}
    | {f"{group}_{field}" for group in ("all", "clean", "perturbed") for field in ("success", "length")}
    | {"train_success"}
)
# Measured (module docstring): every variant's every cell within 1e-3 of its own value, the
# largest 9e-4 for a score's std under SSE4.2, which `scale` compares on its score instead; each
# behaviour change tried moved 12-27 cells beyond 1e-3, its largest by 1.8e-2 to 1.1e-1.
RTOL = 1e-3
# Values that are differences of nearly equal numbers (a clipped surrogate near 0, a KL of 1e-2)
# carry the absolute rounding error of their terms, not a relative one.
ATOL = 1e-5


def scale(field: str, row: dict[str, str]) -> float:
    """The size a field's rounding error is relative to: its own value, but for a score's std
    over robots the score itself (a std of two robots' -700s is |a - b| / 2 and carries their
    absolute rounding error, 8e-4 of a 0.8 std under another ISA)."""
    if field.endswith("_score_std"):
        return max(abs(float(row[field])), abs(float(row[field.removesuffix("_std")])))
    return abs(float(row[field]))


def differences(got: str, want: str) -> list[str]:
    """Every cell of `got` that differs from `want` beyond the tolerance, as readable lines."""
    return metric_differences(got, want, _tolerance)


def _tolerance(field: str, want: dict[str, str], _: int) -> tuple[float, float] | None:
    return None if field in EXACT else (0.0, ATOL + RTOL * scale(field, want))


def relative_spread(got: str, want: str) -> dict[str, float]:
    """Per field, the largest |got - want| / max(scale, ATOL / RTOL) over the rows."""
    header, want_rows = read_csv(want)
    _, got_rows = read_csv(got)
    return {
        field: max(
            abs(float(g[field]) - float(w[field])) / max(scale(field, w), ATOL / RTOL)
            for g, w in zip(got_rows, want_rows)
        )
        for field in header
    }


def test_tiny_run_matches_the_stored_run_within_tolerance(tiny_run):
    out, _ = tiny_run
    assert differences((out / "metrics.csv").read_text(), FIXTURE.read_text()) == []


@pytest.mark.slow  # its own program (the legacy loss and arm) in a fresh process: ~35 s warm, ~130 s cold
def test_legacy_tiny_run_matches_the_run_stored_on_another_cpu(tmp_path):
    from kuka_mjx import runs as run_io
    from kuka_mjx.envs.reach import JOINT_SPEEDS
    from kuka_mjx.runs.config import TrainConfig

    config = TrainConfig.of(**LEGACY_TINY, max_joint_speed=JOINT_SPEEDS["rated"])
    run_io.train_runs([config], [tmp_path / "legacy"], log=lambda _: None)
    assert differences((tmp_path / "legacy" / "metrics.csv").read_text(), LEGACY_FIXTURE.read_text()) == []


def test_the_same_run_twice_is_byte_identical(tiny_run, tiny_config, tmp_path):
    from kuka_mjx import runs as run_io

    out, _ = tiny_run
    run_io.train_runs([tiny_config], [tmp_path / "again"], log=lambda _: None)  # the compiled program is reused
    assert (tmp_path / "again" / "metrics.csv").read_bytes() == (out / "metrics.csv").read_bytes()


def test_the_guard_fails_on_a_small_change_of_behaviour():
    """A 1 % change of one score, or one more success, is caught; rounding in the 6th digit is not."""
    text = FIXTURE.read_text()
    header, rows = read_csv(text)

    def written(rows: list[dict[str, str]]) -> str:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, header, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        return buf.getvalue()

    rounded = [dict(r, all_score=f"{float(r['all_score']) * (1 + 3e-6):g}") for r in rows]
    assert differences(written(rounded), text) == []
    changed = [dict(r, all_score=str(float(r["all_score"]) * 1.01)) for r in rows]
    assert len(differences(written(changed), text)) == len(rows)
    one_more = [dict(rows[0], clean_success=str(float(rows[0]["clean_success"]) + 0.5)), *rows[1:]]
    assert differences(written(one_more), text) == [f"row 0 clean_success: {one_more[0]['clean_success']} != "
                                                    f"stored {rows[0]['clean_success']}"]  # fmt: skip


def _tiny_metrics() -> str:
    import tempfile

    from kuka_mjx import runs
    from kuka_mjx.runs.config import TrainConfig
    from tests.conftest import TINY

    with tempfile.TemporaryDirectory() as tmp:
        runs.train_runs([TrainConfig.of(**TINY)], [Path(tmp) / "tiny"], log=lambda _: None)
        return (Path(tmp) / "tiny" / "metrics.csv").read_text()


def _measure(only: list[str]) -> None:
    """The tiny run under other instruction sets and core counts, each in a fresh process with a
    fresh compile, against the stored copy: the spread the tolerance must cover."""
    import os
    import subprocess
    import sys
    import tempfile

    variants = {
        "this machine": ({}, []),
        "1 core": ({}, ["taskset", "-c", "0"]),
        "AVX2 (no AVX-512)": ({"XLA_FLAGS": "--xla_cpu_max_isa=AVX2"}, []),
        "AVX (no FMA)": ({"XLA_FLAGS": "--xla_cpu_max_isa=AVX"}, []),
        "SSE4.2": ({"XLA_FLAGS": "--xla_cpu_max_isa=SSE4_2"}, []),
    }
    want = FIXTURE.read_text()
    for name, (env, prefix) in variants.items():
        if only and name not in only:
            continue
        cmd = [*prefix, sys.executable, "-m", __spec__.name, "--print"]
        with tempfile.TemporaryDirectory() as cache:  # the cache key ignores the core count
            env = {**os.environ, **env, "KUKA_MJX_CACHE": cache}
            got = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, check=True).stdout
        spread = relative_spread(got, want)
        top = ", ".join(f"{f} {spread[f]:.1e}" for f in sorted(spread, key=spread.get, reverse=True)[:4])
        print(f"{name:18s} {len(differences(got, want))} cells beyond tolerance; largest relative: {top}", flush=True)


if __name__ == "__main__":
    import sys

    if "--measure" in sys.argv:  # optionally followed by variant names
        _measure(sys.argv[sys.argv.index("--measure") + 1 :])
    elif "--print" in sys.argv:
        print(_tiny_metrics(), end="")
    else:
        FIXTURE.write_text(_tiny_metrics())
        print(f"wrote {FIXTURE}")
