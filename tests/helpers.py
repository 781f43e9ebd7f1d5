"""Helpers shared by test modules (a test module never imports another)."""

from __future__ import annotations

from pathlib import Path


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
