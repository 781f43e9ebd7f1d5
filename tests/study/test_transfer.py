"""sweeps.transfer: policies evaluated under other errors than they trained with (issue 12)."""

from __future__ import annotations

import json
import re
import shutil

import pytest

from kuka_mjx.study import transfer
from tests.helpers import run_main


@pytest.fixture(scope="module")
def results(tiny_run, tmp_path_factory):
    src, _ = tiny_run
    root = tmp_path_factory.mktemp("transfer-results")
    shutil.copytree(src, root / "IF2-s0")
    return root


def test_matrix_evaluates_each_run_under_each_column_and_resumes(results, tmp_path, monkeypatch):
    out = tmp_path / "matrix"
    argv = [str(results), "--out", str(out), "--kinds", "IF", "--magnitudes", "0.01", "--episodes", "1"]
    code, stdout, err = run_main(transfer.main, argv)
    assert code == 0, err
    state = json.loads((out / "transfer.json").read_text())
    (entry,) = state["runs"].values()
    assert entry["training"] == "IF2"
    clean, every = entry["rows"]
    # 4 robots, 1 episode each: clean has nobody perturbed, "IF 10 mm" has everybody.
    assert (clean["perturbed"]["episodes"], every["clean"]["episodes"]) == (0, 0)
    assert every["under"] == {"scenario": "IF4", "magnitude": 0.01}
    md = (out / "TRANSFER.md").read_text()
    assert "| trained under | clean | IF 10 mm |" in md and "| IF2 |" in md
    assert (out / "transfer.png").stat().st_size > 0
    # A rerun evaluates nothing: every run is in transfer.json already.
    monkeypatch.setattr(transfer, "evaluate_matrix", lambda *a, **k: pytest.fail("re-evaluated"))
    assert run_main(transfer.main, argv)[0] == 0


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--kinds", "XX"], "unknown kind 'XX'"),
        (["--magnitudes", "0.01,nan"], "--magnitudes"),
        (["--episodes", "0"], "--episodes"),
        (["--out", "/proc/x"], "cannot write in /proc"),
    ],
)
def test_bad_options_are_one_line_exit_2(results, tmp_path, extra, message):
    code, _, err = run_main(transfer.main, [str(results), "--out", str(tmp_path / "m"), *extra])
    assert code == 2 and err.count("\n") == 1 and message in err, err


def test_out_holding_a_users_file_is_refused_and_left_alone(results, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep\n")
    code, _, err = run_main(transfer.main, [str(results), "--out", str(out)])
    assert code == 2 and "notes.txt" in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def _state(successes_by_row: dict[str, list[float]], episodes: int = 600) -> dict:
    runs = {}
    for name, successes in successes_by_row.items():
        for i, s in enumerate(successes):
            runs[f"{name}-s{i}"] = {"training": name, "rows": [{"all": {"success": s, "episodes": episodes}}]}
    return {"episodes": 20, "seed": 1000, "columns": [["clean", None]], "runs": runs}


def test_cells_bootstrap_over_seeds_from_three_and_wilson_below():
    rows, _, table = transfer.cells(_state({"OF5": [0.9, 0.7, 0.8, 1.0], "base": [1.0]}))
    assert rows == ["base", "OF5"]  # base first
    of5 = table[("OF5", 0)]
    assert of5["mean"] == pytest.approx(0.85) and of5["low"] < 0.85 < of5["high"] and of5["seeds"] == 4
    base = table[("base", 0)]  # one seed, 600/600 episodes: Wilson [0.994, 1]
    assert base["high"] == pytest.approx(1.0) and 0.99 < base["low"] < 1.0
    # each cell is bootstrapped on its own: a row of the same size beside it leaves it as it was (one
    # rliable call for both would move it: measured, 0.675 -> 0.671 for this low end)
    seven = [0.9, 0.7, 0.8, 1.0, 0.55, 0.95, 0.85]
    alone = transfer.cells(_state({"OF5": seven}))[2][("OF5", 0)]
    beside = transfer.cells(_state({"OF5": seven, "IF5": [0.2, 0.9, 0.4, 0.6, 0.1, 0.3, 0.5]}))[2][("OF5", 0)]
    assert beside == alone


@pytest.mark.parametrize("text", ["", "[]", '{"episodes": 20}', '{"runs": {"x": {"training": 1, "rows": []}}}'])
def test_corrupt_transfer_json_is_one_line_and_left_alone(results, tmp_path, text):
    out = tmp_path / "matrix"
    out.mkdir()
    (out / "transfer.json").write_text(text)
    code, _, err = run_main(transfer.main, [str(results), "--out", str(out), "--kinds", "IF", "--magnitudes", "0.01"])
    assert code == 2 and err.count("\n") == 1 and "transfer.json is corrupt" in err, err
    assert (out / "transfer.json").read_text() == text and sorted(p.name for p in out.iterdir()) == ["transfer.json"]


def test_runs_with_a_robust_method_get_their_own_row():
    from kuka_mjx.runs.config import TrainConfig

    plain = TrainConfig.of(scenario="OF5")
    assert transfer.training_name(plain) == "OF5"
    assert transfer.training_name(plain.with_fields(magnitude=0.002)) == "OF5@0.002"
    history = plain.with_fields(observation="history", advantage_normalization="robot", magnitudes="code")
    assert transfer.training_name(history) == "OF5 (code magnitudes), history observation, robot advantages"
    assert transfer.training_name(TrainConfig.of(scenario="IV25", magnitudes="code")) == "IV25"  # alike in both
    assert transfer.training_name(plain.with_fields(group_weighting="balanced")) == "OF5, balanced groups"


def test_columns_take_any_kind_in_its_own_unit():
    cols = transfer.parse_columns("EF:0.02,GW:0.5,DI:16,BF:0.02")
    assert cols == [("clean", None), ("EF", 0.02), ("GW", 0.5), ("DI", 16.0), ("BF", 0.02)]
    assert [transfer.label(c) for c in cols] == ["clean", "EF 20 mrad", "GW 0.5", "DI 16 steps", "BF 20 mm"]
    for bad, says in [("EF", "KIND:MAGNITUDE"), ("DI:2.5", "whole number"), ("GW:0.95", "[0, 0.9]")]:
        with pytest.raises(ValueError, match=re.escape(says)):
            transfer.parse_columns(bad)


def test_bad_columns_are_one_line_and_exit_2(results, tmp_path):
    code, _, err = run_main(transfer.main, [str(results), "--out", str(tmp_path / "m"), "--columns", "DI:99"])
    assert code == 2 and err.count("\n") == 1 and "--columns: 'DI:99'" in err, err
    assert not (tmp_path / "m").exists()


def test_interrupted_before_its_first_row_it_leaves_no_empty_out(results, tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(transfer, "run_transfer", interrupted)
    out = tmp_path / "never"
    code, _, err = run_main(transfer.main, [str(results), "--out", str(out)])
    assert code == 130 and err.count("\n") == 1, err
    assert not out.exists()


def _two_columns(successes_by_row: dict[str, list[tuple[float, float]]]) -> dict:
    """A matrix of a clean and an `IF 10 mm` column: each row's seeds' (clean, IF) success."""
    runs = {}
    for name, seeds in successes_by_row.items():
        for i, (clean, under) in enumerate(seeds):
            rows = [{"all": {"success": s, "episodes": 600}} for s in (clean, under)]
            runs[f"{name}-s{i}"] = {"training": name, "rows": rows}
    return {"episodes": 20, "seed": 1000, "columns": [["clean", None], ["IF", 0.01]], "runs": runs}


def test_each_row_minus_base_is_an_unpaired_difference_with_bh_and_holm():
    state = _two_columns({
        "base": [(1.0, u) for u in (0.30, 0.35, 0.40, 0.32, 0.38)],
        "IV25": [(1.0, u) for u in (0.70, 0.65, 0.72, 0.68, 0.66)],
        "OF5": [(1.0, u) for u in (0.31, 0.36, 0.39, 0.33, 0.37)],
        "two seeds": [(1.0, 0.9), (1.0, 0.9)],  # too few to compare: no row
    })  # fmt: skip
    found = transfer.differences(state)
    assert [(name, col) for name, col, _ in found] == [("IV25", ("IF", 0.01)), ("OF5", ("IF", 0.01))]  # no clean
    (_, _, better), (_, _, alike) = found
    assert better.value == pytest.approx(0.682 - 0.35) and 0 < better.low < better.value < better.high
    assert better.p < 0.05
    assert alike.low < 0 < alike.high and alike.method.caption() == transfer.study_stats.DIFF.caption()
    md = transfer.to_markdown(state)
    assert "## Each row minus base's policy" in md and "over the 2 cells of this table" in md
    assert (
        "| IV25 | IF 10 mm | +0.33 [" in md
        and "| trained under | deployed under | difference (seeds) | p | BH p |" in md
    )
    assert "minus base" not in transfer.to_markdown(_two_columns({"IV25": [(1.0, 0.7)] * 3}))  # no base: no table


def test_out_alone_renders_its_transfer_json_again(tmp_path):
    out = tmp_path / "matrix"
    out.mkdir()
    code, _, err = run_main(transfer.main, ["--out", str(out)])
    assert code == 2 and err.count("\n") == 1 and "does not exist" in err, err
    (out / "transfer.json").write_text("{not json")
    code, _, err = run_main(transfer.main, ["--out", str(out)])
    assert code == 2 and err.count("\n") == 1 and "is not a transfer matrix" in err, err
    assert sorted(p.name for p in out.iterdir()) == ["transfer.json"]  # left as it was
    state = _two_columns({"base": [(1.0, 0.3), (1.0, 0.4), (1.0, 0.35)], "OF5": [(1.0, 0.6), (1.0, 0.5), (1.0, 0.55)]})
    (out / "transfer.json").write_text(json.dumps(state))
    code, stdout, err = run_main(transfer.main, ["--out", str(out)])
    assert code == 0, err
    assert (out / "TRANSFER.md").read_text() == transfer.to_markdown(state) and (
        out / "transfer.png"
    ).stat().st_size > 0
