"""The prose quotes the reports: every `value [low, high]` in README.md and in docs/ is a figure some
committed report prints (a command's output: sweeps.report, sweeps.dose, sweeps.transfer,
sweeps.seeds), so a sentence cannot carry a number (or a sign) that no computation produced. Text
only: no float is recomputed here."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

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


VERDICTS = ("not reproduced", "reproduced", "partly", "undecided", "not tested")  # "not reproduced" first
CLAIM_ROW = re.compile(r"^\| (C\d+) \|.*\| \*\*([a-z ]+)\*\* \| [a-z ]+ \| [a-z ]+ \|$", re.M)


def _report_verdicts(report: str) -> dict[str, str]:
    """Each claim's verdict after BH, from a study report's claims table (its bold column)."""
    text = (ROOT / report).read_text()
    return dict(CLAIM_ROW.findall(text[text.index("## Claims") :]))


def _listed_verdicts(sentence: str) -> dict[str, str]:
    """'C1, C2 and C10 reproduced; C4 and C5 partly; ...' as {claim: verdict}."""
    out = {}
    for part in sentence.split(";"):
        verdict = next(v for v in VERDICTS if part.rstrip(" .").endswith(v))
        out |= dict.fromkeys(re.findall(r"C\d+", part), verdict)
    return out


# (page, the words that open its list of verdicts, the report the list is from)
VERDICT_LISTS = (
    ("README.md", "Verdicts (BH):", "docs/study/REPORT.md"),
    ("docs/results.md", "Verdicts there (BH):", "docs/study-code/REPORT.md"),
    ("docs/study-code/README.md", "The report's verdicts on this set (after BH):", "docs/study-code/REPORT.md"),
)


@pytest.mark.parametrize("page, opening, report", VERDICT_LISTS)
def test_the_verdicts_a_page_lists_are_its_reports(page, opening, report):
    flat = re.sub(r"\s+", " ", (ROOT / page).read_text())
    start = flat.index(opening) + len(opening)
    sentence = flat[start : flat.index("undecided", start) + len("undecided")]
    listed, reported = _listed_verdicts(sentence), _report_verdicts(report)
    assert len(reported) == 13, f"{report}: the claims table was not found"
    assert listed == reported, f"{page} lists other verdicts than {report}"


def test_the_results_pages_verdict_table_is_the_studys():
    # docs/results.md's table of docs/study's verdicts: one row per verdict, its claims first in each item
    text = (ROOT / "docs/results.md").read_text()
    rows = re.findall(r"^\| (reproduced|partly|not reproduced|undecided) \| (.*) \|$", text, re.M)
    listed = {c: v for v, items in rows for c in re.findall(r"(?:^|; )(C\d+)\b", items)}
    assert listed == _report_verdicts("docs/study/REPORT.md")


# A p-value the prose quotes: "p 0.012", "p against −0.05 is 0.028", "BH 0.29", "Holm p 0.035".
P_VALUE = re.compile(r"\b(?:p|BH|Holm|Holm p) (?:against \S+ )?(?:is |of )?(\d+(?:\.\d+)?(?:e-\d+)?)\b")
REPORT_NUMBER = re.compile(r"(?<![\d.])\d+(?:\.\d+)?(?:e-\d+)?")


def test_every_p_value_the_prose_quotes_is_a_number_a_report_prints():
    # Looser than the intervals' test (a p-value is not tied to its row here), but a p-value
    # typed, rounded differently or left over from an earlier rendering is caught.
    printed = set().union(*(REPORT_NUMBER.findall(p.read_text()) for p in REPORTS))
    for page in PROSE:
        flat = re.sub(r"\s+", " ", page.read_text())
        missing = sorted({m.group(1) for m in P_VALUE.finditer(flat)} - printed)
        assert not missing, f"{page.relative_to(ROOT)} quotes p-values no report prints: {missing}"
