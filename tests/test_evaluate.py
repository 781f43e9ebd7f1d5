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
