"""kuka_mjx.study.seeds: the many-seed summary a learning claim is reported with."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kuka_mjx.study import seeds, stats


def test_summary_brackets_the_mean_and_reports_the_worst_seed():
    s = np.array([1.0, 0.99, 1.0, 0.91, 1.0, 0.99, 0.98, 0.97, 1.0, 0.98])
    m = seeds.summary(s)
    assert m["ci_low"] < m["mean"] < m["ci_high"] <= 1.0
    assert m["min"] == 0.91 and m["mean"] == s.mean()
    assert m["iqm"] > m["mean"]  # the interquartile mean leaves the 0.91 outlier out


def test_identical_seeds_give_a_point_interval():
    m = seeds.summary(np.ones(5))  # no spread: the bootstrap's interval is the point
    assert m["ci_low"] == m["ci_high"] == m["mean"] == 1.0


def test_table_row_per_configuration(tmp_path):
    records = [{"run": f"r{i}", "all": {"success": x}} for i, x in enumerate((0.5, 1.0, 0.75))]
    path = tmp_path / "e.json"
    path.write_text(json.dumps(records))
    lines = seeds.table({"cfg": path}, "all").splitlines()
    assert len(lines) == 5 and lines[2].startswith("| cfg | 3 | 0.50 / 1.00 / 0.75 | **0.750** [")
    assert lines[2].endswith("| 0.50 |")
    assert lines[4] == f"Intervals: mean over seeds, {stats.MEAN.caption()}."  # the method, named under the table


def test_scenario_filter_and_difference_column(tmp_path, capsys):
    def evaluations(name: str, scenario_success: dict[str, list[float]]) -> str:
        records = []
        for scenario, values in scenario_success.items():
            for i, x in enumerate(values):
                run = tmp_path / name / f"{scenario}-s{i}"
                run.mkdir(parents=True)
                (run / "config.json").write_text(json.dumps({"config": {"scenario": scenario, "seed": i}}))
                records.append({"run": str(run), "perturbed": {"success": x}})
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(records))
        return f"{name}={path}"

    # A planted +0.4 on OV5 (5 seeds each), and other scenarios in the file that must be left out.
    plain = evaluations("plain", {"OV5": [0.40, 0.42, 0.38, 0.41, 0.39], "OF5": [0.9] * 5})
    method = evaluations("method", {"OV5": [0.80, 0.82, 0.78, 0.81, 0.79]})
    args = ["--group", "perturbed", "--scenario", "OV5", "--against", "plain", plain, method]
    assert seeds.main(args) == 0
    rows = capsys.readouterr().out.splitlines()
    assert rows[0].endswith("| − plain [95 % interval] |") and "| plain | 5 | 0.40 / 0.42" in rows[2]
    assert stats.DIFF.caption() in rows[-1]
    assert rows[2].endswith("| — |")
    assert "**+0.400 [" in rows[3]  # the planted effect, its interval excluding 0
    # A scenario in no file, and --against naming no NAME: one line each, exit 2.
    assert seeds.main(["--scenario", "IF5", plain]) == 2
    assert "no run of scenario IF5" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        seeds.main(["--against", "other", plain])
    assert e.value.code == 2


def test_a_group_the_runs_lack_is_one_line_naming_it(tmp_path, capsys):
    path = tmp_path / "e.json"
    path.write_text(json.dumps([{"run": "base-s0", "all": {"success": 1.0}, "clean": {"success": 1.0}}]))
    assert seeds.main(["--group", "perturbed", f"base={path}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "1 run(s) have no perturbed group, the first base-s0" in err
