"""kuka_mjx.study.seeds: the many-seed summary a learning claim is reported with."""

from __future__ import annotations

import json

import numpy as np

from kuka_mjx.study import seeds


def test_summary_brackets_the_mean_and_reports_the_worst_seed():
    s = np.array([1.0, 0.99, 1.0, 0.91, 1.0, 0.99, 0.98, 0.97, 1.0, 0.98])
    m = seeds.summary(s)
    assert m["ci_low"] < m["mean"] < m["ci_high"] <= 1.0
    assert m["min"] == 0.91 and m["mean"] == s.mean()
    assert m["iqm"] > m["mean"]  # the interquartile mean leaves the 0.91 outlier out


def test_identical_seeds_give_a_point_interval():
    m = seeds.summary(np.ones(5))  # BCa is undefined without spread
    assert m["ci_low"] == m["ci_high"] == m["mean"] == 1.0


def test_table_row_per_configuration(tmp_path):
    records = [{"run": f"r{i}", "all": {"success": x}} for i, x in enumerate((0.5, 1.0, 0.75))]
    path = tmp_path / "e.json"
    path.write_text(json.dumps(records))
    lines = seeds.table({"cfg": path}, "all").splitlines()
    assert len(lines) == 3 and lines[2].startswith("| cfg | 3 | 0.50 / 1.00 / 0.75 | **0.750** [")
    assert lines[2].endswith("| 0.50 |")
