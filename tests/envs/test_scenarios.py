"""Named scenarios, the custom grammar, and the --describe table."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from kuka_mjx import perturbations as pert
from kuka_mjx.runs import train


def test_all_17_named_scenarios_build():
    assert len(pert.SCENARIO_NAMES) == 17
    for name in pert.SCENARIO_NAMES:
        s = pert.scenario(name)
        assert s.num_robots == 30


@pytest.mark.parametrize(
    ("name", "count", "kind", "magnitude"),
    [("IV25", 25, "IV", 0.005), ("OF5", 5, "OF", 0.005), ("IF15-large", 15, "IF", 0.015), ("base", 0, None, 0.0)],
)
def test_scenario_contents(name, count, kind, magnitude):
    s = pert.scenario(name)
    assert int(s.perturbed_mask.sum()) == count
    assert all(k == "clean" for k in s.kinds[: 30 - count])
    assert all(k == kind for k in s.kinds[30 - count :])
    assert all(m == pytest.approx(magnitude) for m in s.magnitudes[30 - count :])


def test_multi_scenarios_spread_magnitudes():
    s = pert.scenario("OF25-multi")
    np.testing.assert_allclose(s.magnitudes[5:], np.linspace(0.005, 0.025, 25))
    stacked = s.stacked(9)
    np.testing.assert_allclose(np.asarray(stacked.act_offset[5:, 0]), np.linspace(0.005, 0.025, 25), rtol=1e-6)
    assert np.all(np.asarray(stacked.act_offset[:5]) == 0)


def test_custom_grammar_and_magnitude():
    s = pert.scenario("OV7", robots=10, magnitude=0.0005)
    assert s.kinds == ("clean",) * 3 + ("OV",) * 7
    np.testing.assert_allclose(np.asarray(s.stacked(9).act_noise_high[3:, 0]), 0.001, rtol=1e-6)


@pytest.mark.parametrize(
    ("name", "robots", "magnitude", "message"),
    [("XX5", 30, None, "unknown scenario"), ("IF31", 30, None, "only 30 robots"), ("IF5", 30, -1.0, "magnitude")],
)
def test_bad_scenarios_raise(name, robots, magnitude, message):
    with pytest.raises(ValueError, match=message):
        pert.scenario(name, robots, magnitude)


def test_describe_prints_the_per_robot_table(capsys):
    assert train.main(["--scenario", "IV25", "--describe"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert "25 perturbed" in lines[0]
    rows = [line.split() for line in lines[2:]]
    assert len(rows) == 30
    assert rows[0][:2] == ["0", "clean"] and rows[29][:3] == ["29", "IV", "0.0050"]
    assert " ".join(rows[29][3:]) == "obs += U[0.005, 0.01] (all, each step)"  # the KIND_TABLE row's text


def test_unknown_scenario_is_a_one_line_usage_error(tmp_path, capsys):
    assert train.main(["--scenario", "nope", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "IV25" in err and "base" in err and "{IF,IV,OF,OV}<count>" in err
    assert not (tmp_path / "r").exists()


def test_magnitude_zero_keeps_the_perturbed_group():
    """'Perturbed' is the scenario's kind, not a non-zero value: a magnitude-0 IF5 still has 5
    perturbed robots in the scenario, in the state's flag, and in every group mask."""
    from kuka_mjx.envs.wrappers import group_masks

    s = pert.scenario("IF5", robots=8, magnitude=0.0)
    stacked = s.stacked(9)
    assert np.all(np.asarray(stacked.obs_offset) == 0)  # no error at all ...
    expected = np.array([False] * 3 + [True] * 5)
    np.testing.assert_array_equal(s.perturbed_mask, expected)  # ... yet 5 perturbed robots
    np.testing.assert_array_equal(np.asarray(stacked.perturbed), expected)
    masks = {k: np.asarray(v) for k, v in group_masks(stacked).items()}
    np.testing.assert_array_equal(masks["perturbed"], expected)
    np.testing.assert_array_equal(masks["clean"], ~expected)


def test_kind_table_drives_construction_and_grammar():
    """Every row builds a perturbation touching only its channel and elements, and names a scenario."""
    for row in pert.KIND_TABLE:
        p = pert.make(row.name, 0.01, 9)
        prefix = pert.CHANNELS[row.channel]
        fields = ("_noise_low", "_noise_high") if row.variable else ("_offset",)
        values_of = ("obs_offset", "obs_noise_low", "obs_noise_high", "act_offset", "act_noise_low", "act_noise_high")
        touched = {f: np.asarray(getattr(p, f)) for f in values_of}
        for name, values in touched.items():
            if name in {prefix + f for f in fields}:
                hit = np.flatnonzero(values)
                want = np.arange(values.size) if row.elements is None else np.asarray(row.elements)
                np.testing.assert_array_equal(hit, want)
            else:
                assert not values.any(), f"{row.name} touched {name}"
        assert pert.scenario(f"{row.name}3", robots=4).kinds == ("clean",) + (row.name,) * 3
    with pytest.raises(ValueError, match="unknown perturbation kind"):
        pert.make("XF", 0.01, 9)


# -- issue 13: the errors of real arms, and combinations ---------------------------------------

NEW_KINDS = [k for k in pert.KIND_TABLE if not k.paper]


@pytest.mark.parametrize(
    ("kind", "field", "values"),
    [
        ("EF", "enc_offset", [0.01] * 7),
        ("EV", "enc_noise_high", [0.02] * 7),
        ("GF", "gain_offset", [0.01] * 7),
        ("GW", "gain_offset", [-0.01] * 7),
        ("GV", "gain_noise_low", [0.01] * 7),
        ("BF", "base_offset", [0.01, 0.01, 0.0]),
        ("DI", "obs_delay", 3),
        ("DO", "act_delay", 3),
    ],
)
def test_new_kinds_are_data_in_their_fields(kind, field, values):
    p = pert.make(kind, 3 if kind in ("DI", "DO") else 0.01, 9)
    np.testing.assert_allclose(np.asarray(getattr(p, field)), values, rtol=1e-6)
    untouched = [f for f in dataclasses.fields(p) if f.name not in (field, "perturbed")]
    if kind == "EV" or kind == "GV":  # a variable kind sets both bounds of its noise
        untouched = [f for f in untouched if not f.name.startswith(field.rsplit("_", 2)[0] + "_noise")]
    assert all(not np.asarray(getattr(p, f.name)).any() for f in untouched), kind
    assert bool(p.perturbed)


def test_terms_combine_on_the_last_robots():
    s = pert.scenario("IF5+DI2", robots=8)
    assert s.kinds == ("clean",) * 3 + ("IF",) * 3 + ("IF+DI",) * 2
    assert int(s.perturbed_mask.sum()) == 5
    stacked = s.stacked(9)
    np.testing.assert_allclose(np.asarray(stacked.obs_offset[3:]), 0.005, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(stacked.obs_delay), [0] * 6 + [4, 4])
    assert s.label(7) == "IF 0.005 + DI 4" and s.label(0) == "clean"
    both = pert.scenario("OF5+BF5", robots=5).stacked(9)  # the same five robots carry both
    np.testing.assert_allclose(np.asarray(both.act_offset[:, 0]), 0.005, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(both.base_offset[:, :2]), 0.005, rtol=1e-6)


@pytest.mark.parametrize(
    ("name", "magnitude", "message"),
    [
        ("IF5+IF2", None, "names a kind twice"),
        ("IF5+EF5-large", None, "unknown scenario"),
        ("IF5+", None, "unknown scenario"),
        ("IF5+EF5", 0.01, "units differ"),
        ("DI5", 2.5, "whole number of control steps"),
        ("DI5", pert.MAX_DELAY + 1.0, "magnitude must be"),
        ("GW5", 1.0, "magnitude must be"),
        ("EF31", None, "only 30 robots"),
    ],
)
def test_bad_combinations_and_magnitudes_raise(name, magnitude, message):
    with pytest.raises(ValueError, match=message):
        pert.scenario(name, 30, magnitude)


@pytest.mark.parametrize("row", NEW_KINDS, ids=lambda k: k.name)
def test_describe_shows_each_new_kind(row, capsys):
    assert train.main(["--scenario", f"{row.name}2", "--robots", "3", "--describe"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    fields = lines[-1].split()
    assert fields[:3] == ["2", row.name, f"{row.default:.4f}"]
    assert " ".join(fields[3:]) == row.describe(row.default)


def test_magnitude_sets_paper_and_code():
    """The released code's OF is 0.0005 m and its IF25-multi spans linspace(0.005, 0.25, 25); the
    other kinds, OF25-multi and -large are the text's in both (issue 10 §3)."""
    code = {n: pert.scenario(n, magnitudes="code") for n in pert.SCENARIO_NAMES}
    paper = {n: pert.scenario(n) for n in pert.SCENARIO_NAMES}
    assert pert.scenario("OF5", magnitudes="paper") == paper["OF5"]  # "paper" is the default
    assert code["OF5"].magnitudes[-1] == 0.0005 and code["OV5"].magnitudes[-1] == 0.005
    np.testing.assert_allclose(code["IF25-multi"].magnitudes[5:], np.linspace(0.005, 0.25, 25))
    differ = sorted(n for n in pert.SCENARIO_NAMES if code[n] != paper[n])
    assert differ == ["IF25-multi", "OF15", "OF25", "OF5"]  # OF15-large, OF25-multi: the text's in both
    assert sorted(n for n in pert.SCENARIO_NAMES if pert.differs_between_sets(n)) == differ
    assert "magnitudes code" in code["OF5"].describe().splitlines()[0]
    with pytest.raises(ValueError, match="unknown magnitude set"):
        pert.scenario("OF5", magnitudes="text")


def test_magnitudes_in_config_json_describe_and_sweeps(tmp_path, capsys):
    import json

    from kuka_mjx.runs import config as run_config
    from kuka_mjx.study import sweep

    assert train.main(["--scenario", "OF5", "--magnitudes", "code", "--describe"]) == 0
    assert "dx += 0.0005 m" in capsys.readouterr().out
    config = train.build_config(train.parse_args(["--scenario", "OF5", "--magnitudes", "code"]))
    assert config.magnitudes == "code" and config.make_scenario().magnitudes[-1] == 0.0005
    assert config.static_key() == config.with_fields(magnitudes="paper").static_key()  # data: one program
    (tmp_path / "config.json").write_text(json.dumps(run_config.config_to_json(config)))
    assert run_config.config_from_json(tmp_path) == config
    doc = json.loads((tmp_path / "config.json").read_text())
    assert doc["config"]["magnitudes"] == "code"
    del doc["config"]["magnitudes"]  # a config.json written before the field existed
    (tmp_path / "config.json").write_text(json.dumps(doc))
    assert run_config.config_from_json(tmp_path).magnitudes == "paper"
    args = sweep.parse_args(["--scenarios", "OF5,IF25-multi", "--out", str(tmp_path / "s"), "--magnitudes", "code"])
    assert sweep.base_config(args).magnitudes == "code"
    with pytest.raises(ValueError, match="--magnitudes code does not match the resumed run's paper"):
        train._check_resume_matches(train.parse_args(["--magnitudes", "code"]), config.with_fields(magnitudes="paper"))


def test_per_robot_offsets_give_each_perturbed_robot_its_own_signs(tmp_path, capsys):
    """offsets="per-robot": every element a kind hits is +-m, the sign fixed by the robot's index
    (the same robot index, the same signs, in every scenario); clean robots and delays as before;
    the paper's "same" is the default and unchanged; a config carries it, old config.json files
    read as "same", and it is data (one compiled program for both)."""
    import json

    from kuka_mjx.runs import config as run_config

    same, own = pert.scenario("EF5", 30, 0.1), pert.scenario("EF5", 30, 0.1, offsets="per-robot")
    assert same != own and pert.scenario("EF5", 30, 0.1, offsets="same") == same
    m = np.float32(0.1)  # the leaves are float32: signs multiply exactly
    enc = np.asarray(own.stacked(9).enc_offset)
    np.testing.assert_array_equal(np.asarray(same.stacked(9).enc_offset)[25:], np.full((5, 7), m))
    np.testing.assert_array_equal(np.abs(enc[25:]), np.full((5, 7), m))  # every element's size is m
    assert not enc[:25].any()  # clean robots stay clean
    for robot in range(25, 30):
        np.testing.assert_array_equal(enc[robot], m * pert.offset_signs(robot, 7).astype(np.float32))
    assert len({tuple(row) for row in enc[25:]}) > 1  # the perturbed robots differ from each other
    whole = np.asarray(pert.scenario("EF30", 30, 0.1, offsets="per-robot").stacked(9).enc_offset)
    np.testing.assert_array_equal(whole[25:], enc[25:])  # tied to the index, not to the scenario
    base = np.asarray(pert.scenario("BF30", 30, 0.1, offsets="per-robot").stacked(9).base_offset)
    assert len({tuple(np.sign(b[:2])) for b in base}) == 4 and not base[:, 2].any()  # BF: four directions in x, y
    delay = pert.scenario("DI5", 30, offsets="per-robot").stacked(9).obs_delay
    np.testing.assert_array_equal(np.asarray(delay), np.asarray(pert.scenario("DI5", 30).stacked(9).obs_delay))
    with pytest.raises(ValueError, match="offsets must be one of same, per-robot"):
        pert.scenario("EF5", 30, offsets="random")
    assert "per-robot offsets" in own.describe().splitlines()[0]
    signs = "".join("+" if x > 0 else "-" for x in pert.offset_signs(29, 7))
    assert own.describe().splitlines()[-1].endswith(f"signs {signs}")  # robot 29's own, not the kind's "+"

    config = train.build_config(train.parse_args(["--scenario", "EF5", "--set", "offsets=per-robot"]))
    assert config.offsets == "per-robot" and config.make_scenario().offsets == "per-robot"
    assert config.static_key() == config.with_fields(offsets="same").static_key()  # data: one program
    (tmp_path / "config.json").write_text(json.dumps(run_config.config_to_json(config)))
    assert run_config.config_from_json(tmp_path) == config
    doc = json.loads((tmp_path / "config.json").read_text())
    del doc["config"]["offsets"]  # a config.json written before the field existed
    (tmp_path / "config.json").write_text(json.dumps(doc))
    assert run_config.config_from_json(tmp_path).offsets == "same"
    assert train.main(["--scenario", "EF5", "--set", "offsets=random", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "offsets must be one of same, per-robot" in err
    assert not (tmp_path / "r").exists()
