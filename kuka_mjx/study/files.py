"""The files the study's commands write beside a sweep's run directories, named once.

`sweeps.report` writes REPORT.md and its figures and reads the re-evaluations `kuka_mjx.evaluate --json`
writes (evaluations.json, and initial.json with --initial); `sweeps.dose` writes dose.json (and
dose-unscored<N>.json for `evaluate --unscored N`), DOSE.md, its figures and, for `borrow`, borrowed.json.
A directory holding anything else besides run directories is not a sweep (study.plan.check_out_dir).
"""

from __future__ import annotations

import re

SWEEP_REPORT = "REPORT.md"  # sweeps.report
EVALUATIONS = "evaluations.json"  # kuka_mjx.evaluate --json output, optional
INITIAL = "initial.json"  # kuka_mjx.evaluate --initial --json output, optional (claim C11)
DOSE_FILE = "dose.json"
# `sweeps.dose evaluate --unscored N` (N != 1): the runs whose observation remembers the last episode,
# each scored reach after N unscored ones, in a file of their own (dose.json keeps the default, 1).
UNSCORED_FILE = "dose-unscored{}.json"
DOSE_REPORT = "DOSE.md"  # `sweeps.dose report` writes it beside dose.json
BORROWED_FILE = "borrowed.json"  # `sweeps.dose borrow`: which runs and rows came from which report

REPORT_FILES = re.compile(
    "^(?:"
    + "|".join(
        [re.escape(n) for n in (SWEEP_REPORT, EVALUATIONS, INITIAL, DOSE_FILE, DOSE_REPORT, BORROWED_FILE)]
        + [re.escape(UNSCORED_FILE).replace(re.escape("{}"), "[0-9]+"), r".*\.png"]
    )
    + ")$"
)
