"""Named scenarios, the custom grammar, and the --describe table."""

from __future__ import annotations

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
