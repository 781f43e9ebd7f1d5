"""sweeps/: a tiny batched sweep equals the same runs one by one; resume; bad input; report and claims; Ray."""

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

import numpy as np
import pytest

from kuka_mjx import runs as run_io
from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.runs.metrics import LOSS_FIELDS
from kuka_mjx.study import report, sweep
from kuka_mjx.study import sweep as sweep_cli
from tests.conftest import TINY

ROOT = Path(__file__).resolve().parent.parent
TINY_SWEEP_ARGS = [
    "--preset", "legacy",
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


def _tolerance(field: str, row: dict[str, str], first: bool) -> dict[str, float]:
    # A score's std is a difference of large sums, so float rounding (batched vs one-by-one
    # reduction order) shows in it first: 1.6e-4 relative after two updates of (64, 64) nets.
    if field.endswith("_score_std"):
        return {"rel": 1e-3, "abs": 2e-3 * max(abs(float(row[field.removesuffix("_std")])), 1.0)}
    # The losses (added with issue 15) are minibatch means of small differences (the clipped
    # surrogate sits near 0), so reduction order moves them first: 3e-4 relative at the first
    # evaluation. Compared like the KL, with an absolute floor of 0.25 % of a typical total loss.
    if field in LOSS_FIELDS:
        return {"rel": 5e-2, "abs": 1e-4}
    if first:
        return {"rel": 1e-4, "abs": 1e-6}
    return {"rel": 5e-2 if field in TRAINING_STATS else 1e-3, "abs": 1e-6}


def assert_same_metrics(a: Path, b: Path) -> None:
    rows_a, rows_b = read_rows(a), read_rows(b)
    assert len(rows_a) == len(rows_b) > 0
    for i, (ra, rb) in enumerate(zip(rows_a, rows_b)):
        assert (ra["env_steps"], ra["updates"]) == (rb["env_steps"], rb["updates"])
        for k in run_io.METRIC_FIELDS:
            x, y = float(ra[k]), float(rb[k])
            if math.isnan(x) or math.isnan(y):  # base has no perturbed group
                assert math.isnan(x) and math.isnan(y), (a.name, k)
                continue
            assert x == pytest.approx(y, **_tolerance(k, ra, i == 0)), (a.name, ra["env_steps"], k)


def mtimes(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory) -> tuple[Path, str]:
    """The tiny sweep through the CLI, batched: 2 scenarios x 2 seeds in one program."""
    run_io.enable_compilation_cache()
    out = tmp_path_factory.mktemp("sweep") / "results"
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
        assert [int(r["env_steps"]) for r in read_rows(run)] == [1280, 2560, 3200]
    assert "1 group(s) of <= 4 runs" in stdout  # one program for both scenarios and both seeds
    assert "[group 1/1] [4 runs] steps 3,200/3,200" in stdout  # train_runs' own progress lines
    assert "runs done 4/4" in stdout and "env-steps/s" in stdout and "ETA" in stdout


def _tensorboard_scalars(run: Path) -> dict[str, list[float]]:
    """Every scalar in a run's TensorBoard events, by tag (records: u64 length, u32 crc, data, u32 crc)."""
    from tensorboardX.proto import event_pb2

    scalars: dict[str, list[float]] = {}
    for f in sorted((run / "tb").rglob("events.*")):
        data, i = f.read_bytes(), 0
        while i < len(data):
            n = int.from_bytes(data[i : i + 8], "little")
            for v in event_pb2.Event.FromString(data[i + 12 : i + 12 + n]).summary.value:
                scalars.setdefault(v.tag, []).append(v.simple_value)
            i += 16 + n
    return scalars


def test_tensorboard_has_every_evaluation_and_no_empty_group(tiny_sweep):
    out, _ = tiny_sweep
    base, perturbed = _tensorboard_scalars(out / "base-s0"), _tensorboard_scalars(out / "OF2-s0")
    assert not [t for t in base if t.startswith("perturbed_")]  # base has no perturbed robots: nan, left out
    assert set(base) == {t for t in perturbed if not t.startswith("perturbed_")}
    assert "perturbed_success" in perturbed and "clean_success" in base
    for tag, values in base.items():
        assert len(values) == 3 and all(math.isfinite(v) for v in values), tag
    rows = read_rows(out / "OF2-s0")
    assert perturbed["perturbed_success"] == pytest.approx([float(r["perturbed_success"]) for r in rows])


def test_batched_sweep_equals_runs_one_by_one(tiny_sweep, one_by_one):
    out, _ = tiny_sweep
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


def test_incomplete_run_is_cleared_and_restarted(tiny_sweep, tmp_path):
    src, _ = tiny_sweep
    out = tmp_path / "results"
    shutil.copytree(src, out)
    victim = out / "OF2-s1"
    (victim / "final.json").unlink()  # as if the sweep had been interrupted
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
    code, _, stderr = cli([*SWEEP, "--out", str(out), "--steps", "6400"])
    assert code == 2
    assert stderr.count("\n") == 1 and "total_steps 3200 (asked 6400)" in stderr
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
        (["--backend", "dask"], "invalid choice"),
        (["--backend", "ray", "--compare-sequential"], "--backend local only"),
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
    # a directory holding only run directories and a report is a sweep directory
    (tmp_path / "notes.txt").unlink()
    (tmp_path / "base-s7").mkdir()
    (tmp_path / "REPORT.md").write_text("")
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
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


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


# -- the report -----------------------------------------------------------------------------


def test_report_renders_from_the_tiny_sweep(tiny_sweep, tmp_path):
    src, _ = tiny_sweep
    out = tmp_path / "results"
    shutil.copytree(src, out)
    assert report.main([str(out)]) == 0
    text = (out / "REPORT.md").read_text()
    assert text.index("## Verdict rule") < text.index("## Claims") < text.index("## Per-scenario results")
    assert "| base | 2 |" in text and "| OF2 | 2 |" in text
    assert "Seeds per scenario: 2 (0, 1)" in text and "3,200 env steps reached" in text
    for png in ("fig2_score", "fig2_success", "fig3_score", "fig3_success", "other_score", "other_success"):
        assert (out / f"{png}.png").stat().st_size > 1000 and f"({png}.png)" in text
    # a results directory with a report in it is still a sweep directory
    code, stdout, _ = cli([*SWEEP, "--out", str(out)])
    assert code == 0 and "nothing to train" in stdout


EVALS = 10


def write_run(root: Path, scenario: str, seed: int, success, score=None, complete: bool = True) -> None:
    """A synthetic run directory: config.json, metrics.csv (EVALS evaluations), final.json."""
    config = TrainConfig(scenario=scenario, seed=seed, total_steps=1_000_000, eval_every=100_000)
    run = root / f"{scenario}-s{seed}"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(run_io.config_to_json(config)))
    success = np.asarray(success, float)
    score = np.asarray(score if score is not None else 2000 * success - 1000, float)
    n_pert = int(config.make_scenario().perturbed_mask.sum())
    rows = []
    for i in range(len(success)):
        row = dict.fromkeys(run_io.METRIC_FIELDS, 0.0)
        row.update(env_steps=(i + 1) * 100_000, updates=i + 1)
        for g in run_io.GROUPS:
            nan = g == "perturbed" and n_pert == 0
            row[f"{g}_score"] = math.nan if nan else score[i]
            row[f"{g}_success"] = math.nan if nan else success[i]
            row[f"{g}_score_std"] = math.nan if nan else 10.0
        rows.append(row)
    with open(run / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=run_io.METRIC_FIELDS)
        w.writeheader()
        w.writerows(rows)
    if complete:
        (run / "final.json").write_text(json.dumps(rows[-1]))


RAMP = np.minimum(1.0, np.arange(1, EVALS + 1) / 4)  # converges: 1.0 from the 4th evaluation
SLOW = np.minimum(1.0, np.arange(1, EVALS + 1) / 7)  # converges later: less success over training
FAIL = np.full(EVALS, 0.3)
WORSE_FAIL = np.full(EVALS, 0.1)
NOISY_SCORE = 2000 * RAMP - 1000 + np.tile([-150.0, 150.0], EVALS // 2)  # converges, but oscillates


def paper_like(root: Path, seeds=(0, 1)) -> None:
    """Every scenario behaving as the paper says."""
    curves = {"base": (RAMP, None), "IV5": (RAMP, None), "IF15-large": (RAMP, None)}
    curves |= {f"IF{n}": (RAMP, None) for n in (5, 15, 25)}
    curves |= {f"IV{n}": (RAMP, NOISY_SCORE) for n in (15, 25)}
    curves |= {f"OF{n}": (SLOW, None) for n in (5, 15, 25)}
    curves |= {f"OV{n}": (SLOW, None) for n in (5, 15, 25)}
    curves |= {"OF15-large": (FAIL, None), "IF25-multi": (FAIL, None), "OF25-multi": (WORSE_FAIL, None)}
    for s, (success, score) in curves.items():
        for k in seeds:
            write_run(root, s, k, success, score)


def verdicts(root: Path) -> dict[str, str]:
    return {c.id: c.verdict for c in report.evaluate_claims(report.summarize(report.load_runs(root)))}


def test_claims_reproduced_on_paper_like_results(tmp_path):
    paper_like(tmp_path)
    assert verdicts(tmp_path) == dict.fromkeys(("C1", "C2", "C3", "C4", "C5", "C6", "C7"), report.REPRODUCED)
    assert report.main([str(tmp_path)]) == 0
    text = (tmp_path / "REPORT.md").read_text()
    assert text.index("fixed before looking at the numbers") < text.index("| C1 |") < text.index("| base | 2 |")
    assert "Summary: 7 reproduced, 0 partly, 0 not reproduced, 0 not tested." in text
    assert "Seeds per scenario: 2 (0, 1)" in text and "1.00M asked" in text


def test_claims_on_known_inputs(tmp_path):
    # only the large-magnitude pair: IF15-large converges, OF15-large does not
    write_run(tmp_path / "c5", "IF15-large", 0, RAMP)
    write_run(tmp_path / "c5", "OF15-large", 0, FAIL)
    v = verdicts(tmp_path / "c5")
    assert v["C5"] == report.REPRODUCED
    assert v["C7"] == report.PARTLY  # its one tested pair holds, seven pairs were not run
    assert all(v[c] == report.NOT_TESTED for c in ("C1", "C2", "C3", "C4", "C6"))
    # everything converges alike: perturbations change nothing
    alike = tmp_path / "alike"
    for s in report.FIG2 + report.FIG3:
        write_run(alike, s, 0, RAMP)
    v = verdicts(alike)
    assert v["C1"] == v["C2"] == v["C4"] == report.REPRODUCED
    assert v["C5"] == report.PARTLY  # half of it: IF15-large converges, but so does OF15-large
    assert v["C3"] == v["C6"] == v["C7"] == report.NOT_REPRODUCED
    # 2 of 3 seeds converge; an incomplete run is left out
    for k, curve in enumerate((RAMP, RAMP, FAIL)):
        write_run(tmp_path / "seeds", "base", k, curve)
    write_run(tmp_path / "seeds", "base", 3, FAIL, complete=False)
    sums = report.summarize(report.load_runs(tmp_path / "seeds"))
    assert sums["base"].seeds == [0, 1, 2]
    assert verdicts(tmp_path / "seeds")["C1"] == report.PARTLY


def test_summary_numbers_on_a_known_curve(tmp_path):
    unstable = np.array([0.0, 0.5, 0.9, 1.0, 1.0, 1.0, 1.0, 1.0, 0.6, 1.0])
    write_run(tmp_path, "base", 0, unstable)
    s = report.summarize(report.load_runs(tmp_path))["base"]
    assert s.steps_to_90 == [300_000]  # the third evaluation
    assert s.final_success[0] == 1.0
    assert s.last_success_std[0] == pytest.approx(0.2)  # std of the last 2 of 10 evaluations: [0.6, 1.0]
    assert not s.converged[0]  # final success is fine, but the end of training is not stable


def test_report_cli_bad_input(tmp_path):
    with pytest.raises(SystemExit) as e:
        report.main([str(tmp_path / "missing")])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        report.main([str(tmp_path)])  # exists, but no complete run
    assert e.value.code == 2


def _evaluation(run: str, steps: int, success: dict[str, float]) -> dict:
    """A row as kuka_mjx.evaluate --json writes it (20 episodes per robot, 30 robots)."""
    row = {"run": f"results/{run}", "env_steps": steps, "episodes_per_robot": 20}
    for g, p in success.items():
        n = 600 if g == "all" else 300
        row[g] = {"episodes": n, "success": p, "success_se": math.sqrt(p * (1 - p) / n), "score": 0.0, "length": 1.0}
    return row


def test_report_adds_re_evaluations_of_final_policies(tmp_path):
    for k in (0, 1):
        write_run(tmp_path, "base", k, RAMP)
        write_run(tmp_path, "IF15", k, FAIL)
    final = EVALS * 100_000
    rows = [
        _evaluation("base-s0", final, {"all": 0.95, "clean": 0.95, "perturbed": math.nan}),
        _evaluation("base-s1", final, {"all": 0.85, "clean": 0.85, "perturbed": math.nan}),
        _evaluation("IF15-s0", final, {"all": 0.5, "clean": 0.6, "perturbed": 0.4}),
        _evaluation("IF15-s1", final - 100_000, {"all": 0.9, "clean": 0.9, "perturbed": 0.9}),  # stale
    ]
    (tmp_path / report.EVALUATIONS).write_text(json.dumps(rows))
    before = verdicts(tmp_path)
    assert report.main([str(tmp_path)]) == 0
    text = (tmp_path / "REPORT.md").read_text()
    section = text[text.index("## Final policies re-evaluated") : text.index("## Figures")]
    assert "20 fresh episodes per robot" in section and "±0.020" in section  # sqrt(.5 * .5 / 600)
    assert "| base | 2 | 0.90 ± 0.05 | 0.90 ± 0.05 | — | 0.95, 0.85 |" in section
    assert "| IF15 | 1 | 0.50 ± 0.00 | 0.60 ± 0.00 | 0.40 ± 0.00 | 0.50 |" in section
    assert "Not re-evaluated at their final step: IF15-s1." in section
    assert verdicts(tmp_path) == before  # the verdicts read only the training evaluations
    (tmp_path / report.EVALUATIONS).write_text("{not json")
    with pytest.raises(SystemExit) as e:
        report.main([str(tmp_path)])
    assert e.value.code == 2
