"""study/dose.py on synthetic evaluations with a known answer: the breaking magnitude's crossing,
its interval, the tables and phase maps; a real grid's evaluation is in tests/study/test_sweeps.py."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from kuka_mjx import runs as run_io
from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.study import dose, dose_breaking, dose_compare, dose_eval, dose_grid, plan, stats

MAGS = (0.001, 0.002, 0.004, 0.008)


def test_crossing_interpolates_in_log_magnitude():
    mags = np.array([1.0, 2.0, 4.0])
    # -0.03 at 2, -0.09 at 4: -0.05 is a third of the way in log magnitude, at 2 * 2 ** (1/3)
    assert dose.crossing(mags, np.array([0.0, -0.03, -0.09])) == pytest.approx(2 * 2 ** (1 / 3))
    assert dose.crossing(mags, np.array([0.0, -0.01, -0.02])) == math.inf  # never broken on the grid
    assert dose.crossing(mags, np.array([-0.2, -0.3, -0.4])) == -math.inf  # broken at the first


def test_a_curve_that_comes_back_says_where():
    """A breaking magnitude is the first crossing; a mean curve back within 0.05 of base at a larger
    grid magnitude is named with it, so that a dip is not read as a break for good."""
    mags = np.array([1.0, 2.0, 4.0, 8.0])
    assert dose_breaking.back_above(mags, np.array([0.0, -0.2, -0.01, -0.3])) == 4.0  # the first back
    assert math.isnan(dose_breaking.back_above(mags, np.array([0.0, -0.2, -0.1, -0.3])))  # stays broken
    assert math.isnan(dose_breaking.back_above(mags, np.array([0.0, -0.01, 0.0, -0.02])))  # never broken
    dip = dose_breaking.Breaking(1.5, 1.2, 2.0, 5, (1.0, 8.0), back=4.0)
    assert dip.text("m") == "1.5 m [1.2, 2]; mean back above at 4 m"
    assert dataclasses.replace(dip, back=math.nan).text("m") == "1.5 m [1.2, 2]"


def _write(root, success_by_run: dict[str, tuple[float, float]], robots: int = 30) -> None:
    """Run directories (config.json, final.json) and a dose.json of the given (clean, perturbed) success."""
    rows = []
    for name, (clean, perturbed) in success_by_run.items():
        run = root / name
        run.mkdir(parents=True)
        scenario = name.rsplit("-s", 1)[0].split("-m")[0]
        scenario = "base" if scenario.endswith("-clean-alone") else scenario  # base15-clean-alone-s0
        config = TrainConfig(scenario=scenario, robots=robots)
        (run / "config.json").write_text(json.dumps(run_io.config_to_json(config)))
        (run / "final.json").write_text("{}")
        row = {"run": name, "env_steps": 2_000_000, "episodes_per_robot": 20, "seed": 1000}
        row |= {g: {"episodes": 600, "success": p, "score": 0.0, "length": 1.0} for g, p in
                (("clean", clean), ("perturbed", perturbed))}  # fmt: skip
        rows.append(row)
    (root / dose.DOSE_FILE).write_text(json.dumps(rows))


def _grid(rng: np.random.Generator, seeds: int = 8) -> dict[str, tuple[float, float]]:
    """Base at 0.97; OF5's perturbed group falls by 0.00, 0.02, 0.10, 0.40 along MAGS (breaking between
    the 2nd and 3rd magnitude); its clean group never falls; seed noise sd 0.01."""
    runs = {f"base-s{k}": (0.97 + rng.normal(0, 0.01), math.nan) for k in range(seeds)}
    for m, fall in zip(MAGS, (0.0, 0.02, 0.10, 0.40)):
        for k in range(seeds):
            runs[f"OF5-m{m:g}-s{k}"] = (0.97 + rng.normal(0, 0.01), 0.97 - fall + rng.normal(0, 0.01))
    return runs


def test_breaking_magnitude_is_found_where_planted_with_an_interval_around_it(tmp_path):
    _write(tmp_path, _grid(np.random.default_rng(0)))
    base, found = dose.cells(tmp_path)
    assert len(base) == 8 and [c.magnitude for c in found] == list(MAGS)
    broken = dose.breaking(found, "perturbed", base, reps=500)
    planted = math.exp(math.log(0.002) + (0.03 / 0.08) * math.log(2))  # -0.05 is 3/8 of the way from -0.02 to -0.10
    assert broken.value == pytest.approx(planted, rel=0.1)
    assert 0.002 < broken.low <= broken.value <= broken.high < 0.004
    assert dose.breaking(found, "clean", base, reps=500).value == math.inf  # the clean group never breaks
    assert "> 0.008" in dose.breaking(found, "clean", base, reps=500).text("m")


def test_report_tables_every_group_and_draws_the_phase_map(tmp_path):
    _write(tmp_path, _grid(np.random.default_rng(1)))
    text = dose.render(tmp_path, reps=500)
    assert "| 5 | perturbed | " in text and "| 5 | clean | " in text and "seed-paired" in text
    assert dose.stats.CROSSING.caption() in text and dose.stats.MEAN.caption() in text
    assert (tmp_path / "dose_OF.png").stat().st_size > 1000 and "(dose_OF.png)" in text


def test_a_group_without_robots_is_left_out(tmp_path):
    """OF30 has no clean robot in training: no clean row, and its clean success is not read."""
    runs = {f"base-s{k}": (0.97, math.nan) for k in range(3)}
    runs |= {f"OF30-m{m:g}-s{k}": (0.5, 0.9) for m in MAGS[:2] for k in range(3)}
    _write(tmp_path, runs)
    _, found = dose.cells(tmp_path)
    assert all(np.isnan(c.success["clean"]).all() for c in found)
    text = dose.render(tmp_path, reps=200, figures=False)
    assert "| 30 | perturbed |" in text and "| 30 | clean |" not in text


def test_the_report_says_which_runs_give_each_robot_its_own_offsets(tmp_path):
    runs = {f"base-s{k}": (0.97, math.nan) for k in range(3)} | {f"BF5-m0.005-s{k}": (0.9, 0.5) for k in range(3)}
    _write(tmp_path, runs)
    assert "Per-robot offsets" not in dose.render(tmp_path, reps=200, figures=False)  # the paper's: all alike
    for k in range(3):
        path = tmp_path / f"BF5-m0.005-s{k}" / "config.json"
        own = TrainConfig(scenario="BF5", robots=30, offsets="per-robot")
        path.write_text(json.dumps(run_io.config_to_json(own)))
    assert "Per-robot offsets in 3 of the 6 runs" in dose.render(tmp_path, reps=200, figures=False)


def test_the_report_says_which_grid_runs_observe_more_than_the_papers_values(tmp_path):
    runs = {f"base-s{k}": (0.97, math.nan) for k in range(3)} | {f"EF30-m0.1-s{k}": (0.5, 0.3) for k in range(3)}
    _write(tmp_path, runs)
    assert "Observation other" not in dose.render(tmp_path, reps=200, figures=False)
    for k in range(2):
        path = tmp_path / f"EF30-m0.1-s{k}" / "config.json"
        seen = TrainConfig.of(scenario="EF30", robots=30, seed=k, observation="calibration")
        path.write_text(json.dumps(run_io.config_to_json(seen)))
    text = dose.render(tmp_path, reps=200, figures=False)
    assert "Observation other than the paper's in 2 of the 6 grid runs: `calibration` in 2 (EF30-m0.1)" in text


def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys):
    for argv, message in ((["report", str(tmp_path / "nope")], "not a directory"),
                          (["report", str(tmp_path)], "no grid run"),
                          (["evaluate", str(tmp_path), "--episodes", "0"], "--episodes")):  # fmt: skip
        with pytest.raises(SystemExit) as e:
            dose.main(argv)
        err = capsys.readouterr().err
        assert e.value.code == 2 and message in err and err.count("\n") == 1, err


def test_the_scripted_limit_is_a_row_of_its_kinds_table(tmp_path):
    _write(tmp_path, _grid(np.random.default_rng(2)))
    rows = json.loads((tmp_path / dose.DOSE_FILE).read_text())
    rows.append({"run": "limit-OF-m0.008", "env_steps": 0, "episodes_per_robot": 20, "seed": 1000,
                 "perturbed": {"episodes": 600, "success": 0.5, "score": 0.0, "length": 1.0}})  # fmt: skip
    (tmp_path / dose.DOSE_FILE).write_text(json.dumps(rows))
    assert dose.limits(tmp_path) == {("OF", 0.008): (0.5, 600)}
    line = next(x for x in dose.render(tmp_path, reps=200, figures=False).splitlines() if "scripted limit" in x)
    assert line.endswith("0.50 [0.46, 0.54] (600 ep.) | — |"), line


def test_controls_are_their_own_cells_and_a_table_beside_the_shared_policy(tmp_path):
    """Control runs (`-alone`, `-independent` before the seed) never pool with the shared run they
    control, stay out of the phase map, and fill the controls table with the all-perturbed cell."""
    runs = _grid(np.random.default_rng(3), seeds=4)
    m = MAGS[2]
    runs |= {f"OF5-m{m:g}-alone-s{k}": (math.nan, 0.80) for k in range(4)}
    runs |= {f"OF5-m{m:g}-independent-s{k}": (0.30, 0.20) for k in range(4)}
    runs |= {f"OF30-m{m:g}-s{k}": (math.nan, 0.75) for k in range(4)}
    _write(tmp_path, runs)
    _, found = dose.cells(tmp_path)
    by = {(c.count, c.magnitude, c.control): c for c in found}
    assert np.allclose(by[(5, m, "alone")].success["perturbed"], 0.80)
    assert np.allclose(by[(5, m, "independent")].success["clean"], 0.30)
    assert not np.allclose(by[(5, m, None)].success["perturbed"], 0.80)  # the shared cell is the grid's own
    text = dose.render(tmp_path, reps=200, figures=False)
    table = text[text.index("## Controls") :]
    assert "| shared | alone | independent | all perturbed | limit |" in table
    row = next(x for x in table.splitlines() if x.startswith(f"| OF5 at {m:g} m | perturbed |"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert cells[3].startswith("0.80 [0.80, 0.80] (4)") and cells[4].startswith("0.20")
    assert cells[5].startswith("0.75")  # the all-perturbed cell: OF30 at the same magnitude
    assert dose.parse_run(f"OF5-m{m:g}-alone-total-s3") == dose.GridRun("OF", 5, m, "alone-total", 3)
    assert dose.parse_run("base-independent-s0").control == "independent" and dose.parse_run("IV25-s0") is None


def test_a_grid_without_base_runs_reports_no_breaking_magnitude(tmp_path):
    """A controls-only directory (no base-s<k>): the cells and controls are tabled, the breaking
    magnitude, which is read against base, is '—' (it used to fail reshaping an empty array)."""
    runs = {f"OF5-m{m:g}-s{k}": (0.97, 0.5) for m in MAGS[:2] for k in range(3)}
    runs |= {f"OF5-m{MAGS[0]:g}-alone-s{k}": (math.nan, 0.6) for k in range(3)}
    _write(tmp_path, runs)
    text = dose.render(tmp_path, reps=200, figures=False)
    row = next(x for x in text.splitlines() if x.startswith("| 5 | perturbed |"))
    assert row.endswith("| — |") and "## Controls" in text


def test_a_directory_of_controls_alone_reports_their_table(tmp_path):
    """sweeps.run --controls-only: control runs without the runs they control (nor base). The report
    tables them (no phase map, no test against a shared run that is not there); an empty one still fails."""
    _write(tmp_path, {f"OF5-m{MAGS[0]:g}-oversampled-s{k}": (0.99, 0.6) for k in range(3)})
    text = dose.render(tmp_path, reps=200, figures=False)
    assert "Base (clean, 0 seeds): none here" in text and "## OF" not in text
    row = next(x for x in text.splitlines() if x.startswith(f"| OF5 at {MAGS[0]:g} m | perturbed |"))
    assert [c.strip() for c in row.split("|")[1:-1]][2:4] == ["", "0.60 [0.60, 0.60] (3)"]
    (tmp_path / dose.DOSE_FILE).write_text("[]")
    with pytest.raises(run_io.RunError, match="holds no grid run"):
        dose.render(tmp_path, reps=200, figures=False)


def test_the_scripted_limit_plays_the_grids_own_robots_never_a_controls(tmp_path):
    """A control's robots are not the fleet's (oversampled: 55 of 30), so a directory of controls alone
    gets no limit row rather than one over other robots (and other per-robot offsets) than its grid's."""
    _write(tmp_path, {f"EF5-m0.1-oversampled-calibration-s{k}": (0.99, 0.5) for k in range(2)}, robots=55)
    said = []
    assert dose_eval._evaluate_limits(dose_grid.grid_runs(tmp_path), {}, [], 20, 1000, said.append) == []
    assert said == ["dose: no scripted limit (it plays a grid run's robots, and these are controls alone)"]


def _cell(count, control, perturbed, clean=None):
    seeds = tuple(range(len(perturbed)))
    clean = [math.nan] * len(perturbed) if clean is None else clean
    return dose.Cell("OF", count, 0.005, seeds, {"clean": np.array(clean), "perturbed": np.array(perturbed)}, control)


def test_the_method_is_judged_against_the_higher_of_alone_and_all_perturbed_within_the_margin():
    """The goal as the issue states it: the perturbed group within 0.05 of max(alone, all perturbed),
    the clean group within 0.05 of the shared policy's; a verdict only from Holm-adjusted p."""
    shared = _cell(5, None, [0.50, 0.55, 0.60, 0.50, 0.55], [1.0, 1.0, 0.99, 1.0, 1.0])
    alone = _cell(5, "alone", [0.50, 0.50, 0.55, 0.60, 0.50])
    every_robot = _cell(30, None, [0.85, 0.80, 0.90, 0.85, 0.80])

    def verdicts(method_perturbed, method_clean):
        method = _cell(5, dose_compare.METHOD, method_perturbed, method_clean)
        lines = dose_compare.method_tests([shared, alone, every_robot, method], reps=2000)
        rows = [x for x in lines if x.startswith("| OF5")]
        assert all("all perturbed (the higher)" in r for r in rows[:1])  # 0.84 mean beats alone's 0.53
        return [r.rsplit("|", 2)[1].strip() for r in rows], lines[-2]

    near = [0.84, 0.86, 0.88, 0.85, 0.83]
    reached = "- OF5 at 0.005 m, oversampled-history: goal reached."
    assert verdicts(near, [1.0, 0.99, 1.0, 1.0, 1.0]) == (["shown", "shown"], reached)
    far = [0.55, 0.50, 0.60, 0.52, 0.58]  # where the plain policy is: far below all perturbed
    got, summary = verdicts(far, [1.0, 0.99, 1.0, 1.0, 1.0])
    assert got == ["refuted", "shown"] and summary.endswith("goal missed.")
    noisy = [0.95, 0.55, 0.90, 0.60, 0.85]  # a mean within the margin, seeds too spread to tell
    assert verdicts(noisy, [1.0, 0.99, 1.0, 1.0, 1.0])[0][0] == "undecided"

    # the ablation, the group-flag diagnostic and the calibration check are judged too, their rows in
    # the same Holm family
    every = [
        shared,
        alone,
        every_robot,
        _cell(5, dose_compare.METHOD, near, [1.0] * 5),
        _cell(5, "oversampled", far, [1.0] * 5),
        _cell(5, "oversampled-group", near, [1.0] * 5),
        _cell(5, "oversampled-calibration", far, [1.0] * 5),
        _cell(5, "oversampled-last-reach", near, [1.0] * 5),
    ]
    lines = dose_compare.method_tests(every, reps=2000)
    assert "Holm over the 10 rows" in " ".join(lines)
    assert [x for x in lines if x.startswith("- ")] == [
        reached,
        "- OF5 at 0.005 m, oversampled: goal missed.",
        "- OF5 at 0.005 m, oversampled-group: goal reached.",
        "- OF5 at 0.005 m, oversampled-calibration: goal missed.",
        "- OF5 at 0.005 m, oversampled-last-reach: goal reached.",
    ]
    # the heading names the methods that ran (shared-calibration did not), and which observe more
    ran = "oversampled-history, oversampled, oversampled-group, oversampled-calibration, oversampled-last-reach"
    assert lines[0] == f"## The robust methods ({ran}) against the goal"
    assert "oversampled-last-reach's networks differ" in " ".join(lines)
    assert "(the history, group, calibration and last-reach observations)" in " ".join(lines)
    plain = dose_compare.method_tests([shared, alone, every_robot, _cell(5, "oversampled", far, [1.0] * 5)], 2000)
    assert plain[0] == "## The robust methods (oversampled) against the goal"
    assert "first layer" not in " ".join(plain)  # nothing observes more than the controls


def _p(text: str) -> float:
    """A table's p: a number, or '< bound' where it is below what floats resolve."""
    return float(text.removeprefix("< "))


def test_the_controls_tests_adjust_their_whole_table_by_holm():
    shared = _cell(5, None, [0.9, 0.95, 0.92, 0.97, 0.93])
    alone = _cell(5, "alone", [0.5, 0.55, 0.6, 0.52, 0.58])
    total = _cell(5, "alone-total", [0.7, 0.75, 0.8, 0.72, 0.78])
    lines = dose_compare.controls_tests([shared, alone, total], reps=2000)
    rows = [[c.strip() for c in x.split("|")[1:-1]] for x in lines if x.startswith("| OF5")]
    assert [r[1] for r in rows] == ["shared − alone", "shared − alone-total", "alone-total − alone"]
    p, holm = np.array([_p(r[3]) for r in rows]), np.array([_p(r[4]) for r in rows])
    assert np.all(holm >= p) and rows[0][2].startswith("+0.38")  # 0.934 - 0.55, seed-paired


def test_budgets_compare_each_cells_verdict_at_two_budgets(tmp_path, capsys):
    """Planted: at the short budget OF5 is broken at both magnitudes; at the long one it recovers at
    the first (the verdicts differ) and stays broken at the second (they agree)."""
    rng = np.random.default_rng(3)

    def grid(first: float, second: float) -> dict[str, tuple[float, float]]:
        runs = {f"base-s{k}": (0.97 + rng.normal(0, 0.005), math.nan) for k in range(8)}
        for m, p in ((0.001, first), (0.005, second)):
            runs |= {f"OF5-m{m:g}-s{k}": (0.97 + rng.normal(0, 0.005), p + rng.normal(0, 0.005)) for k in range(8)}
        return runs

    _write(tmp_path / "2m", grid(0.70, 0.45))
    _write(tmp_path / "4m", grid(0.97, 0.55))
    from kuka_mjx.study import dose_budgets

    text = dose_budgets.render(tmp_path / "2m", tmp_path / "4m", reps=500)
    assert text.startswith("# Budgets: 2m (2,000,000 env steps) against 4m (2,000,000 env steps)")  # as recorded
    rows = {tuple(c.strip() for c in line.split("|")[1:3]): line for line in text.splitlines() if "OF5 at" in line}
    assert rows[("OF5 at 0.001 m", "perturbed")].count("| broken |") == 1
    assert "| intact |" in rows[("OF5 at 0.001 m", "perturbed")] and rows[("OF5 at 0.001 m", "perturbed")].endswith(
        "differ |"
    )
    assert (
        rows[("OF5 at 0.005 m", "perturbed")].count("| broken |") == 2
        and "agree |" in rows[("OF5 at 0.005 m", "perturbed")]
    )
    assert rows[("OF5 at 0.001 m", "clean")].count("| intact |") == 2  # the clean group never broke
    assert "Verdicts, of 4 rows: 3 agree, 1 differ, 0 undecided" in text
    assert (
        "Holm over the 8 verdict tests of this table, and apart over its 4 changes" in text
        and dose.stats.PAIRED.caption() in text
    )
    # the breaking magnitude moves from before the grid's first magnitude to between its two
    assert "| OF | 5 | perturbed | 0.001, 0.005 | <= 0.001 m" in text

    assert dose.main(["budgets", str(tmp_path / "2m"), str(tmp_path / "4m"), "--reps", "200"]) == 0
    assert "| OF5 at 0.005 m | perturbed |" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        dose.main(["budgets", str(tmp_path / "2m")])
    assert e.value.code == 2 and "two results directories" in capsys.readouterr().err


def test_a_minority_is_tested_against_the_whole_team_under_its_error():
    team = _cell(30, None, [0.95, 0.97, 0.96, 0.98, 0.94])
    minority = _cell(5, None, [0.50, 0.55, 0.60, 0.52, 0.58])
    majority = _cell(25, None, [0.94, 0.98, 0.95, 0.97, 0.95])
    control = _cell(5, "alone", [0.5] * 5)  # not a grid cell: no row
    lines = dose_compare.minority_tests([team, minority, majority, control], reps=2000)
    rows = [[c.strip() for c in x.split("|")[1:-1]] for x in lines if x.startswith("| OF")]
    assert [r[0] for r in rows] == ["OF5 at 0.005 m", "OF25 at 0.005 m"]
    assert rows[0][1].startswith("-0.41") and rows[1][1].startswith("-0.00")  # 0.55 - 0.96 and 0.958 - 0.96
    assert _p(rows[0][3]) >= _p(rows[0][2]) and _p(rows[0][3]) < 0.05 and _p(rows[1][3]) > 0.05
    assert dose_compare.minority_tests([minority, control]) == []  # no all-perturbed run to test against


def test_the_clean_group_is_tested_against_its_clean_robots_alone(tmp_path):
    """`base15-clean-alone-s<k>` is read as the clean-alone control of every count-15 cell (its 15
    clean robots), paired by seed with each cell's clean group, Holm over the table; it is no grid cell."""
    seeds = range(5)
    runs = {f"base-s{k}": (0.97, math.nan) for k in seeds}
    runs |= {f"base15-clean-alone-s{k}": (0.96 + 0.005 * k, math.nan) for k in seeds}
    runs |= {f"OF15-m{MAGS[0]:g}-s{k}": (0.96 + 0.005 * k + 0.004 * (-1) ** k, 0.9) for k in seeds}  # ~ alone
    runs |= {f"OF15-m{MAGS[3]:g}-s{k}": (0.30 + 0.01 * k, 0.9) for k in seeds}  # clean far below alone
    runs |= {f"OF5-m{MAGS[3]:g}-s{k}": (0.97, 0.5) for k in seeds}  # no base25-clean-alone: no row
    _write(tmp_path, runs)
    assert dose.parse_run("base15-clean-alone-s3") == dose.GridRun(None, 15, 0.0, "clean-alone", 3)
    assert dose.clean_alone(tmp_path) == {15: {k: 0.96 + 0.005 * k for k in seeds}}
    _, found = dose.cells(tmp_path)
    assert all(c.kind == "OF" for c in found)  # the control is not a cell of its own
    text = dose.render(tmp_path, reps=2000, figures=False)
    table = text[text.index("## The clean group against the clean robots alone") :].split("\n## ")[0]
    assert "- clean-alone, 15 robots: 0.97 [" in table
    rows = [[c.strip() for c in x.split("|")[1:-1]] for x in table.splitlines() if x.startswith("| OF")]
    assert [r[:2] for r in rows] == [[f"OF15 at {MAGS[0]:g} m", "15"], [f"OF15 at {MAGS[3]:g} m", "15"]]
    assert rows[0][2][1:].startswith("0.00") and rows[1][2].startswith("-0.65")  # 0.32 - 0.97
    assert _p(rows[1][4]) < 0.05 <= _p(rows[0][4]) and _p(rows[1][4]) >= _p(rows[1][3])


def test_a_p_value_too_small_for_floats_is_printed_as_a_bound_never_as_0():
    team = _cell(30, None, [0.99, 1.00, 0.99, 1.00, 0.99])
    minority = _cell(5, None, [0.00, 0.01, 0.00, 0.00, 0.01])  # BF5 at 100 mm: -0.99, seeds tight
    lines = dose_compare.minority_tests([team, minority], reps=2000)
    row = [c.strip() for c in next(x for x in lines if x.startswith("| OF5")).split("|")[1:-1]]
    assert row[2] == row[3] == f"< {stats.P_FLOOR:g}"
    assert stats.p_text(0.0) == "< 1e-12" and stats.p_text(0.0123) == "0.012"
    assert stats.p_text(math.nan) == "—"


def test_an_archive_reports_as_its_results_and_never_drops_an_evaluation(tmp_path, capsys):
    """`archive` copies the report's inputs (no checkpoint): the report read from the archive is the
    results' report; an archive holding an evaluation the results lack is refused, unchanged."""
    results, kept = tmp_path / "dose-4m", tmp_path / "docs" / "4m"
    _write(results, _grid(np.random.default_rng(4), seeds=4))
    (results / "base-s0" / "checkpoint_0").mkdir()  # a checkpoint is left behind
    (results / "DOSE.md").write_text("# the report\n")
    (results / "dose-unscored2.json").write_text("[]\n")  # another reach scored (evaluate --unscored 2)
    assert dose.main(["archive", str(results), str(kept)]) == 0
    assert "archived 20 run(s)" in capsys.readouterr().out
    assert sorted(p.name for p in (kept / "runs" / "base-s0").iterdir()) == ["config.json", "final.json"]
    assert (kept / "DOSE.md").read_text() == "# the report\n"
    assert (kept / "dose-unscored2.json").read_text() == "[]\n"
    assert [p.name for p in dose.grid_runs(kept)] == [p.name for p in dose.grid_runs(results)]
    mine, theirs = (dose.render(d, reps=200, figures=False).split("\n", 1)[1] for d in (results, kept))
    assert mine == theirs  # everything below the title, which names the directory

    rows = json.loads((kept / dose.DOSE_FILE).read_text())
    rows.append(dict(rows[0], run="OF5-m0.016-s0"))  # evaluated in an earlier session, not in results
    (kept / dose.DOSE_FILE).write_text(json.dumps(rows))
    with pytest.raises(SystemExit) as e:
        dose.main(["archive", str(results), str(kept)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "OF5-m0.016-s0" in err and err.count("\n") == 1, err
    assert len(json.loads((kept / dose.DOSE_FILE).read_text())) == len(rows)  # unchanged
    (kept / dose.DOSE_FILE).write_text(json.dumps(rows[:-1]))
    (kept / "dose-unscored2.json").write_text(json.dumps([rows[0]]))  # a third-reach row results lacks
    with pytest.raises(SystemExit) as e:
        dose.main(["archive", str(results), str(kept)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "dose-unscored2.json" in err and err.count("\n") == 1, err
    assert len(json.loads((kept / "dose-unscored2.json").read_text())) == 1  # unchanged
    for argv in (["archive", str(results)], ["archive", str(results), str(results)]):
        with pytest.raises(SystemExit) as e:
            dose.main(argv)
        assert e.value.code == 2 and capsys.readouterr().err.count("\n") == 1


def test_borrow_copies_evaluated_runs_and_rows_and_the_report_names_them(tmp_path, capsys):
    """`borrow` puts another report's references beside new runs: the runs whole, their rows, a limit
    row by name; the report says what came from where; asking again, or for what is not there,
    changes nothing and is one line, exit 2."""
    source, dest = tmp_path / "dose-4m", tmp_path / "dose-new"
    _write(source, _grid(np.random.default_rng(5), seeds=3))
    (source / "base-s0" / "policy").mkdir()  # a results directory's run comes whole
    rows = json.loads((source / dose.DOSE_FILE).read_text())
    limit = dict(rows[0], run="limit-OF-m0.001")
    (source / dose.DOSE_FILE).write_text(json.dumps([*rows, limit]))
    argv = ["borrow", str(source), str(dest), "--runs", "base-s*,OF5-m0.001-s*,limit-*"]
    assert dose.main(argv) == 0
    assert "borrowed 7 run(s) and row(s)" in capsys.readouterr().out
    assert (dest / "base-s0" / "policy").is_dir()
    plan.check_out_dir(dest)  # a sweep trains new runs beside them
    assert [p.name for p in dose.grid_runs(dest)] == [f"{s}-s{k}" for s in ("OF5-m0.001", "base") for k in range(3)]
    copied = {r["run"]: r for r in json.loads((dest / dose.DOSE_FILE).read_text())}
    assert copied["limit-OF-m0.001"] == limit and copied["OF5-m0.001-s2"] == next(
        r for r in rows if r["run"] == "OF5-m0.001-s2"
    )
    text = dose.render(dest, reps=200, figures=False)
    assert f"7 from {source}: OF5-m0.001 (seeds 0–2), base (seeds 0–2), limit-OF-m0.001" in text
    kept = tmp_path / "docs" / "new"
    dose.main(["archive", str(dest), str(kept)])
    assert dose.render(kept, reps=200, figures=False).split("\n", 1)[1] == text.split("\n", 1)[1]

    before = (dest / dose.DOSE_FILE).read_text()
    for bad, says in (
        (argv, "already holds"),
        (["borrow", str(source), str(dest), "--runs", "OF30-*"], "matches 'OF30-*'"),
        (["borrow", str(source), str(source), "--runs", "base-s*"], "the source itself"),
        (["borrow", str(source), str(dest)], "--runs"),
        (["report", str(dest), "--runs", "base-s*"], "--runs"),
        (["report", str(dest), "--unscored", "2"], "--unscored goes with evaluate"),
        (["evaluate", str(dest), "--unscored", "11"], "must be in [0, 10]"),
        (["evaluate", str(dest), "--runs", "OF30-*"], "--runs OF30-*: no complete run of"),
        (["evaluate", str(dest), "--runs", "base-s*,OF30-*"], "--runs OF30-*: no complete run of"),
    ):
        with pytest.raises(SystemExit) as e:
            dose.main(bad)
        err = capsys.readouterr().err
        assert e.value.code == 2 and says in err and err.count("\n") == 1, err
    assert (dest / dose.DOSE_FILE).read_text() == before
