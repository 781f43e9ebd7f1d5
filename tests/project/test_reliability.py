"""Issue 14: faults that must lose nothing, and bad input that must be one line and exit 2.

Every test reuses the session's tiny finished run (conftest.tiny_run); the few resumes train
one update each on the already-compiled program.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import errno
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from kuka_mjx import runs as run_io
from kuka_mjx.deploy import policy as policy_io
from kuka_mjx.runs import loop, rundir, train
from kuka_mjx.runs.checkpoint import verified_step
from kuka_mjx.study import sweep
from tests.conftest import TINY_ARGS, TINY_STEPS
from tests.helpers import ROOT, cut_before_last_checkpoint, run_main, run_main_fd, snapshot, tensorboard_scalars


@pytest.fixture()
def resumable(tiny_run, tmp_path) -> Path:
    """The tiny run as if killed after its last evaluation row but before that checkpoint:
    metrics.csv has 3 rows, the newest complete checkpoint is at update 2 (2 rows)."""
    src, _ = tiny_run
    return cut_before_last_checkpoint(src, tmp_path / "run")


class Killed(BaseException):
    """Stands in for SIGKILL: nothing in the code under test catches a BaseException subclass."""


# -- 1: metrics.csv on resume -----------------------------------------------------------------


def test_resume_leaves_tensorboard_one_point_per_evaluation(tiny_run, resumable):
    """A kill between a row and its checkpoint, and an events file cut off mid-write, once left
    duplicate or unreadable TensorBoard points after the resume (issue 23)."""
    events = sorted((resumable / "tb").glob("events.*"))
    events[-1].write_bytes(events[-1].read_bytes()[:7])  # the newest one cut off mid-record
    assert train.main(["--resume", str(resumable)]) == 0
    scalars = tensorboard_scalars(resumable)
    steps = [int(line.split(",")[0]) for line in (resumable / "metrics.csv").read_text().splitlines()[1:]]
    assert [s for s, _ in scalars["all_success"]] == steps == TINY_STEPS
    assert scalars == tensorboard_scalars(tiny_run[0])  # the uninterrupted run's points exactly


def test_kill_during_resume_rewrite_keeps_metrics_and_resumes_identically(tiny_run, resumable, monkeypatch):
    src, _ = tiny_run
    before = (resumable / "metrics.csv").read_bytes()
    real_replace = os.replace

    def killed_at_rename(a, b):  # the new file is written and fsynced; the rename never happens
        if str(b).endswith("metrics.csv"):
            raise Killed
        real_replace(a, b)

    monkeypatch.setattr(rundir.os, "replace", killed_at_rename)
    with pytest.raises(Killed):
        train.main(["--resume", str(resumable)])
    assert (resumable / "metrics.csv").read_bytes() == before  # the previous file, intact
    monkeypatch.setattr(rundir.os, "replace", real_replace)
    code, _, err = run_main(train.main, ["--resume", str(resumable)])
    assert code == 0, err
    assert (resumable / "metrics.csv").read_bytes() == (src / "metrics.csv").read_bytes()
    assert not list(resumable.glob("*.tmp"))


def test_row_cut_off_mid_append_is_dropped_on_resume(tiny_run, resumable):
    src, _ = tiny_run
    text = (resumable / "metrics.csv").read_text()
    (resumable / "metrics.csv").write_text(text[: len(text) - 40])  # the last row half written
    code, _, err = run_main(train.main, ["--resume", str(resumable)])
    assert code == 0, err
    assert (resumable / "metrics.csv").read_bytes() == (src / "metrics.csv").read_bytes()


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda t: "\n".join(t.split("\n")[:1] + t.split("\n")[2:]), "no row at env step 4,800"),
        (lambda t: "", "no valid header"),
        (lambda t: t.replace(",", ",x", 1).replace("\n", "\nzz,", 2), "is corrupt"),
        (None, "metrics.csv is missing"),
    ],
)
def test_metrics_not_matching_the_checkpoint_is_a_one_line_error(resumable, damage, message):
    path = resumable / "metrics.csv"
    if damage is None:
        path.unlink()
    else:
        path.write_text(damage(path.read_text()))
    before = snapshot(resumable)
    code, _, err = run_main(train.main, ["--resume", str(resumable)])
    assert code == 2 and err.count("\n") == 1 and message in err, err
    assert snapshot(resumable) == before


def test_empty_digest_is_named_in_one_line(resumable):
    digest = sorted((resumable / "checkpoint_digests").glob("*.json"))[-1]
    digest.write_text("")
    code, _, err = run_main(train.main, ["--resume", str(resumable)])
    assert code == 2 and err.count("\n") == 1 and f"{digest} is corrupt" in err, err


def test_resume_without_checkpoints_creates_nothing(resumable):
    shutil.rmtree(resumable / "checkpoints")
    before = snapshot(resumable)
    code, _, err = run_main(train.main, ["--resume", str(resumable)])
    assert code == 2 and "no complete checkpoint" in err
    assert snapshot(resumable) == before and not (resumable / "checkpoints").exists()


def test_resume_accepts_the_runs_effective_magnitude(tiny_run, resumable):
    src, _ = tiny_run
    code, _, err = run_main(train.main, ["--resume", str(resumable), "--magnitude", "0.005"])
    assert code == 0, err
    assert (resumable / "metrics.csv").read_bytes() == (src / "metrics.csv").read_bytes()
    code, _, err = run_main(train.main, ["--resume", str(src), "--magnitude", "0.006"])
    assert code == 2 and "does not match" in err


# -- 2: sweeps clear only what they wrote ----------------------------------------------------


def _sweep_args(out: Path) -> list[str]:
    return ["--scenarios", "IF2", "--seeds", "0", *TINY_ARGS[2:], "--out", str(out)]


def test_sweep_refuses_to_clear_a_directory_it_did_not_create_or_holding_user_files(tmp_path):
    out = tmp_path / "results"
    run = out / "IF2-s0"
    run.mkdir(parents=True)
    (run / "notes.txt").write_text("mine")
    code, _, err = run_main(sweep.main, _sweep_args(out))
    assert code == 2 and err.count("\n") == 1 and "not created by sweeps.run" in err, err
    assert (run / "notes.txt").read_text() == "mine"

    (run / rundir.SWEEP_MARKER).write_text("")  # made by the sweep, but the user added a file
    (run / "config.json").write_text("{}")
    code, _, err = run_main(sweep.main, _sweep_args(out))
    assert code == 2 and err.count("\n") == 1 and "files the sweep did not write (notes.txt)" in err, err
    assert (run / "notes.txt").read_text() == "mine" and (run / "config.json").read_text() == "{}"


# -- 3: one process per run directory --------------------------------------------------------

HOLD = """
import sys, time
from pathlib import Path
from kuka_mjx.runs.rundir import lock_runs
with lock_runs([Path(sys.argv[1])]):
    print("held", flush=True)
    time.sleep(120)
"""


@contextlib.contextmanager
def held_by_another_process(path: Path):
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(path)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
        yield proc.pid
    finally:
        proc.kill()
        proc.wait()


def test_second_process_on_a_run_directory_exits_2_naming_the_holder(tiny_run, resumable, tmp_path):
    fresh = tmp_path / "fresh"
    with held_by_another_process(fresh) as pid:
        code, _, err = run_main(train.main, [*TINY_ARGS, "--out", str(fresh)])
        assert code == 2 and err.count("\n") == 1 and f"in use by pid {pid}" in err, err
        assert [p.name for p in fresh.iterdir()] == [rundir.LOCK_NAME]
    before = snapshot(resumable)
    with held_by_another_process(resumable) as pid:
        code, _, err = run_main(train.main, ["--resume", str(resumable)])
        assert code == 2 and f"in use by pid {pid}" in err, err
        assert snapshot(resumable) == before
    out = tmp_path / "results"
    with held_by_another_process(out / "IF2-s0") as pid:
        code, _, err = run_main(sweep.main, _sweep_args(out))
        assert code == 2 and f"in use by pid {pid}" in err, err


def test_resume_of_a_run_another_process_has_just_started_names_that_process(tmp_path):
    """A run in its first minutes holds its lock but no config.json or checkpoint yet: --resume
    used to say "not a run directory (no config.json)" or "no complete checkpoint", as if it
    were broken. It names the process that holds it, and touches nothing."""
    starting = tmp_path / "starting"
    with held_by_another_process(starting) as pid:
        code, _, err = run_main(train.main, ["--resume", str(starting)])
        assert code == 2 and err.count("\n") == 1 and f"in use by pid {pid}" in err, err
        (starting / "config.json").write_text("{}")  # written, its first checkpoint not yet
        code, _, err = run_main(train.main, ["--resume", str(starting)])
        assert code == 2 and f"in use by pid {pid}" in err, err
        assert sorted(p.name for p in starting.iterdir()) == sorted(["config.json", rundir.LOCK_NAME])


# -- 4: divergence ---------------------------------------------------------------------------


def test_non_finite_parameters_stop_the_run_before_anything_is_written(tiny_config, tmp_path, monkeypatch):
    real = loop._compiled(tiny_config.static_key())
    calls = []

    def poisoned_update(ts, n):  # the second update's parameters come out NaN
        ts, metrics = real[2](ts, n)
        calls.append(n)
        if len(calls) == 2:
            nan = jax_tree_nan(ts.params)
            ts = ts.replace(params=nan)
        return ts, metrics

    monkeypatch.setattr(loop, "_compiled", lambda key: (real[0], real[1], poisoned_update, real[3]))
    run = tmp_path / "run"
    code, _, err = run_main(train.main, [*TINY_ARGS, "--out", str(run)])
    assert code == 2 and err.count("\n") == 1 and "training diverged" in err, err
    # The first evaluation (update 1) and its checkpoint stand; nothing of the NaN update is written.
    assert verified_step(run) == 1 and len((run / "metrics.csv").read_text().splitlines()) == 2
    assert not (run / "policy").exists() and not (run / "final.json").exists()


def jax_tree_nan(tree):
    import jax
    import jax.numpy as jnp

    def nan(x):
        x = jnp.asarray(x)
        return jnp.full_like(x, jnp.nan) if jnp.issubdtype(x.dtype, jnp.inexact) else x

    return jax.tree.map(nan, tree)


def test_rollout_and_export_refuse_non_finite_weights(exported_run, tmp_path):
    from kuka_mjx.deploy import export, rollout

    run = tmp_path / "run"
    shutil.copytree(exported_run.path, run)
    weights = dict(np.load(run / "policy" / "weights.npz"))
    weights["mean_bias"] = np.full_like(weights["mean_bias"], np.nan)
    np.savez(run / "policy" / "weights.npz", **weights)
    with pytest.raises(policy_io.PolicyError, match="non-finite"):
        policy_io.load(run)
    for main, extra in ((rollout.main, ["--episodes", "1"]), (export.main, ["--onnx", str(tmp_path / "p.onnx")])):
        code, _, err = run_main(main, [str(run), *extra])
        assert code == 2 and err.count("\n") == 1 and "non-finite" in err, err
    assert not (tmp_path / "p.onnx").exists()
    with pytest.raises(ValueError, match="non-finite"):
        policy_io.export(tmp_path / "p", exported_run.params, jax_tree_nan(exported_run.normalizer), {})


# -- 5: bad input ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--steps", "inf"], "argument --steps"),
        (["--steps", "1e400"], "argument --steps"),
        (["--steps", "1e30"], "argument --steps"),
        (["--eval-every", "inf"], "argument --eval-every"),
        (["--seed", "18446744073709551616"], "argument --seed"),
        (["--robots", "1000000000000"], "argument --robots"),
        (["--eval-episodes", "99999999999"], "argument --eval-episodes"),
        (["--max-episode-steps", "99999999999"], "argument --max-episode-steps"),
        (["--magnitude", "3e38"], "argument --magnitude"),
        (["--magnitude", "nan"], "argument --magnitude"),
        (["--scenario", "IF0"], "unknown scenario 'IF0'"),
        (["--scenario", "IF5\n"], "is not a valid name"),
        (["--scenario", "IF\u0665"], "is not a valid name"),
        (["--robots", "\u0665"], "argument --robots"),
    ],
)
def test_bad_numbers_and_names_exit_2_writing_nothing(tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_main(train.main, [*TINY_ARGS, *args, "--out", str(tmp_path / "new")])
    assert code == 2 and err.count("\n") == 1 and message in err, err
    assert list(tmp_path.iterdir()) == []


def test_unwritable_out_is_refused_before_any_work(tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    for out, message in ((a_file, "is a file"), (a_file / "run", "is under the file")):
        code, _, err = run_main(train.main, [*TINY_ARGS, "--out", str(out)])
        assert code == 2 and err.count("\n") == 1 and message in err, err
    assert a_file.read_text() == "x"


def test_python_api_errors_are_value_errors_with_the_cli_message(tiny_config, tmp_path):
    with pytest.raises(ValueError, match=r"--steps must be in \[1, 100,000,000,000\]"):
        run_io.train_runs([tiny_config.with_fields(total_steps=10**30)], [tmp_path / "r"])
    with pytest.raises(TypeError, match="--robots must be a whole number"):
        run_io.train_runs([tiny_config.with_fields(robots=4.0)], [tmp_path / "r"])
    assert not (tmp_path / "r").exists()


def _catches(pid: int, sig: int) -> bool:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    return False


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_early_signal_is_never_swallowed(tmp_path, sig):
    """A signal during the imports (1-2.5 s after start) used to be raised inside a JAX gc
    callback and dropped: the run then finished with exit 0. It must exit 130, and not
    suggest --resume for a run that has no checkpoint."""
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *TINY_ARGS, "--out", str(run)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.time() + 60
    # SIGTERM is caught once train.py's handler is in place (Python catches SIGINT from the start)
    while not _catches(proc.pid, signal.SIGTERM) and time.time() < deadline:
        time.sleep(0.01)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "--resume" not in err and "nothing to resume" in err
    assert not run.exists()


def test_magnitude_bound_is_documented_and_enforced():
    from kuka_mjx import perturbations as pert
    from kuka_mjx import validate

    assert math.isclose(validate.MAX_MAGNITUDE, 1.0)
    pert.scenario("IV25", 30, validate.MAX_MAGNITUDE)
    with pytest.raises(ValueError, match=r"magnitude must be a finite number in \[0, 1\]"):
        pert.scenario("IV25", 30, 3e38)


# -- 6: the file system fails ----------------------------------------------------------------


def _mount(*args: str) -> bool:
    """mount(8) as root; False where this machine does not allow it (not root, no CAP_SYS_ADMIN)."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    return subprocess.run(["mount", *args], capture_output=True).returncode == 0


@contextlib.contextmanager
def read_only(path: Path):
    """`path` read-only: a read-only bind mount as root (root writes through permission bits),
    else every directory in it chmod a-w."""
    if _mount("--bind", str(path), str(path)):
        try:
            if not _mount("-o", "remount,ro,bind", str(path)):
                pytest.skip("cannot remount a bind mount read-only here")
            yield
        finally:
            subprocess.run(["umount", str(path)], check=True)
        return
    dirs = [path, *(p for p in path.rglob("*") if p.is_dir())]
    for d in dirs:
        d.chmod(0o555)
    try:
        yield
    finally:
        for d in dirs:
            d.chmod(0o755)


def test_read_only_run_directory_at_resume_is_one_line_and_changes_nothing(resumable):
    before = snapshot(resumable)
    with read_only(resumable):
        code, _, err = run_main(train.main, ["--resume", str(resumable)])
    assert code == 2 and err.count("\n") == 1 and f"--resume {resumable} is read-only" in err, err
    assert snapshot(resumable) == before


@contextlib.contextmanager
def small_disk(path: Path, size: str):
    """A tmpfs of `size` at `path` (True), or a plain directory where mounting is not allowed (False)."""
    path.mkdir()
    if not _mount("-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)):
        yield False
        return
    try:
        yield True
    finally:
        subprocess.run(["umount", str(path)], check=True)


def test_disk_full_during_a_checkpoint_keeps_the_newest_complete_one_resumable(tiny_run, tmp_path, monkeypatch):
    """As root: a 2 MB tmpfs holding the run cut back before its last checkpoint, filled up to
    40 kB free, so that the resume trains its last update and then runs out of space in that
    update's checkpoint (orbax raises tensorstore's RESOURCE_EXHAUSTED, its threads print
    tracebacks). Where mounting is not allowed, orbax's save raises that error instead."""
    src, _ = tiny_run
    with small_disk(tmp_path / "disk", "2m") as mounted:
        run = cut_before_last_checkpoint(src, tmp_path / "disk" / "run")
        filler = tmp_path / "disk" / "filler"
        if mounted:
            free = os.statvfs(filler.parent)
            filler.write_bytes(bytes(free.f_bavail * free.f_frsize - 40 * 1024))
        else:
            import orbax.checkpoint as ocp

            def full(*args, **kwargs):
                raise ValueError("RESOURCE_EXHAUSTED: Failed to write 36758 bytes: [os_error_code='28']")

            monkeypatch.setattr(ocp.CheckpointManager, "save", full)
        code, _, err = run_main_fd(train.main, ["--resume", str(run)])
        assert code == 2 and err.count("\n") == 1, err
        assert "No space left on device" in err and f"--resume {run}" in err, err
        assert verified_step(run) == 2 and [p.name for p in (run / "checkpoints").iterdir()] == ["2"]
        assert not (run / "final.json").exists()
        filler.unlink(missing_ok=True)
        monkeypatch.undo()
        code, _, err = run_main(train.main, ["--resume", str(run)])
        assert code == 0, err
        assert (run / "metrics.csv").read_bytes() == (src / "metrics.csv").read_bytes()


def test_a_disk_with_no_byte_free_names_the_first_file_it_cannot_write(tmp_path):
    """As root: 0 bytes free. The run's lock file can be created but not hold its holder's note;
    that used to be the error, naming no file. The lock holds all the same; the first real write
    fails, named, and the new run directory is removed."""
    with small_disk(tmp_path / "disk", "1m") as mounted:
        if not mounted:
            pytest.skip("needs a tmpfs mount (root)")
        free = os.statvfs(tmp_path / "disk")
        (tmp_path / "disk" / "filler").write_bytes(bytes(free.f_bavail * free.f_frsize))
        out = tmp_path / "disk" / "run"
        code, _, err = run_main(train.main, [*TINY_ARGS, "--out", str(out)])
        assert code == 2 and err.count("\n") == 1, err
        assert f"cannot write {out / 'config.json'} (No space left on device)" in err
        assert not out.exists()


def test_bench_out_at_a_file_is_one_line_before_any_work(tmp_path, monkeypatch):
    from kuka_mjx.tools import bench

    monkeypatch.setattr(bench, "run", lambda *a, **k: pytest.fail("measured before --out was checked"))
    a_file = tmp_path / "file"
    a_file.write_text("x")
    (tmp_path / "old" / "bench.json").mkdir(parents=True)
    cases = ((a_file, "is a file"), (a_file / "sub", "is under the file"), (tmp_path / "old", "is a directory"))
    for out, message in cases:
        code, _, err = run_main(bench.main, ["--out", str(out)])
        assert code == 2 and err.count("\n") == 1 and message in err, err
    assert a_file.read_text() == "x"


@pytest.mark.parametrize("size", ["0x0", "0x360", "480x0", "-1x5", "4097x10", "\u0665x\u0665", "480x360x1"])
def test_rollout_frame_size_is_a_usage_error(exported_run, tmp_path, size):
    from kuka_mjx.deploy import rollout

    argv = [str(exported_run.path), "--size", size, "--video", str(tmp_path / "v.mp4")]
    code, _, err = run_main(rollout.main, argv)
    assert code == 2 and err.count("\n") == 1 and "argument --size" in err, err
    assert "OpenGL" not in err and "OSMesa" not in err
    assert list(tmp_path.iterdir()) == []


def test_export_never_replaces_a_file_without_force(exported_run, tmp_path):
    from kuka_mjx.deploy import export

    target = tmp_path / "config.json"
    target.write_text("mine")
    code, _, err = run_main(export.main, [str(exported_run.path), "--onnx", str(target)])
    assert code == 2 and err.count("\n") == 1 and "already exists" in err, err
    assert target.read_text() == "mine"
    assert run_main(export.main, [str(exported_run.path), "--onnx", str(target), "--force"])[0] == 0
    assert target.read_bytes() != b"mine" and not list(tmp_path.glob("*.tmp"))


def test_a_failed_write_in_training_is_one_line_for_train_and_sweeps(tmp_path, monkeypatch):
    """An OSError out of training (EIO, ENOSPC outside a checkpoint) used to be a traceback."""

    def failing(configs, run_dirs, **kwargs):
        Path(run_dirs[0]).mkdir(parents=True, exist_ok=True)
        (Path(run_dirs[0]) / "config.json").write_text("{}")  # what a first write left
        raise OSError(errno.EIO, "Input/output error", str(Path(run_dirs[0]) / "metrics.csv"))

    monkeypatch.setattr(loop, "train_runs", failing)
    run = tmp_path / "run"
    code, _, err = run_main(train.main, [*TINY_ARGS, "--out", str(run)])
    assert code == 2 and err.count("\n") == 1, err
    assert f"cannot write {run / 'metrics.csv'} (Input/output error); nothing to resume" in err, err
    assert not run.exists()  # nothing of it can be resumed: removed, as after an early Ctrl-C
    code, _, err = run_main(sweep.main, _sweep_args(tmp_path / "results"))
    assert code == 2 and err.count("\n") == 1 and "(Input/output error); fix it and rerun" in err, err


# -- 7 (issue 23): a sweep holds its runs' locks for their whole life ----------------------

# sweeps.run in a second process, its training replaced by a stand-in that puts a resumable
# run's files ($KUKA_TEST_SRC, if set) into each run directory, says so and waits: everything
# before it (locking, checking, clearing) is the real sweep's.
SLOW_SWEEP = """
import os, shutil, sys, time
from pathlib import Path
from kuka_mjx.runs import loop

def training(configs, run_dirs, **kwargs):
    src = os.environ.get("KUKA_TEST_SRC")
    for d in run_dirs:
        if src:
            shutil.copytree(src, d, dirs_exist_ok=True, ignore=shutil.ignore_patterns(".lock"))
        else:
            (Path(d) / "config.json").write_text("{}")
    print("training", flush=True)
    time.sleep(120)

loop.train_runs = training
from kuka_mjx.study import sweep
sys.exit(sweep.main(sys.argv[1:]))
"""


@contextlib.contextmanager
def sweep_training_in_another_process(argv: list[str], src: Path | None = None):
    env = {**os.environ, **({"KUKA_TEST_SRC": str(src)} if src else {})}
    proc = subprocess.Popen([sys.executable, "-c", SLOW_SWEEP, *argv], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert proc.stdout is not None
        for line in proc.stdout:  # the sweep's own log lines come first
            if line.strip() == "training":
                break
        else:
            pytest.fail(f"the sweep never started training: {proc.communicate()}")
        yield proc.pid
    finally:
        proc.kill()
        proc.communicate()


def test_a_training_sweep_holds_its_lock_and_train_resume_is_refused(resumable, tmp_path):
    """The sweep used to delete its runs' lock files as it cleared them, keeping a lock on a
    deleted file: `train.py --resume` on a run the sweep trained was accepted."""
    out = tmp_path / "results"
    run = out / "IF2-s0"
    with sweep_training_in_another_process(_sweep_args(out), src=resumable) as pid:
        assert (run / rundir.LOCK_NAME).is_file() and (run / rundir.SWEEP_MARKER).is_file()
        before = snapshot(run)
        code, _, err = run_main(train.main, ["--resume", str(run)])
        assert code == 2 and err.count("\n") == 1 and f"in use by pid {pid}" in err, err
        assert snapshot(run) == before
        with pytest.raises(run_io.RunError, match=f"in use by pid {pid}"), rundir.lock_runs([run]):
            pass


def test_a_second_sweep_on_the_same_out_touches_nothing_of_a_running_one(tmp_path):
    """A second sweep used to clear the running one's "incomplete" run (deleting its
    config.json): it must see the lock before deciding anything, and exit 2 naming the holder."""
    out = tmp_path / "results"
    run = out / "IF2-s0"
    with sweep_training_in_another_process(_sweep_args(out)) as pid:
        before = snapshot(run)
        argv = [*_sweep_args(out)[:3], "0,1", *_sweep_args(out)[4:]]
        code, _, err = run_main(sweep.main, argv)
        assert code == 2 and err.count("\n") == 1 and f"in use by pid {pid}" in err, err
        assert snapshot(run) == before and (run / rundir.LOCK_NAME).is_file()
        assert sorted(p.name for p in out.iterdir()) == ["IF2-s0"]  # nothing created either


def test_remove_run_files_leaves_a_held_lock_file_alone(tmp_path):
    run = tmp_path / "run"
    with rundir.lock_runs([run]):
        (run / "config.json").write_text("{}")
        rundir.remove_run_files(run)
        assert [p.name for p in run.iterdir()] == [rundir.LOCK_NAME]
    with held_by_another_process(run) as pid:
        rundir.remove_run_files(run)
        assert [p.name for p in run.iterdir()] == [rundir.LOCK_NAME]
        with pytest.raises(run_io.RunError, match=f"in use by pid {pid}"), rundir.lock_runs([run]):
            pass
    rundir.remove_run_files(run)  # no one holds it: the directory goes, as before
    assert not run.exists()


class _InThreads(concurrent.futures.ThreadPoolExecutor):
    """The processes backend's pool, in threads: its groups then share this session's compiled program."""

    def __init__(self, workers: int, mp_context: object = None) -> None:
        super().__init__(workers)


def test_disk_full_under_the_processes_backend_leaves_a_run_the_same_command_reruns(tmp_path, monkeypatch):
    """As root: the results on a 2 MB tmpfs filled up to 100 kB free, so that the worker, which
    trains in the run's directory, runs out of space. (When the worker trained in a scratch
    directory, unpacking it deleted the run's marker and lock first: the rerun then refused the
    directory.) Where mounting is not allowed, exporting the policy raises ENOSPC instead."""
    from kuka_mjx.runs import loop

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", _InThreads)
    argv = [*_sweep_args(tmp_path / "disk" / "results"), "--backend", "processes", "--workers", "1"]
    run = tmp_path / "disk" / "results" / "IF2-s0"
    real_export = loop.export_policy
    with small_disk(tmp_path / "disk", "2m") as mounted:
        filler = tmp_path / "disk" / "filler"
        if mounted:
            free = os.statvfs(filler.parent)
            filler.write_bytes(bytes(free.f_bavail * free.f_frsize - 100 * 1024))
        else:

            def full(run_dir, *args, **kwargs):
                raise OSError(errno.ENOSPC, "No space left on device", str(run_dir / "policy" / "weights.npz"))

            monkeypatch.setattr(loop, "export_policy", full)
        code, _, err = run_main(sweep.main, argv)
        assert code == 1 and err.count("\n") == 1 and "1 of 1 worker(s) failed" in err, err  # a failed group
        assert "No space left on device" in err and str(run) in err, err  # names the file it failed on
        assert (run / rundir.SWEEP_MARKER).is_file() and not run_io.is_complete(run)
        filler.unlink(missing_ok=True)
        monkeypatch.setattr(loop, "export_policy", real_export)
        code, out, err = run_main(sweep.main, argv)
        assert code == 0, err
        # it goes on from its newest checkpoint, or starts again if the disk filled before the first
        assert "resuming IF2-s0 from" in out or "clearing incomplete run IF2-s0" in out, out
        assert run_io.is_complete(run) and (run / rundir.LOCK_NAME).is_file() and (run / rundir.SWEEP_MARKER).is_file()


# -- 8 (issue 23): every entry point honours Ctrl-C and SIGTERM --------------------------------


def test_an_interrupt_an_import_turned_into_an_error_is_still_exit_130_and_one_line(capsys):
    """Under load a Ctrl-C 6 s into evaluate landed in tensorstore's module init, which re-raises it
    as "ImportError: initialization failed" (caused by the KeyboardInterrupt): that was exit 1 and a
    traceback. Any error caused by the interrupt is the stop; an error of its own still propagates."""
    from kuka_mjx import stop

    def interrupted_import() -> int:
        stop.STOP.requested = signal.SIGINT
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as interrupt:
            raise ImportError("initialization failed") from interrupt

    assert stop.command("prog", interrupted_import) == stop.EXIT_INTERRUPTED
    assert capsys.readouterr().err == "prog: interrupted (Ctrl-C)\n"

    def broken_import() -> int:
        raise ImportError("no module named nothing")

    with pytest.raises(ImportError, match="nothing"):
        stop.command("prog", broken_import)


def _entry_argv(entry: str, run: Path, tmp: Path) -> list[str]:
    return {
        # 1,000 episodes (58 s here beside a training run), so a Ctrl-C at 6 s lands in the work: 20
        # episodes once ended within the 6 s, their program cached by an earlier test, JSON written
        "evaluate": ["-m", "kuka_mjx.evaluate", str(run), "--episodes", "1000", "--json", str(tmp / "e.json")],
        "sweeps.run": ["-m", "sweeps.run", *_sweep_args(tmp / "results")],
        "export": ["-m", "kuka_mjx.export", str(run), "--onnx", str(tmp / "p.onnx")],
        "rollout": ["-m", "kuka_mjx.rollout", str(run), "--episodes", "3", "--video", str(tmp / "v.mp4")],
    }[entry]


def _start(argv: list[str]) -> subprocess.Popen:
    """A command in a new process, returned once its signal handler is in place (or after 1 s,
    during the imports: a command that never installs one is signalled then)."""
    proc = subprocess.Popen([sys.executable, *argv], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    deadline = time.time() + 1
    while not _catches(proc.pid, signal.SIGTERM) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.01)
    return proc


@pytest.mark.parametrize(
    ("entry", "delay"),
    [("evaluate", 0.0), ("evaluate", 6.0), ("sweeps.run", 0.0), ("sweeps.run", 1.0), ("sweeps.run", 2.5),
     ("export", 0.0), ("rollout", 0.0)],
)  # fmt: skip
def test_ctrl_c_at_any_moment_is_exit_130_and_one_line(tiny_run, tmp_path, entry, delay):
    """A Ctrl-C during the imports used to be dropped in JAX's gc callback (the command ran on to
    exit 0, evaluate wrote its --json), a later one a KeyboardInterrupt traceback."""
    src, _ = tiny_run
    proc = _start(_entry_argv(entry, src, tmp_path))
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err and "Exception ignored" not in err, err
    assert not (tmp_path / "e.json").exists() and not (tmp_path / "p.onnx").exists()


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(stat.parent.name))
    return kids


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"  # a zombie has exited; only its parent's wait is missing


def test_sigterm_to_a_processes_sweep_stops_its_workers(tmp_path):
    """SIGTERM used to kill the parent (-15, no message) and leave its workers training on."""
    argv = ["-m", "sweeps.run", *_sweep_args(tmp_path / "results"), "--backend", "processes", "--workers", "2"]
    argv[argv.index("--seeds") + 1] = "0,1"  # two groups, one per worker
    proc = _start(argv)
    deadline = time.time() + 60
    while len(workers := [k for k in _children(proc.pid) if "spawn_main" in _cmdline(k)]) < 2:
        assert time.time() < deadline and proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    time.sleep(1.0)  # the workers are importing or training
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    deadline = time.time() + 30
    while any(_running(k) for k in workers) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(_running(k) for k in workers), [_cmdline(k) for k in workers if _running(k)]


ORPHAN = """
import os, subprocess, sys
child = subprocess.Popen([sys.executable, "-c", sys.argv[1], str(os.getpid())], stdout=subprocess.PIPE, text=True)
assert child.stdout.readline().strip() == "watching"
print(child.pid, flush=True)
os._exit(0)  # as a SIGKILL would: nothing stops the child
"""
WORKER = """
import sys, time
from kuka_mjx.study import backends
backends._exit_with(int(sys.argv[1]))
print("watching", flush=True)
time.sleep(120)
"""


def test_a_worker_exits_when_its_sweep_is_killed(tmp_path):
    """A worker trains in run directories whose locks its sweep holds: once the sweep is gone
    (SIGKILL: it cannot stop its workers), the worker must not train on unlocked."""
    parent = subprocess.run([sys.executable, "-c", ORPHAN, WORKER], cwd=ROOT, capture_output=True, text=True,
                            timeout=120)  # fmt: skip
    assert parent.returncode == 0, parent.stderr
    worker = int(parent.stdout.strip())
    deadline = time.time() + 10
    while _running(worker) and time.time() < deadline:
        time.sleep(0.1)
    assert not _running(worker), _cmdline(worker)


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ")
    except OSError:
        return ""


# -- 9 (issue 23): every file a command writes is replaced atomically, and named when it fails -----


def _fill(disk: Path, leave: int) -> None:
    free = os.statvfs(disk)
    (disk / "filler").write_bytes(bytes(max(0, free.f_bavail * free.f_frsize - leave)))


def _full_at(monkeypatch, cls: type, method: str) -> None:
    """Where mounting is not allowed: `cls.method` writes a few bytes of its file, then the disk is full."""

    def full(self, path, *args, **kwargs):
        Path(path).write_bytes(b"\x89PNG")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(cls, method, full)


def test_report_on_a_full_disk_is_one_line_naming_the_file_and_leaves_no_empty_figure(tiny_run, tmp_path,
                                                                                        monkeypatch):  # fmt: skip
    """A 62-line traceback and a 0-byte fig2_score.png, before."""
    from matplotlib.figure import Figure

    from kuka_mjx.study import report

    src, _ = tiny_run
    with small_disk(tmp_path / "disk", "4m") as mounted:
        results = tmp_path / "disk" / "results"
        shutil.copytree(src, results / "IF2-s0")
        if mounted:
            _fill(tmp_path / "disk", 40 * 1024)  # less than any figure
        else:
            _full_at(monkeypatch, Figure, "savefig")
        code, _, err = run_main(report.main, [str(results), "--reps", "100"])
        assert code == 2 and err.count("\n") == 1 and "No space left on device" in err, err
        assert f"cannot write {results}" in err and "Traceback" not in err, err
        written = [p for p in results.iterdir() if p.is_file()]
        assert all(p.stat().st_size > 0 for p in written), [(p.name, p.stat().st_size) for p in written]
        assert not list(results.glob("*.tmp")), list(results.iterdir())


def test_rollout_video_on_a_full_disk_is_one_line_and_leaves_no_empty_video(exported_run, tmp_path, monkeypatch):
    """A 34-line traceback and a 0-byte v.mp4, before."""
    from kuka_mjx.deploy import rollout

    with small_disk(tmp_path / "disk", "1m") as mounted:
        video = tmp_path / "disk" / "v.mp4"
        if mounted:
            _fill(tmp_path / "disk", 4 * 1024)
        else:
            import mediapy

            monkeypatch.setattr(mediapy, "write_video", lambda path, *a, **k: _full_at_once(path))
        argv = [str(exported_run.path), "--episodes", "1", "--max-steps", "20", "--video", str(video)]
        code, _, err = run_main_fd(rollout.main, argv)
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert f"cannot write --video {video}" in err and "Traceback" not in err, err
        assert not video.exists() and not list(video.parent.glob("*.tmp")), list(video.parent.iterdir())


def _full_at_once(path: Path) -> None:
    Path(path).write_bytes(b"")
    raise OSError(errno.ENOSPC, "No space left on device")


# -- 10 (issue 23): config.json records what produced the run --------------------------------------


def test_config_json_records_kuka_mjx_git_and_python_and_old_files_still_load(tiny_config, tmp_path):
    import importlib.metadata
    import json
    import platform

    from kuka_mjx.runs.config import config_from_json, config_to_json

    doc = config_to_json(tiny_config)
    v = doc["versions"]
    assert v["kuka_mjx"] == importlib.metadata.version("kuka_mjx") and v["python"] == platform.python_version()
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:  # this checkout: its commit, marked when files differ from it
        assert v["git_commit"] in (head.stdout.strip(), head.stdout.strip() + "-dirty"), v
    else:
        assert v["git_commit"] is None
    assert v["jax"] == importlib.metadata.version("jax")
    for versions in (v, None, {"jax": "0.4.1"}, {"future": {"nested": [1]}}):  # new, none (old files), others
        run = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
        run.mkdir()
        written = {"config": doc["config"], **({"versions": versions} if versions is not None else {})}
        (run / "config.json").write_text(json.dumps(written))
        assert config_from_json(run) == tiny_config


# -- 11 (issue 23): what a report or a render used to refuse --------------------------------------


def test_report_reads_a_results_directory_despite_an_incomplete_run_cut_off_mid_append(tiny_run, tmp_path):
    """One run killed mid-append (its last metrics.csv row half written) made sweeps.report
    refuse the whole directory, though it leaves incomplete runs out of the statistics."""
    import json

    from kuka_mjx.study import report

    src, _ = tiny_run
    results = tmp_path / "results"
    shutil.copytree(src, results / "IF2-s0")
    cut = cut_before_last_checkpoint(src, results / "IF2-s1")
    doc = json.loads((cut / "config.json").read_text())
    doc["config"]["seed"] = 1
    (cut / "config.json").write_text(json.dumps(doc))
    text = (cut / "metrics.csv").read_text()
    half = text[: text.rstrip("\n").rfind("\n") + 12]  # the last row cut off in its first fields
    (cut / "metrics.csv").write_text(half)
    runs = {r.name: r for r in report.load_runs(results)}
    assert runs["IF2-s0"].complete and not runs["IF2-s1"].complete
    assert len(runs["IF2-s1"].steps) == len(text.splitlines()) - 2  # the header and the cut-off row
    assert list(runs["IF2-s1"].steps) == list(runs["IF2-s0"].steps[:-1])
    (results / "IF2-s0" / "metrics.csv").write_text(half)  # a complete run's: still an error
    with pytest.raises(report.ReportError, match="IF2-s0"):
        report.load_runs(results)


def test_frames_larger_than_the_scenes_offscreen_buffer_are_rendered(tmp_path):
    """--size 1280x720 was refused ("exceeds the scene's 640x480") though 1-4096 px is documented."""
    from kuka_mjx.deploy.render import import_simulator, make_renderer

    _, mujoco_reach = import_simulator()
    env = mujoco_reach.MujocoReach()
    env.reset(0)
    renderer = make_renderer(env.model, 720, 1280)
    try:
        renderer.update_scene(env.data)
        frame = renderer.render()
    finally:
        renderer.close()
    assert frame.shape == (720, 1280, 3) and frame.std() > 0  # a drawn scene, not a blank buffer
