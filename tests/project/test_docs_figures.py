"""The prose quotes the reports: every `value [low, high]` in README.md and in docs/ is a figure some
committed report prints (a command's output: sweeps.report, sweeps.dose, sweeps.transfer,
sweeps.seeds), so a sentence cannot carry a number (or a sign) that no computation produced. Text
only: no float is recomputed here."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# A report is a file some command renders (DOSE.md, REPORT.md, SEEDS.md, TRANSFER.md, BUDGETS.md:
# an upper-case name); prose is README.md and every other Markdown file under docs/.
REPORTS = sorted(p for p in (ROOT / "docs").rglob("*.md") if p.stem.isupper() and p.stem != "README")
PROSE = [ROOT / "README.md"] + sorted(p for p in (ROOT / "docs").rglob("*.md") if p not in REPORTS)
NUMBER = r"[−+-]?\d+\.\d+"
INTERVAL = re.compile(rf"({NUMBER}) \[({NUMBER}), ({NUMBER})\]")


def _figures(text: str) -> set[tuple[str, ...]]:
    """Each interval as its three numbers, signed the same way whether printed with − or - and
    with or without a +."""
    flat = re.sub(r"\s+", " ", text)
    return {tuple(n.replace("−", "-").lstrip("+") for n in m.groups()) for m in INTERVAL.finditer(flat)}


def test_the_reports_and_the_prose_are_found():
    names = {p.relative_to(ROOT).as_posix() for p in REPORTS}
    assert {"docs/SEEDS.md", "docs/dose/4m/DOSE.md", "docs/study/REPORT.md", "docs/kinds/transfer/TRANSFER.md"} <= names
    quoted = {p.relative_to(ROOT).as_posix(): len(_figures(p.read_text())) for p in PROSE}
    # the pattern finds the intervals the long pages quote (a broken pattern would find none)
    assert quoted["README.md"] > 10 and quoted["docs/results.md"] > 50 and quoted["docs/dose/README.md"] > 100


def test_every_interval_the_prose_quotes_is_in_a_report():
    printed = set().union(*(_figures(p.read_text()) for p in REPORTS))
    for page in PROSE:
        missing = sorted(" ".join(q) for q in _figures(page.read_text()) - printed)
        assert not missing, f"{page.relative_to(ROOT)} quotes intervals no report prints: {missing}"
