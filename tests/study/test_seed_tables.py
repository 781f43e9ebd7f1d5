"""sweeps.seeds (kuka_mjx.study.seed_tables): the docs' seed tables rendered from a spec."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kuka_mjx.study import seed_tables, stats

ROOT = Path(__file__).resolve().parents[2]


def _evaluations(tmp_path: Path, name: str, runs: dict[tuple[str, int], tuple[float, float]]) -> Path:
    """An evaluate --json file: one record per (scenario, seed), its (clean, perturbed) success."""
    records = []
    for (scenario, seed), (clean, perturbed) in runs.items():
        run = tmp_path / name / f"{scenario}-s{seed}"
        run.mkdir(parents=True)
        (run / "config.json").write_text(json.dumps({"config": {"scenario": scenario, "seed": seed}}))
        records.append({"run": str(run), "clean": {"success": clean}, "perturbed": {"success": perturbed}})
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(records))
    return path


def _spec(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


@pytest.fixture
def files(tmp_path):
    rng = np.random.default_rng(0)
    base = rng.uniform(0.3, 0.5, 10)
    # plain: seeds 0-9 of OF5 (and OV5 runs the row must leave out); method: seeds 4-0 in the file,
    # each +0.3 over plain's same seed on the perturbed group, clean equal.
    plain = _evaluations(tmp_path, "plain", {("OF5", k): (0.9, float(base[k])) for k in range(10)}
                         | {("OV5", k): (0.1, 0.1) for k in range(3)})  # fmt: skip
    method = _evaluations(tmp_path, "method", {("OF5", k): (0.9, float(base[k]) + 0.3) for k in reversed(range(5))})
    return tmp_path, plain, method, base


def _table(plain: Path, method: Path, paired: str = "true", seeds: str = "") -> str:
    return f"""
[[table]]
id = "t"
title = "a table"
groups = ["clean", "perturbed"]
[[table.row]]
name = "plain"
label = "plain policy"
evaluations = "{plain}"
scenario = "OF5"
{seeds}
[[table.row]]
name = "method"
label = "the method"
evaluations = "{method}"
[[table.difference]]
a = "method"
b = "plain"
group = "perturbed"
paired = {paired}
[[table.difference]]
a = "method"
b = "plain"
group = "clean"
paired = {paired}
"""


def test_rows_read_their_scenario_and_seeds_and_the_paired_difference_uses_the_shared_seeds(files):
    tmp_path, plain, method, base = files
    tables = seed_tables.load_spec(_spec(tmp_path, _table(plain, method)))
    data = {r.name: seed_tables.read_row(r) for r in tables[0].rows}
    assert data["plain"].seeds == tuple(range(10))  # OV5's runs left out
    assert data["method"].seeds == tuple(range(5))  # sorted by seed, whatever the file's order
    np.testing.assert_allclose(data["plain"].success["perturbed"], base)
    d = seed_tables.difference(tables[0].differences[0], data)
    assert d.method == stats.PAIRED and d.n == 5  # the 5 seeds both rows have
    assert d.value == pytest.approx(0.3) and d.low > 0.2 and d.high < 0.4  # every pair differs by 0.3
    text = seed_tables.render_table(tables[0])
    assert "| method − plain" not in text and "| the method − plain policy | perturbed | 5 pairs | +0.300 [" in text
    assert "| PAIRED |" in text and "family: these 2" in text
    worst = int(np.argmin(base))
    assert f"| s{worst} {base[worst]:.3f} |" in text  # the worst seed, named


def test_an_unpaired_difference_reads_every_seed_of_each_row_and_a_seeds_filter_keeps_its_seeds(files):
    tmp_path, plain, method, base = files
    tables = seed_tables.load_spec(_spec(tmp_path, _table(plain, method, paired="false", seeds='seeds = "0,2-3"')))
    data = {r.name: seed_tables.read_row(r) for r in tables[0].rows}
    assert data["plain"].seeds == (0, 2, 3)
    d = seed_tables.difference(tables[0].differences[0], data)
    assert d.method == stats.DIFF
    assert d.value == pytest.approx(np.mean(base[:5]) + 0.3 - np.mean(base[[0, 2, 3]]))
    assert "| 5 vs 3 |" in seed_tables.render_table(tables[0])


def test_a_difference_with_a_margin_tests_within_the_margin_not_zero(tmp_path):
    # near: each seed 0.02 (± 0.005) below plain's same seed: below it, and within 0.05 of it.
    rng = np.random.default_rng(1)
    base = rng.uniform(0.6, 0.8, 10)
    below = base - 0.02 + rng.uniform(-0.005, 0.005, 10)
    plain = _evaluations(tmp_path, "plain", {("OF5", k): (0.9, float(base[k])) for k in range(10)})
    near = _evaluations(tmp_path, "near", {("OF5", k): (0.9, float(below[k])) for k in range(10)})
    text = _table(plain, near).replace('group = "clean"', 'group = "perturbed"\nmargin = 0.05')
    table = seed_tables.load_spec(_spec(tmp_path, text))[0]
    data = {r.name: seed_tables.read_row(r) for r in table.rows}
    against_zero, within = (seed_tables.difference(d, data) for d in table.differences)
    assert (against_zero.low, against_zero.high) == (within.low, within.high) and within.high < 0
    assert against_zero.null == 0 and against_zero.sign == -1  # below plain ...
    assert within.null == -0.05 and within.low > -0.05 and within.p < 0.05  # ... and shown within 0.05 of it
    rendered = seed_tables.render_table(table)
    assert "| PAIRED | 0 |" in rendered and "| PAIRED | −0.05 (within 0.05) |" in rendered


def test_a_contrast_pairs_the_difference_of_differences_over_the_seeds_all_four_rows_share(tmp_path):
    # An error's cost at two magnitudes: per seed 0.20 (± 0.01) at the first, 0.05 (± 0.01) at the
    # second, so their contrast is 0.15; the fourth row lacks seed 5, which every row must have.
    rng = np.random.default_rng(2)
    base = rng.uniform(0.6, 0.8, 6)
    rows = {
        "one": base,
        "per": base - 0.20 + rng.uniform(-0.01, 0.01, 6),
        "one47": base + 0.05,
        "per47": base + 0.05 - 0.05 + rng.uniform(-0.01, 0.01, 6),
    }
    paths = {
        name: _evaluations(tmp_path, name, {("EF5", k): (0.9, float(v[k])) for k in range(6 if name != "per47" else 5)})
        for name, v in rows.items()
    }
    spec = '[[table]]\nid = "c"\ntitle = "costs"\ngroups = ["perturbed"]\n'
    for name, path in paths.items():
        spec += f'[[table.row]]\nname = "{name}"\nlabel = "row {name}"\nevaluations = "{path}"\n'
    spec += '[[table.difference]]\na = "per"\nb = "one"\nc = "per47"\nd = "one47"\ngroup = "perturbed"\npaired = true\n'
    table = seed_tables.load_spec(_spec(tmp_path, spec))[0]
    data = {r.name: seed_tables.read_row(r) for r in table.rows}
    result = seed_tables.difference(table.differences[0], data)
    per_seed = (rows["per"] - rows["one"] - (rows["per47"] - rows["one47"]))[:5]
    assert result.method == stats.PAIRED and result.n == 5  # seed 5 left out: per47 lacks it
    assert result.value == pytest.approx(per_seed.mean()) and result.high < -0.1 and result.p < 0.05
    assert "| (row per − row one) − (row per47 − row one47) | perturbed | 5 pairs |" in seed_tables.render_table(table)


def test_a_named_family_is_adjusted_apart_from_the_tables_other_differences(files):
    tmp_path, plain, method, _ = files
    spec = _spec(tmp_path, _table(plain, method).replace('group = "clean"', 'group = "clean"\nfamily = "own"'))
    table = seed_tables.load_spec(spec)[0]
    data = {r.name: seed_tables.read_row(r) for r in table.rows}
    p = [seed_tables.difference(d, data).p for d in table.differences]
    text = seed_tables.render_table(table)
    # Two families of one: each difference's Holm is its own p, not adjusted over both.
    assert "family: these 1," in text and "family 'own': these 1," in text and "these 2" not in text
    assert text.count(f"| {stats.p_text(p[1])} | {stats.p_text(p[1])} | {stats.p_text(p[1])} |") == 1


def test_a_row_reads_a_dose_json_by_run_name_beside_it_or_in_its_runs_folder(tmp_path):
    """sweeps.dose's records name their runs (an archive keeps them in runs/) and hold the scripted
    limit's rows: `runs` picks the row's runs by name, so neither a limit row nor a control's run
    of the same scenario enters it."""
    records = []
    for name, seed, success in [("BF5-m0.1-shared-last-reach", 1, 0.8), ("BF5-m0.1-shared-last-reach", 0, 0.7),
                                ("BF5-m0.1-s", 0, 0.0)]:  # fmt: skip
        run = tmp_path / "archive" / "runs" / (f"{name}-s{seed}" if not name.endswith("-s") else f"{name}{seed}")
        run.mkdir(parents=True)
        (run / "config.json").write_text(json.dumps({"config": {"scenario": "BF5", "seed": seed}}))
        records.append({"run": run.name, "clean": {"success": 0.99}, "perturbed": {"success": success}})
    records.append({"run": "limit-BF-m0.1", "perturbed": {"success": 0.84, "episodes": 600}})
    path = tmp_path / "archive" / "dose.json"
    path.write_text(json.dumps(records))
    row = seed_tables.Row("last", "the last reach", path, runs="BF5-m0.1-shared-last-reach-s*")
    got = seed_tables.read_row(row)
    assert got.seeds == (0, 1) and list(got.success["perturbed"]) == [0.7, 0.8]
    with pytest.raises(seed_tables.SpecError, match="runs BF5-m0.1-oversampled"):
        seed_tables.read_row(seed_tables.Row("none", "none", path, runs="BF5-m0.1-oversampled-*"))


def test_a_group_a_run_has_no_robots_of_is_left_out_of_its_row(tmp_path):
    """A clean team trained alone (clean-alone) is evaluated on 0 perturbed episodes: its row has a
    clean group only, so the perturbed block leaves it out and a difference asking for it is refused."""
    run = tmp_path / "archive" / "runs" / "base15-clean-alone-s0"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"config": {"scenario": "base", "seed": 0}}))
    record = {"run": run.name, "clean": {"success": 0.95, "episodes": 600},
              "perturbed": {"success": float("nan"), "episodes": 0}}  # fmt: skip
    path = tmp_path / "archive" / "dose.json"
    path.write_text(json.dumps([record]))
    got = seed_tables.read_row(seed_tables.Row("alone", "clean alone", path))
    assert list(got.success) == ["clean"] and list(got.success["clean"]) == [0.95]
    diff = seed_tables.Difference("alone", "alone", "perturbed", paired=True)
    with pytest.raises(seed_tables.SpecError, match="row alone has no perturbed group"):
        seed_tables.difference(diff, {"alone": got})


def test_a_rows_interval_is_the_same_in_every_table(files):
    tmp_path, plain, method, _ = files
    alone = seed_tables.render_table(seed_tables.load_spec(_spec(tmp_path, _table(plain, method)))[0])
    ten = _evaluations(
        tmp_path, "ten", {("OF5", k): (0.5 + k / 20, 0.9 - k / 50) for k in range(10)}
    )  # plain's seed count
    other = f'[[table.row]]\nname = "other"\nlabel = "another row"\nevaluations = "{ten}"\n'
    beside = _table(plain, method).replace("[[table.difference]]", other + "[[table.difference]]", 1)
    with_other = seed_tables.render_table(seed_tables.load_spec(_spec(tmp_path, beside))[0])
    rows = [line for line in alone.splitlines() if line.startswith("| plain policy |")]
    assert len(rows) == 2 and set(rows) <= set(with_other.splitlines())  # a row beside it moves nothing


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda t: t.replace('group = "clean"', 'group = "neither"'), "group 'neither' is not one of"),
        (lambda t: t.replace('a = "method"', 'a = "nobody"', 1), "'nobody' is not a row of this table"),
        (lambda t: t.replace('title = "a table"', 'title = "a table"\ncolour = "red"'), "unknown key(s) colour"),
        (lambda t: t.replace('scenario = "OF5"', 'scenario = "IF5"'), "has no run of scenario IF5"),
        (lambda t: t.replace("paired = true", 'paired = "yes"', 1), "paired must be true or false"),
        (lambda t: t + "[[table", "is not TOML"),
        (lambda t: t.replace('name = "method"', 'name = "plain"'), "two rows share a name"),
        (lambda t: t.replace("paired = true", "paired = true\nmargin = 5", 1), "margin must be a number between 0"),
        (lambda t: t.replace("paired = true", 'paired = true\nmargin = "0.05"', 1), "margin must be a number"),
        (lambda t: t.replace("paired = true", 'paired = true\nc = "plain"', 1), "a contrast names both c and d"),
        (lambda t: t.replace("paired = true", 'paired = false\nc = "plain"\nd = "method"', 1), "(c, d) is paired"),
        (lambda t: t.replace("paired = true", 'paired = true\nc = "plain"\nd = "x"', 1), "'x' is not a row of"),
    ],
)
def test_a_bad_spec_is_one_line_and_exit_2(files, capsys, mutate, message):
    tmp_path, plain, method, _ = files
    spec = _spec(tmp_path, mutate(_table(plain, method)))
    assert seed_tables.main([str(spec)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sweeps.seeds: ") and message in err and err.count("\n") == 1


def test_a_missing_spec_or_evaluations_file_is_exit_2(files, capsys):
    tmp_path, plain, method, _ = files
    assert seed_tables.main([str(tmp_path / "none.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err
    spec = _spec(tmp_path, _table(plain, tmp_path / "gone.json"))
    assert seed_tables.main([str(spec)]) == 2
    assert "row method: cannot read" in capsys.readouterr().err


def test_out_writes_the_report_with_the_methods_named(files):
    tmp_path, plain, method, _ = files
    out = tmp_path / "SEEDS.md"
    assert seed_tables.main([str(_spec(tmp_path, _table(plain, method))), "--out", str(out)]) == 0
    text = out.read_text()
    for m in (stats.MEAN, stats.DIFF, stats.PAIRED):
        assert m.caption() in text


def test_table_prints_only_the_tables_named_and_never_writes_the_report(files, capsys):
    tmp_path, plain, method, _ = files
    second = _table(plain, method).replace('id = "t"', 'id = "u"').replace('title = "a table"', 'title = "another"')
    spec = str(_spec(tmp_path, _table(plain, method) + second))
    assert seed_tables.main([spec, "--table", "u"]) == 0
    text = capsys.readouterr().out
    assert "## another" in text and "## a table" not in text
    assert seed_tables.main([spec, "--table", "v"]) == 2
    err = capsys.readouterr().err
    assert "has no table 'v' (its tables: t, u)" in err and err.count("\n") == 1
    with pytest.raises(SystemExit) as e:  # a partial report must not replace the whole one
        seed_tables.main([spec, "--table", "u", "--out", str(tmp_path / "SEEDS.md")])
    assert e.value.code == 2 and not (tmp_path / "SEEDS.md").exists()


def test_the_committed_spec_reads_every_row_it_names(monkeypatch):
    # docs/seeds.toml is what docs/SEEDS.md is rendered from: every row's runs are still committed.
    monkeypatch.chdir(ROOT)  # its paths are relative to the repository root, as evaluate --json wrote them
    tables = seed_tables.load_spec(Path("docs/seeds.toml"))
    assert {t.id for t in tables} >= {"learner", "of5-methods", "history-of-ov"}
    for t in tables:
        for row in t.rows:
            assert len(seed_tables.read_row(row).seeds) >= 5, row.name
