"""Claims as data (study/claims.py): a user's claim, registered or from a claims file, is decided by
the same rules and appears in the report with its rule's words; bad claims files are one line, exit 2."""

from __future__ import annotations

import json

import pytest

from kuka_mjx.study import claims, report
from tests.synthetic import REPS, write_study


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = tmp_path_factory.mktemp("small")
    write_study(root, {"base": (0.96, 0.02, 0.0), "OF5": (0.5, 0.05, 0.0)})
    return root


def test_a_registered_claim_appears_in_the_report_with_its_rule(small):
    mine = claims.Claim("U1", "OF5 hurts more than base.", (claims.PartSpec("hurts_more", ("OF5",), ("base",)),))
    claims.register(mine)
    try:
        text = report.render(small, REPS, figures=False)
        with pytest.raises(ValueError, match="exists already"):
            claims.register(mine)
    finally:
        claims.unregister("U1")
    row = next(line for line in text.splitlines() if line.startswith("| U1 |"))
    assert "OF5 below base" in row and "final success -0.4" in row and "| **reproduced** |" in row
    assert claims.RULES["hurts_more"].text in text  # the verdict rule names the rule the claim uses
    assert "| U1 |" not in report.render(small, REPS, figures=False)  # unregistered: gone


def test_a_claims_file_adds_claims_through_the_cli(small, tmp_path, capsys):
    entries = [{"id": "U2", "statement": "OF5's perturbed robots do not converge.",
                "parts": [{"rule": "not_converges", "a": ["OF5"], "group": "perturbed"}]}]  # fmt: skip
    path = tmp_path / "claims.json"
    path.write_text(json.dumps(entries))
    assert report.main([str(small), "--reps", str(REPS), "--claims", str(path)]) == 0
    text = (small / "REPORT.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| U2 |"))
    assert "OF5 (perturbed) does not converge" in row and "0/10 seeds converge" in row
    assert "| C1 |" in text  # the paper's claims stay


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("not json", "not a readable JSON claims file"),
        ('{"id": "U3"}', "expected a list of claims"),
        ('[{"id": "U3", "statement": "s", "parts": [{"rule": "faster", "a": ["OF5"]}]}]', "unknown rule 'faster'"),
        ('[{"id": "U3", "statement": "s", "parts": [{"rule": "hurts_more", "a": ["OF5"]}]}]', "b is missing"),
        ('[{"id": "C1", "statement": "s", "parts": [{"rule": "converges", "a": ["OF5"]}]}]', "claim id repeats"),
        ('[{"id": "U3", "statement": "s", "parts": [{"rule": "converges", "a": ["OF5"], "group": "x"}]}]',
         "unknown group 'x'"),
    ],
)  # fmt: skip
def test_bad_claims_files_are_one_line_and_exit_2(small, tmp_path, capsys, content, message):
    path = tmp_path / "claims.json"
    path.write_text(content)
    with pytest.raises(SystemExit) as e:
        report.main([str(small), "--claims", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and message in err[-1] and len([x for x in err if "error" in x]) == 1
