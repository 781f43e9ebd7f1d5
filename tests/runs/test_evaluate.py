"""kuka_mjx.evaluate: a trained run re-evaluated from its checkpoint, and its CLI."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import jax
import pytest

from kuka_mjx import runs as run_io
from kuka_mjx.runs import evaluate
from kuka_mjx.runs.config import make_algo


def test_restored_state_reproduces_the_last_evaluation(tiny_run, tiny_config):
    """Restore + PPO.evaluate with training's own key gives the run's last metrics.csv row."""
    run_dir, _ = tiny_run
    algo = make_algo(tiny_config)
    ts = run_io.restore_latest(run_dir, algo, tiny_config)
    key = jax.random.fold_in(jax.random.PRNGKey(tiny_config.seed), ts.updates)
    out = jax.device_get(jax.jit(algo.evaluate)(ts, key))
    last = list(csv.DictReader((run_dir / "metrics.csv").open()))[-1]
    assert int(last["env_steps"]) == int(ts.env_steps)
    for field in ("all_score", "all_success", "clean_length", "perturbed_score"):
        assert float(last[field]) == pytest.approx(float(out[field]), rel=1e-5, abs=1e-6), field


def test_cli_reports_each_group_with_its_episode_count(tiny_run, tmp_path, capsys):
    run_dir, _ = tiny_run
    out = tmp_path / "eval.json"
    assert evaluate.main([str(run_dir), "--episodes", "3", "--json", str(out)]) == 0
    stdout = capsys.readouterr().out
    (row,) = json.loads(out.read_text())
    # IF2 on 4 robots: 2 clean and 2 perturbed, 3 episodes each
    assert (row["all"]["episodes"], row["clean"]["episodes"], row["perturbed"]["episodes"]) == (12, 6, 6)
    for g in ("all", "clean", "perturbed"):
        assert 0.0 <= row[g]["success"] <= 1.0
        assert row[g]["length"] > 0
    all_, clean, pert = row["all"], row["clean"], row["perturbed"]
    assert all_["score"] == pytest.approx((clean["score"] + pert["score"]) / 2, rel=1e-4)
    assert str(run_dir) in stdout and "n=12" in stdout


def test_module_entry_point_exits_2_on_bad_input(tmp_path):
    """`python -m kuka_mjx.evaluate` (the README's command) reaches main and its error path."""
    proc = subprocess.run(
        [sys.executable, "-m", "kuka_mjx.evaluate", str(tmp_path / "nope")], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"python -m kuka_mjx.evaluate: error: {tmp_path / 'nope'} is not a directory"
    ]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["{missing}"], "is not a directory"),
        (["{run}", "--episodes", "0"], "argument --episodes: must be in [1, 1,000]"),
        (["{empty}"], "is not a run directory"),
        (["{run}", "--json", "{missing}/x.json"], "cannot write"),
        (["{run}", "--json", "{run}/config.json"], "already exists; pass --force"),
        (["{run}", "--json", "/proc/x.json"], "cannot write in /proc"),  # root passes os.access there
    ],
)
def test_bad_input_is_one_line_exit_2(tiny_run, tmp_path, capsys, args, message):
    run_dir, _ = tiny_run
    (tmp_path / "empty").mkdir()
    names = {"run": run_dir, "missing": tmp_path / "nope", "empty": tmp_path / "empty"}
    argv = [a.format(**names) for a in args]
    try:
        code = evaluate.main(argv)
    except SystemExit as e:  # option errors (e.g. --episodes out of bounds) exit through argparse
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_json_replaces_an_existing_file_only_with_force(tiny_run, tmp_path, capsys):
    run_dir, _ = tiny_run
    out = tmp_path / "eval.json"
    out.write_text("keep\n")
    assert evaluate.main([str(run_dir), "--episodes", "1", "--json", str(out)]) == 2
    assert out.read_text() == "keep\n"
    assert evaluate.main([str(run_dir), "--episodes", "1", "--json", str(out), "--force"]) == 0
    assert json.loads(out.read_text())[0]["all"]["episodes"] == 4


def test_under_another_scenario_regroups_the_robots(tiny_run):
    """IF2 trained on 4 robots: under its own scenario the numbers are the default's; under
    IF4 every robot is perturbed; under base none is."""
    run_dir, _ = tiny_run
    (own,) = evaluate.evaluate_runs([run_dir], 2, 1000)
    (same,) = evaluate.evaluate_runs([run_dir], 2, 1000, under="IF2")
    assert {g: same[g] for g in ("all", "clean", "perturbed")} == {g: own[g] for g in ("all", "clean", "perturbed")}
    (every,) = evaluate.evaluate_runs([run_dir], 2, 1000, under="IF4", under_magnitude=0.02)
    assert (every["clean"]["episodes"], every["perturbed"]["episodes"]) == (0, 8)
    assert every["under"] == {"scenario": "IF4", "magnitude": 0.02}
    assert every["all"]["success"] == every["perturbed"]["success"]
    (none,) = evaluate.evaluate_runs([run_dir], 2, 1000, under="base")
    assert (none["clean"]["episodes"], none["perturbed"]["episodes"]) == (8, 0)


def test_wilson_interval_is_not_a_point_at_zero_or_one():
    lo, hi = evaluate.wilson(1.0, 600)
    assert hi == pytest.approx(1.0) and 0.99 < lo < 1.0  # 600/600: [0.9936, 1]
    lo, hi = evaluate.wilson(0.5, 100)
    assert lo == pytest.approx(0.4038, abs=1e-3) and hi == pytest.approx(0.5962, abs=1e-3)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--under", "XX3"], "--under: unknown scenario 'XX3'"),
        (["--under", "IF5"], "--under: scenario IF5 perturbs 5 robots but only 4"),
        (["--magnitude", "0.01"], "pass --under SCENARIO with it"),
    ],
)
def test_bad_under_is_one_line_exit_2(tiny_run, capsys, args, message):
    run_dir, _ = tiny_run
    assert evaluate.main([str(run_dir), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_initial_evaluates_the_networks_training_starts_from(tiny_run, tiny_config, tmp_path, capsys):
    """--initial rebuilds each seed's step-0 state as training does (the vmapped init of runs.loop)
    and needs only config.json: no checkpoint is read."""
    import shutil

    import numpy as np

    from kuka_mjx.runs.loop import _compiled

    algo, init_batched, _, _ = _compiled(tiny_config.static_key())
    perts = tiny_config.make_scenario().stacked(algo.env.sensor_size)
    batched = init_batched(jax.random.PRNGKey(tiny_config.seed)[None], jax.tree.map(lambda x: x[None], perts))
    _, _, init = evaluate._evaluator(tiny_config.static_key())
    single = init(jax.random.PRNGKey(tiny_config.seed), perts)
    for a, b in zip(jax.tree.leaves(batched.params), jax.tree.leaves(single.params)):
        np.testing.assert_allclose(np.asarray(a)[0], np.asarray(b), rtol=1e-6, atol=1e-7)

    run_dir, _ = tiny_run
    bare = tmp_path / "IF2-s0"
    bare.mkdir()
    shutil.copy(run_dir / "config.json", bare / "config.json")
    out = tmp_path / "initial.json"
    assert evaluate.main([str(bare), "--initial", "--episodes", "1", "--json", str(out)]) == 0
    (row,) = json.loads(out.read_text())
    assert row["env_steps"] == 0 and row["all"]["episodes"] == 4 and "@0 steps" in capsys.readouterr().out
    code = evaluate.main([str(bare), "--episodes", "1"])  # without --initial it needs a checkpoint
    assert code == 2 and "checkpoint" in capsys.readouterr().err
