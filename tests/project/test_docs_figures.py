"""The dose study's prose quotes its reports: every `value [low, high]` in docs/dose/README.md and in
README's dose paragraph is a figure some committed report prints, so a sentence cannot carry a
number (or a sign) that no computation produced. Text only: no float is recomputed here."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# The reports the dose prose quotes: the 4M study, its per-robot-offsets runs, the 2M OF grid, its
# budget check, and the transfer matrix it reads its magnitude ranges from.
REPORTS = (
    "docs/dose/4m/DOSE.md",
    "docs/dose/4m-signs/DOSE.md",
    "docs/dose/DOSE.md",
    "docs/dose/BUDGETS.md",
    "docs/kinds/transfer/TRANSFER.md",
)
NUMBER = r"[−+-]?\d+\.\d+"
INTERVAL = re.compile(rf"({NUMBER}) \[({NUMBER}), ({NUMBER})\]")
README_START, README_END = "<!-- dose figures", "<!-- /dose figures -->"


def _figures(text: str) -> set[tuple[str, ...]]:
    """Each interval as its three numbers, signed the same way whether printed with − or - and
    with or without a +."""
    flat = re.sub(r"\s+", " ", text)
    return {tuple(n.replace("−", "-").lstrip("+") for n in m.groups()) for m in INTERVAL.finditer(flat)}


def _readme_dose_paragraph() -> str:
    text = (ROOT / "README.md").read_text()
    assert README_START in text and README_END in text, "README lost its dose-figures markers"
    return text[text.index(README_START) : text.index(README_END)]


def test_every_interval_the_dose_prose_quotes_is_in_a_report():
    printed = set().union(*(_figures((ROOT / p).read_text()) for p in REPORTS))
    for name, text in (("docs/dose/README.md", (ROOT / "docs/dose/README.md").read_text()),
                       ("README.md", _readme_dose_paragraph())):  # fmt: skip
        quoted = _figures(text)
        assert len(quoted) > 10, f"{name}: the pattern found too few intervals to mean anything"
        missing = sorted(" ".join(q) for q in quoted - printed)
        assert not missing, f"{name} quotes intervals no report prints: {missing}"
