"""sweeps/: a tiny batched sweep equals the same runs one by one; resume; bad input; its report; Ray.

The report's statistics and claims on synthetic runs: tests/study/test_report_stats.py.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from kuka_mjx import runs as run_io
from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.runs.metrics import LOSS_FIELDS
from kuka_mjx.study import report, results, sweep
from kuka_mjx.study import sweep as sweep_cli
from tests.conftest import TINY, TINY_STEPS
from tests.helpers import ROOT, metric_differences, tensorboard_scalars

TINY_SWEEP_ARGS = [
    "--robots", str(TINY["robots"]), "--steps", str(TINY["total_steps"]), "--eval-every", str(TINY["eval_every"]),
    "--eval-episodes", str(TINY["eval_episodes"]), "--max-episode-steps", str(TINY["max_episode_steps"]),
]  # fmt: skip
SCENARIOS, SEEDS = ("base", "OF2"), (0, 1)
SWEEP = ["--scenarios", ",".join(SCENARIOS), "--seeds", ",".join(map(str, SEEDS)), *TINY_SWEEP_ARGS]
NAMES = [f"{s}-s{k}" for s in SCENARIOS for k in SEEDS]
# XLA reorders float ops between batch sizes (a vmapped matmul is not a plain one), and RL
# amplifies it: a robot's episode can end one step apart a few updates later. So the first
# evaluation must agree to rel 1e-4 in every field; later ones to rel 1e-3 in the means, to
# 2e-3 of the score's scale in score stds (of 2 robots: |a - b| / 2) and to 5 % in KL / lr.
TRAINING_STATS = {"kl_mean", "learning_rate", "nonfinite_resets"}


def tiny(scenario: str, seed: int) -> TrainConfig:
    return TrainConfig.of(**{**TINY, "scenario": scenario, "seed": seed})


def cli(argv: list[str]) -> tuple[int, str, str]:
    """sweeps.run's main in-process (compiled programs are shared): (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = sweep_cli.main(argv)
        except SystemExit as e:  # argparse errors
            code = int(e.code or 0)
    return code, out.getvalue(), err.getvalue()


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def _tolerance(field: str, row: dict[str, str], i: int) -> tuple[float, float] | None:
    if field in ("env_steps", "updates"):
        return None
    # A score's std is a difference of large sums, so float rounding (batched vs one-by-one
    # reduction order) shows in it first: 1.6e-4 relative after two updates of (64, 64) nets.
    if field.endswith("_score_std"):
        return 1e-3, 2e-3 * max(abs(float(row[field.removesuffix("_std")])), 1.0)
    # The losses (added with issue 15) are minibatch means of small differences (the clipped
    # surrogate sits near 0), so reduction order moves them first: 3e-4 relative at the first
    # evaluation. Compared like the KL, with an absolute floor of 0.25 % of a typical total loss.
    if field in LOSS_FIELDS:
        return 5e-2, 1e-4
    if i == 0:
        return 1e-4, 1e-6
    return 5e-2 if field in TRAINING_STATS else 1e-3, 1e-6


def assert_same_metrics(a: Path, b: Path) -> None:
    assert len(read_rows(a)) > 0
    fields = ["env_steps", "updates", *run_io.METRIC_FIELDS]
    text_a, text_b = ((p / "metrics.csv").read_text() for p in (a, b))
    assert metric_differences(text_a, text_b, _tolerance, fields) == [], a.name


def mtimes(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory) -> tuple[Path, str]:
    """The tiny sweep through the CLI, one run per group (`--batch 1`): train.py's program, which
    the session's tiny run compiles too, so the sweep's mechanics cost no compile of their own."""
    run_io.enable_compilation_cache()
    out = tmp_path_factory.mktemp("sweep") / "results"
    code, stdout, stderr = cli([*SWEEP, "--batch", "1", "--out", str(out)])
    assert code == 0, stderr
    return out, stdout


@pytest.fixture(scope="module")
def batched_sweep(tmp_path_factory) -> tuple[Path, str]:
    """The same sweep batched: 2 scenarios x 2 seeds in one program (a program of its own: slow)."""
    run_io.enable_compilation_cache()
    out = tmp_path_factory.mktemp("batched") / "results"
    code, stdout, stderr = cli([*SWEEP, "--out", str(out)])
    assert code == 0, stderr
    return out, stdout


@pytest.fixture(scope="module")
def one_by_one(tmp_path_factory) -> Path:
    """The same runs, each trained alone (a batch of one: train.py's program)."""
    root = tmp_path_factory.mktemp("one_by_one")
    for s in SCENARIOS:
        for k in SEEDS:
            run_io.train_runs([tiny(s, k)], [root / f"{s}-s{k}"], log=lambda _: None)
    return root


# -- the sweep ------------------------------------------------------------------------------


def test_cli_options_build_the_tiny_config():
    base = sweep.base_config(sweep.parse_args([*SWEEP, "--out", "x"]))
    assert dataclasses.replace(base, scenario="base", seed=1) == tiny("base", 1)


def test_sweep_writes_every_run_in_train_layout_with_progress(tiny_sweep):
    out, stdout = tiny_sweep
    assert sorted(p.name for p in out.iterdir()) == sorted(NAMES)
    for name in NAMES:
        run = out / name
        for f in ("config.json", "metrics.csv", "timing.csv", "curves.png", "final.json", "policy/policy.json"):
            assert (run / f).is_file(), f"{name}/{f}"
        s, k = name.rsplit("-s", 1)
        assert run_io.config_from_json(run) == tiny(s, int(k))
        assert [int(r["env_steps"]) for r in read_rows(run)] == TINY_STEPS
    assert "4 group(s) of <= 1 runs" in stdout  # --batch 1
    assert "[group 4/4] [OF2] steps 14,400/14,400" in stdout  # train_runs' own progress lines
    assert "runs done 4/4" in stdout and "env-steps/s" in stdout and "ETA" in stdout


def test_tensorboard_has_every_evaluation_and_no_empty_group(tiny_sweep):
    out, _ = tiny_sweep
    base, perturbed = (
        {tag: [v for _, v in points] for tag, points in tensorboard_scalars(out / name).items()}
        for name in ("base-s0", "OF2-s0")
    )
    assert not [t for t in base if t.startswith("perturbed_")]  # base has no perturbed robots: nan, left out
    assert set(base) == {t for t in perturbed if not t.startswith("perturbed_")}
    assert "perturbed_success" in perturbed and "clean_success" in base
    for tag, values in base.items():
        assert len(values) == 3 and all(math.isfinite(v) for v in values), tag
    rows = read_rows(out / "OF2-s0")
    assert perturbed["perturbed_success"] == pytest.approx([float(r["perturbed_success"]) for r in rows])


@pytest.mark.slow  # the 4-run program: ~2 min to compile cold
def test_batched_sweep_equals_runs_one_by_one(batched_sweep, one_by_one):
    out, stdout = batched_sweep
    assert "1 group(s) of <= 4 runs" in stdout  # one program for both scenarios and both seeds
    assert "[group 1/1] [4 runs] steps 14,400/14,400" in stdout
    assert sorted(p.name for p in out.iterdir()) == sorted(NAMES)
    for name in NAMES:
        assert_same_metrics(out / name, one_by_one / name)
    # the clean and perturbed groups really differ in what they saw: the runs are not copies
    assert read_rows(out / "OF2-s0") != read_rows(out / "base-s0")
    assert read_rows(out / "base-s0") != read_rows(out / "base-s1")


def test_rerun_skips_complete_runs(tiny_sweep):
    out, _ = tiny_sweep
    before = mtimes(out)
    code, stdout, _ = cli([*SWEEP, "--out", str(out)])
    assert code == 0
    assert "4 already complete (skipped), 0 to train" in stdout and "nothing to train" in stdout
    assert mtimes(out) == before


def interrupt(run: Path, keep_checkpoints: int) -> None:
    """Make a complete run look like one its sweep was killed in after its checkpoint at update
    `keep_checkpoints` (0: before its first checkpoint)."""
    for name in ("final.json", "curves.png"):
        (run / name).unlink()
    shutil.rmtree(run / "policy")
    for step in (d for d in (run / "checkpoints").iterdir() if int(d.name) > keep_checkpoints):
        shutil.rmtree(step)
        (run / "checkpoint_digests" / f"{step.name}.json").unlink()


def test_interrupted_run_continues_from_its_checkpoint(tiny_sweep, tmp_path):
    """A sweep killed mid-run (a session's end) used to clear the run and start it again."""
    src, _ = tiny_sweep
    out = tmp_path / "results"
    shutil.copytree(src, out)
    victim = out / "OF2-s1"
    interrupt(victim, keep_checkpoints=2)  # its metrics.csv has a row past the checkpoint: it is cut
    code, stdout, stderr = cli([*SWEEP, "--out", str(out)])
    assert code == 0, stderr
    assert "3 already complete (skipped), 1 to train" in stdout and "1 continue from their checkpoints" in stdout
    assert "resuming OF2-s1 from 9,600 env steps" in stdout and "clearing" not in stdout
    assert run_io.is_complete(victim) and (victim / "policy" / "policy.json").is_file()
    # the same program on the same machine: resuming is exact
    assert (victim / "metrics.csv").read_bytes() == (src / "OF2-s1" / "metrics.csv").read_bytes()


def test_only_a_run_that_can_continue_is_resumed(tiny_sweep, tmp_path):
    src, _ = tiny_sweep
    run = tmp_path / "OF2-s1"
    shutil.copytree(src / "OF2-s1", run)
    interrupt(run, keep_checkpoints=2)
    planned = sweep.Run(tiny("OF2", 1), run)
    assert sweep.resumable_updates(planned) == 2
    assert sweep.resumable_updates(sweep.Run(dataclasses.replace(planned.config, magnitude=0.02), run)) is None
    rows = (run / "metrics.csv").read_text().splitlines()
    (run / "metrics.csv").write_text("\n".join(rows[:1] + rows[2:]) + "\n")  # the row at 4,800 env steps lost
    assert sweep.resumable_updates(planned) is None
    shutil.rmtree(run / "checkpoints")
    assert sweep.resumable_updates(planned) is None
    assert sweep.resumable_updates(sweep.Run(planned.config, tmp_path / "missing")) is None
    groups = sweep.plan_groups([planned], batch=None, resume=True)
    assert [(len(g.runs), g.resume_updates) for g in groups] == [(1, None)]


def test_incomplete_run_is_cleared_and_restarted(tiny_sweep, tmp_path):
    src, _ = tiny_sweep
    out = tmp_path / "results"
    shutil.copytree(src, out)
    victim = out / "OF2-s1"
    interrupt(victim, keep_checkpoints=0)  # as if the sweep had been interrupted before its first checkpoint
    (victim / "metrics.csv.tmp").write_text("from the interrupted process")
    before = mtimes(out)
    code, stdout, stderr = cli([*SWEEP, "--out", str(out)])
    assert code == 0, stderr
    assert "3 already complete (skipped), 1 to train" in stdout
    assert "clearing incomplete run OF2-s1" in stdout
    assert not (victim / "metrics.csv.tmp").exists() and run_io.is_complete(victim)
    assert_same_metrics(victim, src / "OF2-s1")
    after = mtimes(out)
    for name in NAMES[:-1]:  # the complete runs were not touched
        assert {k: v for k, v in after.items() if k.startswith(name + "/")} == {
            k: v for k, v in before.items() if k.startswith(name + "/")
        }


def test_complete_run_with_another_config_is_an_error(tiny_sweep):
    out, _ = tiny_sweep
    before = mtimes(out)
    code, _, stderr = cli([*SWEEP, "--out", str(out), "--steps", "28800"])
    assert code == 2
    assert stderr.count("\n") == 1 and "total_steps 14400 (asked 28800)" in stderr
    assert mtimes(out) == before


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scenarios", "base,XY3"], "unknown scenario 'XY3'"),
        (["--scenarios", "IF5"], "perturbs 5 robots but only 4"),
        (["--seeds", "2-0"], "range 2-0 is empty"),
        (["--seeds", "a,b"], "bad --seeds"),
        (["--steps", "0"], "argument --steps: must be a whole number of steps in [1, 1e+11]"),
        (["--steps", "-5"], "argument --steps: must be a whole number of steps in [1, 1e+11]"),
        (["--steps", "inf"], "argument --steps: not a number: 'inf'"),
        (["--seeds", "18446744073709551616"], "bad --seeds"),
        (["--seeds", "0-4294967296"], "seeds must be <= 4294967295"),
        (["--seeds", "\u0665"], "bad --seeds"),
        (["--scenarios", "IF0"], "unknown scenario 'IF0'"),
        (["--scenarios", "base\n"], "is not a valid name"),
        (["--steps", "1.5"], "not a whole number"),
        (["--batch", "0"], "argument --batch: must be in [1,"),
        (["--address", "auto"], "--address needs --backend ray"),
        (["--workers", "2"], "--workers needs --backend processes"),
        (["--backend", "processes", "--workers", "0"], "--workers"),
        (["--backend", "dask"], "invalid choice"),
        (["--controls-only"], "--controls-only needs --controls"),
        (["--controls", "oversampled", "--controls-only"], "applies to none of the planned runs"),  # base: no minority
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, message, tmp_path):
    argv = ["--scenarios", "base", "--seeds", "0", *TINY_SWEEP_ARGS, "--out", str(tmp_path / "new"), *args]
    code, _, stderr = cli(argv)
    assert code == 2 and stderr.count("\n") == 1 and message in stderr, stderr
    assert not (tmp_path / "new").exists()


def test_out_dir_that_is_not_a_sweep_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    code, _, stderr = cli(["--scenarios", "base", "--seeds", "0", *TINY_SWEEP_ARGS, "--out", str(tmp_path)])
    assert code == 2 and "not a sweep directory" in stderr and "notes.txt" in stderr
    # a directory holding only run directories, a report and the re-evaluations it reads is a sweep directory
    (tmp_path / "notes.txt").unlink()
    (tmp_path / "base-s7").mkdir()
    (tmp_path / "REPORT.md").write_text("")
    (tmp_path / "evaluations.json").write_text("[]")  # README: evaluate --json DIR/evaluations.json, then resume
    (tmp_path / "borrowed.json").write_text("[]")  # sweeps.dose borrow: references to train beside
    sweep.check_out_dir(tmp_path)


def test_module_entry_point_exits_2():
    p = subprocess.run(
        [sys.executable, "-m", "sweeps.run", "--scenarios", "nope", "--out", "/nonexistent/x"],
        cwd=ROOT, capture_output=True, text=True,
    )  # fmt: skip
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "unknown scenario 'nope'" in p.stderr


def test_seed_and_scenario_specs():
    assert sweep.parse_seeds("0-2") == [0, 1, 2]
    assert sweep.parse_seeds("0,3,5") == [0, 3, 5]
    assert sweep.parse_seeds("0-2,1,7") == [0, 1, 2, 7]
    assert len(sweep.parse_scenarios("all", 30)) == 17
    assert sweep.parse_scenarios("base, OF15", 30) == ["base", "OF15"]
    runs = sweep.plan(tiny("base", 0), ["base", "OF2"], [0, 1, 2], Path("r"))
    assert [len(g) for g in sweep.make_groups(runs, 4)] == [4, 2]
    assert [len(g) for g in sweep.make_groups(runs, None)] == [6]


# -- the Ray backend ------------------------------------------------------------------------


@pytest.fixture
def local_ray():
    ray = pytest.importorskip("ray", reason="the Ray backend needs .[cluster]; .ci/run installs it and runs this test")
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:os.fork")  # Ray starts its processes by fork + exec
def test_ray_backend_gathers_results_into_the_sweep_dir(local_ray, one_by_one, tmp_path):
    out = tmp_path / "results"
    argv = ["--scenarios", "base", "--seeds", "0,1", *TINY_SWEEP_ARGS, "--out", str(out), "--batch", "1"]
    code, stdout, stderr = cli([*argv, "--backend", "ray"])
    assert code == 0, stderr
    assert "2 to train in 2 group(s)" in stdout and stdout.count("submitted as a Ray task") == 2
    assert "runs done 2/2" in stdout
    for name in ("base-s0", "base-s1"):  # trained in a Ray worker, in the same program as alone here
        assert run_io.is_complete(out / name) and (out / name / "policy" / "policy.json").is_file()
        assert (out / name / "metrics.csv").read_text() == (one_by_one / name / "metrics.csv").read_text()
    code, stdout, _ = cli([*argv, "--backend", "ray"])
    assert code == 0 and "nothing to train" in stdout


# -- the dose-response grid -----------------------------------------------------------------


def test_grid_spec_builds_geometric_magnitudes_for_each_count():
    grid = sweep.parse_grid("OF:0.00025..0.005x5; IF:0.001,0.01", [5, 15, 30], 30)
    of5 = [m for s, m in grid if s == "OF5"]
    assert of5 == [0.00025, 0.0005287, 0.001118, 0.002364, 0.005]  # x 2.115 each, 4 significant digits
    assert [s for s, _ in grid[:15:5]] == ["OF5", "OF15", "OF30"] and len(grid) == 3 * 5 + 3 * 2
    runs = sweep.plan(tiny("base", 0), grid[:1], [3], Path("out"))
    assert runs[0].name == "OF5-m0.00025-s3" and runs[0].config.magnitude == 0.00025
    assert sweep.RUN_DIR.match("OF5-m0.00025-s3")["magnitude"] == "0.00025"
    assert sweep.RUN_DIR.match("OF25-multi-s0")["scenario"] == "OF25-multi"


def _control_of(name: str) -> str | None:
    return sweep.RUN_DIR.match(name)["control"]


def test_controls_plan_their_own_runs_beside_the_shared_ones():
    """alone: the perturbed robots as a team, the same steps per robot (or in all, alone-total);
    independent: the same run with one policy per robot. Each under its own name, batched apart."""
    base = dataclasses.replace(tiny("base", 0), robots=30, total_steps=2_400_000, eval_every=480_000)
    runs = sweep.plan(base, ["base", ("OF5", 0.005), ("OF30", 0.005)], [0, 1], Path("o"),
                      sweep.parse_controls("alone,alone-total,independent"))  # fmt: skip
    by = {r.name: r.config for r in runs}
    alone, total, indep = by["OF5-m0.005-alone-s1"], by["OF5-m0.005-alone-total-s1"], by["OF5-m0.005-independent-s1"]
    assert (alone.robots, alone.total_steps, alone.eval_every) == (5, 400_000, 80_000)
    assert (total.robots, total.total_steps) == (5, 2_400_000)
    assert alone.make_scenario().group_sizes == {"all": 5, "clean": 0, "perturbed": 5}
    assert dataclasses.replace(indep, agent="ppo") == by["OF5-m0.005-s1"] and indep.agent == "independent"
    # alone has no meaning for base (no perturbed robot) nor OF30 (no clean one): not planned
    assert not any(n.startswith(("base-alone", "OF30-m0.005-alone")) for n in by)
    assert "base-independent-s0" in by and "OF30-m0.005-independent-s0" in by
    assert all(sweep.RUN_DIR.match(n) for n in by)
    assert len({r.config.static_key() for g in sweep.make_groups(runs, None) for r in g[:1]}) == len(
        sweep.make_groups(runs, None)
    )  # one static config per program
    with pytest.raises(sweep.SweepError, match="--controls"):
        sweep.parse_controls("alone,together")
    # --controls-only: the same control runs, none of the runs they control (their reference is elsewhere)
    only = sweep.plan(base, ["base", ("OF5", 0.005), ("OF30", 0.005)], [0, 1], Path("o"),
                      sweep.parse_controls("alone,alone-total,independent"), controls_only=True)  # fmt: skip
    assert [r.name for r in only] == [r.name for r in runs if _control_of(r.name)] and only
    assert all(r.config == by[r.name] for r in only)


def test_clean_alone_is_one_run_per_seed_and_count_whatever_the_kind_or_magnitude():
    """clean-alone: a run's clean robots as a clean team of their own at the same env steps per
    robot (so the same updates); every cell of a count shares it, so it is planned once per seed."""
    base = dataclasses.replace(tiny("base", 0), robots=30, total_steps=2_400_000, eval_every=480_000)
    grid = [("OF15", 0.005), ("OF15", 0.001), ("BF15", 0.1), ("OF5", 0.005), ("OF30", 0.005), "base"]
    runs = sweep.plan(base, grid, [0, 1], Path("o"), sweep.parse_controls("clean-alone"))
    by = {r.name: r.config for r in runs}
    planned = sorted(n for n in by if "clean-alone" in n)
    assert planned == [f"base{n}-clean-alone-s{k}" for n in (15, 25) for k in (0, 1)]
    team, shared = by["base15-clean-alone-s1"], by["BF15-m0.1-s1"]
    assert (team.scenario, team.magnitude, team.robots, team.seed) == ("base", None, 15, 1)
    assert team.make_scenario().group_sizes == {"all": 15, "clean": 15, "perturbed": 0}
    assert (team.total_steps, team.eval_every) == (1_200_000, 240_000)
    assert (team.num_updates, team.updates_per_eval) == (shared.num_updates, shared.updates_per_eval)
    assert dataclasses.replace(team, robots=30, total_steps=2_400_000, eval_every=480_000) == by["base-s1"]
    assert sweep.RUN_DIR.match("base15-clean-alone-s1")["control"] == "clean-alone"
    assert len(runs) == len(by)  # no run planned twice


def test_the_oversampled_method_carries_the_minoritys_error_on_a_fleet_beside_the_clean_robots():
    """OF5 of 30 -> 25 clean + 30 OF robots, the same env steps per robot (so the same updates and
    evaluations), the history observation; named after the run it mends; one-kind scenarios only."""
    base = dataclasses.replace(tiny("base", 0), robots=30, total_steps=2_400_000, eval_every=480_000)
    runs = sweep.plan(base, [("OF5", 0.005), "IF5+OF5"], [2], Path("o"), sweep.parse_controls("oversampled-history"))
    by = {r.name: r.config for r in runs}
    shared, method = by["OF5-m0.005-s2"], by["OF5-m0.005-oversampled-history-s2"]
    assert (method.scenario, method.robots, method.magnitude) == ("OF30", 55, 0.005)
    assert method.make_scenario().group_sizes == {"all": 55, "clean": 25, "perturbed": 30}
    assert method.make_scenario().terms[-1] == shared.make_scenario().terms[-1] == (("OF", 0.005),)
    assert method.get("observation") == "history" and shared.get("observation") == "paper"
    assert (method.num_updates, method.updates_per_eval) == (shared.num_updates, shared.updates_per_eval)
    assert method.total_steps == 4_400_000 and method.seed == 2
    assert not any("IF5+OF5" in n and "oversampled" in n for n in by)  # two kinds: nothing to replicate
    assert sweep.RUN_DIR.match("OF5-m0.005-oversampled-history-s2")["control"] == "oversampled-history"
    ablation = sweep.plan(base, [("OF5", 0.005)], [2], Path("o"), sweep.parse_controls("oversampled"))[-1]
    assert ablation.name == "OF5-m0.005-oversampled-s2"
    assert sweep.RUN_DIR.match(ablation.name)["control"] == "oversampled"
    assert ablation.config.get("observation") == "paper"
    assert ablation.config.with_fields(observation="history") == method
    told = sweep.plan(base, [("OF5", 0.005)], [2], Path("o"), sweep.parse_controls("oversampled-group"))[-1]
    assert told.name == "OF5-m0.005-oversampled-group-s2"
    assert sweep.RUN_DIR.match(told.name)["control"] == "oversampled-group"
    assert ablation.config.with_fields(observation="group") == told.config  # the flag is the one change
    checked = sweep.plan(base, [("OF5", 0.005)], [2], Path("o"), sweep.parse_controls("oversampled-calibration"))
    assert checked[-1].name == "OF5-m0.005-oversampled-calibration-s2"
    assert ablation.config.with_fields(observation="calibration") == checked[-1].config
    alone = sweep.plan(base, [("OF5", 0.005)], [2], Path("o"), sweep.parse_controls("shared-calibration"))[-1]
    assert alone.name == "OF5-m0.005-shared-calibration-s2"
    assert sweep.RUN_DIR.match(alone.name)["control"] == "shared-calibration"
    assert alone.config == shared.with_fields(observation="calibration")  # no extra robots: the one change
    for control, runs_as in (("oversampled-last-reach", ablation.config), ("shared-last-reach", shared)):
        watched = sweep.plan(base, [("OF5", 0.005)], [2], Path("o"), sweep.parse_controls(control))[-1]
        assert watched.name == f"OF5-m0.005-{control}-s2"
        assert sweep.RUN_DIR.match(watched.name)["control"] == control
        assert watched.config == runs_as.with_fields(observation="last-reach")  # the reading is the one change
    own = sweep.plan(base.with_fields(offsets="per-robot"), [("BF5", 0.1)], [2], Path("o"), sweep.parse_controls(
        "oversampled-calibration"))[-1].config  # fmt: skip
    assert own.offsets == "per-robot" and own.make_scenario().offsets == "per-robot"  # the fleet's own signs too


def test_the_report_pools_a_control_apart_from_the_run_it_controls():
    config = tiny("OF5", 0)
    shared = results.RunData("OF5-s0", config, True, {})
    alone = results.RunData("OF5-alone-s0", dataclasses.replace(config, robots=5), True, {})
    assert results.run_key(shared) == "OF5" and results.run_key(alone) == "OF5-alone"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--magnitudes-grid", "XX:0.1..1x3"], "KIND one of"),
        (["--magnitudes-grid", "OF:0.01..0.001x3"], "0 < LO < HI"),
        (["--magnitudes-grid", "OF:0.001..0.01x1"], "2 <= N"),
        (["--magnitudes-grid", "OF:nan"], "finite"),
        (["--magnitudes-grid", "OF:5"], "magnitude"),  # 5 m: beyond the kind's limit
        (["--magnitudes-grid", "OF:0.001,0.001"], "repeats"),
        (["--magnitudes-grid", "OF:0.001", "--counts", "31"], "--counts"),
        (["--magnitudes-grid", "OF:0.001", "--counts", "five"], "--counts"),
    ],
)
def test_bad_grid_is_one_line_exit_2(tmp_path, argv, message):
    code, _, err = cli([*argv, "--seeds", "0", "--out", str(tmp_path / "out")])
    assert code == 2 and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow  # the batched sweep's 4-run program
def test_grid_runs_train_at_their_magnitude_in_one_program(batched_sweep, tiny_run, tmp_path):
    """IF2 at the default 5 mm, named by its magnitude, is the plain IF2 run; at 2 cm it differs. The four
    runs share one program with the batched sweep (magnitude is data): nothing new is compiled."""
    tiny_sweep = batched_sweep
    out = tmp_path / "grid"
    argv = ["--magnitudes-grid", "IF:0.005,0.02", "--counts", "2", "--seeds", "0,1", *TINY_SWEEP_ARGS]
    code, stdout, stderr = cli([*argv, "--out", str(out)])
    assert code == 0, stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == ["IF2-m0.005-s0", "IF2-m0.005-s1", "IF2-m0.02-s0", "IF2-m0.02-s1"]
    assert "1 group(s) of <= 4 runs" in stdout
    assert run_io.config_from_json(out / "IF2-m0.02-s0").magnitude == 0.02
    assert_same_metrics(out / "IF2-m0.005-s0", tiny_run[0])
    assert read_rows(out / "IF2-m0.02-s0") != read_rows(out / "IF2-m0.005-s0")
    sums = report.summarize(report.load_runs(out))
    assert list(sums) == ["IF2-m0.005", "IF2-m0.02"] and sums["IF2-m0.02"].seeds == [0, 1]
    code, stdout, _ = cli([*argv, "--out", str(out)])  # resumes like any sweep
    assert code == 0 and "4 already complete (skipped)" in stdout

    # the dose evaluation: each run on clean robots and on robots all under its own error
    from kuka_mjx.study import dose

    for name in ("base-s0", "base-s1"):
        shutil.copytree(tiny_sweep[0] / name, out / name)
    dose.evaluate(out, episodes=1, log=lambda _: None, limit=False)  # the limit: tests/envs/test_scripted.py
    rows = {r["run"]: r for r in json.loads((out / dose.DOSE_FILE).read_text())}
    assert sorted(rows) == sorted(["base-s0", "base-s1", *names])
    assert rows["IF2-m0.02-s0"]["perturbed"]["episodes"] == 4 and "perturbed" not in rows["base-s0"]
    before = (out / dose.DOSE_FILE).read_text()
    dose.evaluate(out, episodes=1, log=lambda _: None, limit=False)  # nothing left to evaluate: the file stays
    assert (out / dose.DOSE_FILE).read_text() == before
    # a clean-alone control (study.controls) is evaluated on its own clean robots: no perturbed group
    robots = run_io.config_from_json(tiny_sweep[0] / "base-s0").robots
    shutil.copytree(tiny_sweep[0] / "base-s0", out / f"base{robots}-clean-alone-s0")
    dose.evaluate(out, episodes=1, log=lambda _: None, limit=False)
    row = next(r for r in json.loads((out / dose.DOSE_FILE).read_text()) if r["run"] == f"base{robots}-clean-alone-s0")
    assert row["perturbed"]["episodes"] == 0 and row["clean"]["episodes"] >= 30  # as many as a shared run's group
    assert dose.cells(out)[1]  # every row, the clean-alone's and the grid's, reads back
    assert dose.clean_alone(out) == {robots: {0: row["clean"]["success"]}}
    assert "| 2 | perturbed |" in dose.render(out, reps=200, figures=False)
    # another reach scored (--unscored): only runs whose observation remembers the last are evaluated
    # again, into a file of their own (none here), and dose.json is left as it was
    before = (out / dose.DOSE_FILE).read_text()
    dose.evaluate(out, episodes=1, log=lambda _: None, unscored=2)
    assert not (out / "dose-unscored2.json").exists() and (out / dose.DOSE_FILE).read_text() == before
    # --runs keeps to the runs it names: at another seed only they are evaluated again
    dose.evaluate(out, episodes=1, seed=7, log=lambda _: None, runs=["IF2-m0.02-*"])
    seeds = {r["run"]: r["seed"] for r in json.loads((out / dose.DOSE_FILE).read_text())}
    assert {name for name, s in seeds.items() if s == 7} == {"IF2-m0.02-s0", "IF2-m0.02-s1"}


def test_groups_never_mix_static_configs():
    a = [sweep.Run(tiny("base", k), Path(f"a{k}")) for k in range(3)]
    b = [sweep.Run(dataclasses.replace(tiny("base", k), robots=2), Path(f"b{k}")) for k in range(2)]
    groups = sweep.make_groups([a[0], b[0], a[1], b[1], a[2]], batch=2)
    assert [[r.path.name for r in g] for g in groups] == [["a0", "a1"], ["a2"], ["b0", "b1"]]


# -- the processes backend ------------------------------------------------------------------


@pytest.mark.slow  # two worker processes, each tracing the program anew: ~75 s
def test_processes_backend_trains_groups_in_worker_processes(one_by_one, tmp_path):
    out = tmp_path / "results"
    argv = ["--scenarios", "base", "--seeds", "0,1", *TINY_SWEEP_ARGS, "--out", str(out)]
    # No --batch: the two runs split into one group per worker.
    code, stdout, stderr = cli([*argv, "--backend", "processes", "--workers", "2"])
    assert code == 0, stderr
    assert "2 to train in 2 group(s) of <= 1 runs (processes)" in stdout
    assert stdout.count("queued for 2 worker process(es)") == 2 and "runs done 2/2" in stdout
    for name in ("base-s0", "base-s1"):  # each trained in its own spawned process, as alone here
        assert run_io.is_complete(out / name) and (out / name / "policy" / "policy.json").is_file()
        assert (out / name / "metrics.csv").read_text() == (one_by_one / name / "metrics.csv").read_text()
    code, stdout, _ = cli([*argv, "--backend", "processes"])
    assert code == 0 and "nothing to train" in stdout
    # a worker trains in the run's own directory, so a killed sweep leaves checkpoints to go on from
    interrupt(out / "base-s1", keep_checkpoints=2)
    code, stdout, stderr = cli([*argv, "--backend", "processes"])
    assert code == 0, stderr
    assert "resuming base-s1 from 9,600 env steps" in stdout and run_io.is_complete(out / "base-s1")
    assert (out / "base-s1" / "metrics.csv").read_text() == (one_by_one / "base-s1" / "metrics.csv").read_text()


# -- the report -----------------------------------------------------------------------------


def test_report_renders_from_the_tiny_sweep(tiny_sweep, tmp_path):
    src, _ = tiny_sweep
    out = tmp_path / "results"
    shutil.copytree(src, out)
    assert report.main([str(out), "--reps", "200"]) == 0
    text = (out / "REPORT.md").read_text()
    assert text.index("## Verdict rule") < text.index("## Claims") < text.index("## Per-scenario results")
    assert "| base | 2 | training |" in text and "| OF2 | 2 | training |" in text
    assert "Seeds per scenario: 2 (0, 1)" in text and "14,400 env steps reached" in text
    assert "fewer than the 5 any rule needs" in text  # two seeds decide nothing
    for png in ("fig2_score", "fig2_success", "fig3_score", "fig3_success", "other_score", "other_success"):
        assert (out / f"{png}.png").stat().st_size > 1000 and f"({png}.png)" in text
    # a results directory with a report in it is still a sweep directory
    code, stdout, _ = cli([*SWEEP, "--out", str(out)])
    assert code == 0 and "nothing to train" in stdout
