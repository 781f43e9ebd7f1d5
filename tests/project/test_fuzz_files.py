"""Issue 14: random corruptions of a finished run's files, then every command that reads a run.

Each case copies the tiny finished run (conftest.tiny_run), damages one or two of its files
(truncated, zeroed, bytes flipped, deleted, a JSON value or a CSV cell or an npz array of the
wrong type) and runs evaluate, rollout, export or `train.py --resume` on it in-process. It
asserts: exit 0 or 2, never a traceback, one line on stderr at exit 2, and the run directory
byte-identical afterwards (none of these writes it before its checks pass; `--resume` is
stopped at the point where it would start writing, see `_stop_before_writing`).
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import signal
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from kuka_mjx.deploy import export, rollout
from kuka_mjx.runs import evaluate, metrics, train
from tests.helpers import DEEP, cut_before_last_checkpoint, fuzz_settings, run_main_fd, snapshot

# Per command; README "Reliability" quotes the total (fixed cases; KUKA_FUZZ_EXAMPLES: fresh ones).
EXAMPLES = int(DEEP or 16)
CASE_SECONDS = 300  # the first evaluate compiles (~45 s on two busy cores); a case is ~1 s after


class Hung(BaseException):
    """A case ran past its time (a BaseException: no `except Exception` in the code under test hides it)."""


@contextlib.contextmanager
def watchdog(seconds: float) -> Iterator[None]:
    """Raise Hung in the main thread after `seconds` (a corrupt loop count once made a rollout run for ever)."""

    def fire(signum: int, frame: Any) -> None:
        raise Hung

    previous = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


class WouldWrite(BaseException):
    """Raised where `--resume` has passed every check and starts writing (no training in the fuzz)."""


def _stop_before_writing(self: Any, resume_steps: int | None) -> None:
    raise WouldWrite


# Values of another type than a JSON file's, a CSV cell's or an npz array's.
JSON_VALUES = [None, True, False, 0, -1, 1.5, 1e308, 10**30, "", "x", "IF2\n", [], [1, "a"], {}, {"a": None}]
CELLS = ["", "x", "nan", "inf", "-1", "1e400", "2.5", "\u0665", '"', "1,2"]
ARRAYS: list[Callable[[np.ndarray], np.ndarray]] = [
    lambda a: np.zeros(0),
    lambda a: np.zeros((2, 2, 2)),
    lambda a: np.array("x"),
    lambda a: np.array([1, 2], np.int8),
    lambda a: np.full(3, np.inf, np.float32),
    np.zeros_like,  # the right shape and type, all zeros (a zero normaliser std divides by zero)
    lambda a: a.astype(np.float64),
    lambda a: a.T,
]


def _json_paths(doc: Any, at: tuple = ()) -> list[tuple]:
    """Every position in a JSON document, the root included."""
    paths = [at]
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        paths += _json_paths(v, (*at, k))
    return paths


def _set(doc: Any, path: tuple, value: Any, delete: bool) -> Any:
    if not path:
        return value
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    if delete:
        del parent[path[-1]]
    else:
        parent[path[-1]] = value
    return doc


def corrupt(path: Path, how: tuple) -> None:
    """Apply one corruption (see `corruptions`) to `path`. `retype` puts a value of another type
    into a JSON file, a CSV cell or an npz array (`b` < 0: removes it instead); on a file it does
    not fit (a binary checkpoint file, an npz damaged already) it flips a byte."""
    op, a, b = how
    data = path.read_bytes()
    if op == "delete":
        path.unlink()
    elif op == "truncate":
        path.write_bytes(data[: int(len(data) * a)])
    elif op == "zero":
        start = int(len(data) * a)
        path.write_bytes(data[:start] + bytes(len(data[start : start + b])) + data[start + b :])
    elif op == "retype" and (new := _retyped(path, data, a, b)) is not None:
        path.write_bytes(new)
    elif data:  # "flip"
        i = int(len(data) * a) % len(data)
        path.write_bytes(data[:i] + bytes([data[i] ^ (b % 255 + 1)]) + data[i + 1 :])


def _retyped(path: Path, data: bytes, a: int, b: int) -> bytes | None:
    if path.suffix == ".json":
        try:
            doc = json.loads(data)
        except ValueError:
            return None
        paths = _json_paths(doc)
        at = paths[a % len(paths)]
        return json.dumps(_set(doc, at, JSON_VALUES[b % len(JSON_VALUES)], delete=b < 0 and bool(at))).encode()
    if path.suffix == ".csv":
        lines = data.decode(errors="replace").split("\n")
        cells = lines[a % len(lines)].split(",")
        if b < 0:
            del cells[abs(b) % len(cells)]
        else:
            cells[b % len(cells)] = CELLS[b % len(CELLS)]
        lines[a % len(lines)] = ",".join(cells)
        return "\n".join(lines).encode()
    if path.suffix == ".npz":
        try:
            with np.load(path) as f:
                arrays = {k: f[k] for k in f.files}
        except Exception:  # damaged by a first corruption already
            return None
        if not arrays:
            return None
        key = sorted(arrays)[a % len(arrays)]
        if b < 0:
            del arrays[key]
        else:
            arrays[key] = ARRAYS[b % len(ARRAYS)](arrays[key])
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        return buf.getvalue()
    return None


def corruptions(files: list[str]) -> st.SearchStrategy[list[tuple[str, tuple]]]:
    fraction = st.floats(0, 1, exclude_max=True)
    how = st.one_of(
        st.tuples(st.just("delete"), st.just(0), st.just(0)),
        st.tuples(st.just("truncate"), fraction, st.just(0)),
        st.tuples(st.just("zero"), fraction, st.integers(1, 4096)),
        st.tuples(st.just("flip"), fraction, st.integers(0, 254)),
        st.tuples(st.just("retype"), st.integers(0, 10**4), st.integers(-3, 100)),
    )
    return st.lists(st.tuples(st.sampled_from(files), how), min_size=1, max_size=2)


def _files(run: Path) -> list[str]:
    """The run's files: every top-level and policy file, each checkpoint digest, every checkpoint file."""
    names = [str(p.relative_to(run)) for p in sorted(run.rglob("*")) if p.is_file()]
    return [n for n in names if n.split("/")[0] not in ("tb", ".lock") and not n.endswith(".png")]


COMMANDS: dict[str, tuple[Callable, Callable[[Path, Path], list[str]]]] = {
    "evaluate": (evaluate.main, lambda run, tmp: [str(run), "--episodes", "1"]),
    "rollout": (rollout.main, lambda run, tmp: [str(run), "--episodes", "1", "--max-steps", "3"]),
    "export": (export.main, lambda run, tmp: [str(run), "--onnx", str(tmp / "policy.onnx")]),
    "resume": (train.main, lambda run, tmp: ["--resume", str(run)]),
}


@pytest.fixture(scope="module")
def pristine(tiny_run, tmp_path_factory) -> dict[str, Path]:
    """The finished run, and the same run cut back before its last checkpoint (something to resume)."""
    src, _ = tiny_run
    root = tmp_path_factory.mktemp("pristine")
    shutil.copytree(src, root / "finished")
    return {"finished": root / "finished", "resumable": cut_before_last_checkpoint(src, root / "resumable")}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_corrupt_run_files_exit_0_or_2_in_one_line_and_are_left_alone(command, pristine, tmp_path, monkeypatch):
    main, argv_of = COMMANDS[command]
    source = pristine["resumable" if command == "resume" else "finished"]
    monkeypatch.setattr(metrics.RunFiles, "start", _stop_before_writing)
    monkeypatch.chdir(tmp_path)  # MUJOCO_LOG.TXT and the like would land here
    codes: dict[int, int] = {}

    @fuzz_settings(EXAMPLES)
    @given(corruptions(_files(source)))
    def case(damage: list[tuple[str, tuple]]) -> None:
        work = tmp_path / "case"
        shutil.rmtree(work, ignore_errors=True)
        run = work / source.name
        shutil.copytree(source, run)
        for name, how in damage:
            if (run / name).is_file():
                corrupt(run / name, how)
        before = snapshot(run)
        try:
            with watchdog(CASE_SECONDS):
                code, _, err = run_main_fd(main, argv_of(run, work))
        except WouldWrite:
            code, err = 0, ""
        except Hung:
            pytest.fail(f"{command} still running after {CASE_SECONDS} s on {damage}")
        codes[code] = codes.get(code, 0) + 1
        assert code in (0, 2), (damage, code, err)
        assert "Traceback" not in err, (damage, err)
        if code == 2:
            assert err.count("\n") == 1, (damage, err)
        assert snapshot(run) == before, damage
        assert sorted(p.name for p in tmp_path.iterdir()) == ["case"], damage

    case()
    print(command, codes)
