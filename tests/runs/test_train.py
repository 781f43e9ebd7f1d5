"""train.py: the real pipeline at a tiny budget — artefacts, determinism, resume, bad input."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kuka_mjx import runs as run_io
from kuka_mjx.deploy import policy as policy_io
from kuka_mjx.runs import train
from tests.conftest import TINY_ARGS, TINY_STEPS
from tests.helpers import ROOT


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def train_main(capsys, *args: str) -> tuple[int, str]:
    """train.py in-process: (exit code, stderr). Option errors exit through argparse."""
    try:
        code = train.main(list(args))
    except SystemExit as e:
        code = e.code
    return code, capsys.readouterr().err


def train_cli(*args: str, cwd: Path = ROOT, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "train.py"), *args], cwd=cwd, capture_output=True, text=True,
                          **kwargs)  # fmt: skip


def test_run_leaves_consistent_artefacts(tiny_run, tiny_config):
    out, final = tiny_run
    for name in ("config.json", "metrics.csv", "timing.csv", "curves.png", "final.json", "policy/policy.json"):
        assert (out / name).is_file(), name
    assert any((out / "tb").iterdir())
    rows = read_csv(out / "metrics.csv")
    assert [int(r["env_steps"]) for r in rows] == TINY_STEPS
    for r in rows:  # the clean and the perturbed group are both reported
        for group in ("all", "clean", "perturbed"):
            assert 0.0 <= float(r[f"{group}_success"]) <= 1.0
            assert 0 < float(r[f"{group}_length"]) <= tiny_config.env.max_episode_steps
    # 'all' is the robot-weighted mean of the two groups (2 clean, 2 perturbed)
    last = rows[-1]
    assert float(last["all_score"]) == pytest.approx(
        (float(last["clean_score"]) + float(last["perturbed_score"])) / 2, rel=1e-4
    )
    assert final["env_steps"] == TINY_STEPS[-1]
    # the losses of each update are written too (README: metrics.csv holds loss/KL/learning rate)
    for r in rows:
        assert float(r["v_loss"]) > 0 and float(r["total_loss"]) != 0 and float(r["kl_mean"]) > 0
        assert float(r["total_loss"]) == pytest.approx(
            float(r["policy_loss"]) + float(r["v_loss"]) + float(r["entropy_loss"]), rel=1e-3, abs=1e-6
        )
    saved = json.loads((out / "config.json").read_text())
    assert saved["config"]["scenario"] == "IF2" and saved["versions"]["jax"]
    assert run_io.config_from_json(out) == tiny_config
    pol = policy_io.load(out)
    assert pol.observation_size == 9 and pol.action_size == 4
    assert pol.meta["trained_on"] == {"scenario": "IF2", "seed": 0, "env_steps": TINY_STEPS[-1], "agent": "ppo"}


def test_interrupted_then_resumed_equals_uninterrupted(tiny_run, tiny_config, tmp_path):
    out, _ = tiny_run
    run = tmp_path / "interrupted"
    lines: list[str] = []

    def interrupt_after_first_eval(line: str) -> None:
        lines.append(line)
        if len(lines) == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_io.train_runs([tiny_config], [run], log=interrupt_after_first_eval)
    assert len(read_csv(run / "metrics.csv")) == 1 and not run_io.is_complete(run)
    run_io.train_runs([run_io.load_resumable(run)], [run], resume=True, log=lambda _: None)
    assert (run / "metrics.csv").read_text() == (out / "metrics.csv").read_text()


def _wait_for_checkpoint(run: Path, proc: subprocess.Popen, timeout: float = 600) -> None:
    """Wait for the first *complete* checkpoint: its digest is written after orbax's save, so a
    step folder alone may still be cut off by a kill (and then there is nothing to resume)."""
    start = time.time()
    while time.time() - start < timeout:
        if any((run / "checkpoint_digests").glob("*.json")):
            return
        if proc.poll() is not None:
            raise AssertionError(f"train.py ended early: {proc.stderr.read() if proc.stderr else ''}")
        time.sleep(0.2)
    raise AssertionError("no checkpoint appeared")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_cli_signal_then_resume(tiny_run, tmp_path, sig):
    """Ctrl-C writes a checkpoint and exits 130; SIGKILL loses at most the work since the last
    complete checkpoint. Either way --resume finishes the same curve as an uninterrupted run."""
    out, _ = tiny_run
    run = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *TINY_ARGS, "--out", str(run)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)  # fmt: skip
    _wait_for_checkpoint(run, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    if sig == signal.SIGINT and proc.returncode != 0:  # it may also have finished first
        assert proc.returncode == 130, err
        assert "--resume" in err
    # In this process: the resume compiles nothing new (tiny_run's program), a second train.py would trace anew.
    assert train.main(["--resume", str(run)]) == 0
    assert (run / "metrics.csv").read_text() == (out / "metrics.csv").read_text()
    assert not list((run / "checkpoints").glob("*tmp*")), "a half-written checkpoint was left behind"


def _snapshot(path: Path) -> dict[str, tuple[int, int]]:
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for p in path.rglob("*") if p.is_file()}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scenario", "XX5"], "unknown scenario"),
        (["--steps", "0"], "--steps"),
        (["--steps", "-5"], "--steps"),
        (["--scenario", "IF25", "--robots", "10"], "only 10 robots"),
        (["--magnitude", "-0.1"], "magnitude"),
        (["--robots", "many"], "invalid int"),
    ],
)
def test_bad_options_exit_2_and_write_nothing(tmp_path, monkeypatch, capsys, args, message):
    monkeypatch.chdir(tmp_path)  # where the default runs/ would appear
    code, err = train_main(capsys, *args, "--out", str(tmp_path / "new"))
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and message in err
    assert not (tmp_path / "new").exists() and not (tmp_path / "runs").exists()


def test_out_pointing_at_existing_run_is_refused(tiny_run, capsys):
    out, _ = tiny_run
    before = _snapshot(out)
    code, err = train_main(capsys, *TINY_ARGS, "--out", str(out))
    assert code == 2 and "--resume" in err
    assert _snapshot(out) == before


def test_resume_errors(tiny_run, tmp_path, capsys):
    out, _ = tiny_run
    empty = tmp_path / "empty"
    empty.mkdir()
    code, err = train_main(capsys, "--resume", str(empty))
    assert code == 2 and "not a run directory" in err

    no_ckpt = tmp_path / "no_ckpt"
    shutil.copytree(out, no_ckpt)
    shutil.rmtree(no_ckpt / "checkpoints")
    (no_ckpt / "final.json").unlink()
    code, err = train_main(capsys, "--resume", str(no_ckpt))
    assert code == 2 and "no complete checkpoint" in err

    corrupt = tmp_path / "corrupt"
    shutil.copytree(out, corrupt)
    (corrupt / "final.json").unlink()
    for f in (corrupt / "checkpoints").rglob("*"):
        if f.is_file() and f.stat().st_size > 0 and "d" in {p.name for p in f.parents}:
            f.write_bytes(b"\0" * 16)  # damage the array data, keep the metadata
    before = _snapshot(corrupt)
    code, err = train_main(capsys, "--resume", str(corrupt))
    assert code == 2 and "is corrupt" in err
    assert len(err.strip().splitlines()) == 1
    assert _snapshot(corrupt) == before

    code, err = train_main(capsys, "--resume", str(out), "--scenario", "OF5")
    assert code == 2 and "does not match" in err


@pytest.mark.parametrize("preset", ["default", "paper", "fast"])
def test_presets_apply_and_options_beat_them(preset):
    from kuka_mjx.runs.config import PRESETS, TrainConfig

    config = train.build_config(train.parse_args(["--preset", preset, "--seed", "7"]))
    for field, value in PRESETS[preset].items():
        assert config.get(field) == value
    assert config.seed == 7
    untouched = {f for f in TrainConfig().flat() if f not in PRESETS[preset] and f != "seed"}
    assert all(config.get(f) == TrainConfig().get(f) for f in untouched)
    given = train.build_config(train.parse_args(["--preset", preset, "--steps", "1e5"]))
    assert given.total_steps == 100_000
    assert train.build_config(train.parse_args([])) == train.build_config(train.parse_args(["--preset", "default"]))


def test_resume_of_a_complete_run_without_its_policy_exports_it_again(tiny_run, tmp_path, capsys):
    """Once `--resume` said "nothing to do" and left the run without a policy (issue 23)."""
    import shutil

    from kuka_mjx.deploy import policy as policy_io

    src, _ = tiny_run
    run = tmp_path / "run"
    shutil.copytree(src, run)
    shutil.rmtree(run / "policy")
    assert train.main(["--resume", str(run)]) == 0
    assert "exporting it again" in capsys.readouterr().out
    import numpy as np

    assert policy_io.load(run).meta == policy_io.load(src).meta
    with np.load(run / "policy" / "weights.npz") as a, np.load(src / "policy" / "weights.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for k in b.files:  # the same final state as the run exported: the same weights
            np.testing.assert_array_equal(a[k], b[k])
    assert train.main(["--resume", str(run)]) == 0 and "nothing to do" in capsys.readouterr().out
