"""Helpers shared by test modules (a test module never imports another)."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Sequence
from pathlib import Path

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
