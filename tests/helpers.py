"""Helpers shared by test modules (a test module never imports another)."""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

from hypothesis import HealthCheck, settings

from kuka_mjx.runs.rundir import LOCK_NAME

# The checkout's root and the suite's stored data, the same from a test module in any folder of tests/.
ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"

# (field, the wanted row, row index) -> None: the cell must be equal; else (rel, abs): |got - want|
# may be max(rel * |want|, abs), as pytest.approx. Two nans are equal (a group without robots).
Tolerance = Callable[[str, dict[str, str], int], "tuple[float, float] | None"]


def read_csv(text: str) -> tuple[list[str], list[dict[str, str]]]:
    reader = csv.DictReader(io.StringIO(text))
    return list(reader.fieldnames or []), list(reader)


def metric_differences(got: str, want: str, tolerance: Tolerance, fields: Sequence[str] | None = None) -> list[str]:
    """Every cell of metrics.csv text `got` that differs from `want` beyond `tolerance`, as readable
    lines (empty: the same run within it). `fields`: the columns compared (default: want's header)."""
    got_header, got_rows = read_csv(got)
    want_header, want_rows = read_csv(want)
    if fields is None and got_header != want_header:
        return [f"header {got_header} != {want_header}"]
    if len(got_rows) != len(want_rows):
        return [f"{len(got_rows)} rows != {len(want_rows)}"]
    out = []
    for i, (g, w) in enumerate(zip(got_rows, want_rows)):
        for field in want_header if fields is None else fields:
            a, b = float(g[field]), float(w[field])
            tol = tolerance(field, w, i)
            if math.isnan(a) or math.isnan(b):
                ok = math.isnan(a) and math.isnan(b)
            else:
                ok = a == b if tol is None else abs(a - b) <= max(tol[0] * abs(b), tol[1])
            if not ok:
                out.append(f"row {i} {field}: {g[field]} != stored {w[field]}")
    return out


def tensorboard_scalars(run: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar in a run's TensorBoard events, by tag, as (step, value) in file order (records:
    u64 length, u32 crc, data, u32 crc)."""
    from tensorboardX.proto import event_pb2

    scalars: dict[str, list[tuple[int, float]]] = {}
    for f in sorted((run / "tb").rglob("events.*")):
        data, i = f.read_bytes(), 0
        while i < len(data):
            n = int.from_bytes(data[i : i + 8], "little")
            event = event_pb2.Event.FromString(data[i + 12 : i + 12 + n])
            for v in event.summary.value:
                scalars.setdefault(v.tag, []).append((int(event.step), v.simple_value))
            i += 16 + n
    return scalars


def run_main(main, argv: list[str]) -> tuple[int, str, str]:
    """A CLI's main in-process: (exit code, stdout, stderr); argparse errors exit through SystemExit."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 0 if e.code is None else 2
    return code, out.getvalue(), err.getvalue()


def run_main_fd(main, argv: list[str]) -> tuple[int, str, str]:
    """run_main, with what reaches file descriptor 2 directly (a library's logging handler or
    C++ thread holds the real stderr) added to stderr: the one-line promise is about all of it."""
    with tempfile.TemporaryFile() as f:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(f.fileno(), 2)
        try:
            code, out, err = run_main(main, argv)
        finally:
            sys.__stderr__.flush()
            os.dup2(saved, 2)
            os.close(saved)
        f.seek(0)
        return code, out, f.read().decode(errors="replace") + err


def snapshot(path: Path) -> dict[str, bytes]:
    """Every file's bytes, but the lock file's: each process that takes the lock writes its pid there."""
    files = (p for p in sorted(path.rglob("*")) if p.is_file() and p.name != LOCK_NAME)
    return {str(p.relative_to(path)): p.read_bytes() for p in files}


def cut_before_last_checkpoint(src: Path, run: Path) -> Path:
    """A copy of the finished run `src` at `run`, as the `resumable` fixture describes."""
    shutil.copytree(src, run)
    last = max(int(d.name) for d in (run / "checkpoints").iterdir() if d.name.isdigit())
    shutil.rmtree(run / "checkpoints" / str(last))
    (run / "checkpoint_digests" / f"{last}.json").unlink()
    for name in ("final.json", "curves.png"):
        (run / name).unlink()
    shutil.rmtree(run / "policy")
    return run


# Per command; README "Reliability" quotes the total. The suite's cases are the same every run
# (CI must not pass or fail by draw); KUKA_FUZZ_EXAMPLES=2000 draws that many fresh ones.
DEEP = os.environ.get("KUKA_FUZZ_EXAMPLES")
EXAMPLES = int(DEEP or 60)


def fuzz_settings(examples: int) -> settings:
    """Hypothesis settings of every fuzz test: `examples` fixed cases, or fresh ones in deep mode."""
    return settings(
        max_examples=examples,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        database=None,
        derandomize=DEEP is None,
    )
