"""One config surface: train.py and sweeps.run take the same options and --set FIELD=VALUE for any
field of the run, the task and the agent, with the same bounds (runs/options.py)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from kuka_mjx.runs import options, train
from kuka_mjx.runs.config import TrainConfig, field_types
from kuka_mjx.study import sweep


def test_every_field_default_reads_back_through_set():
    """--set accepts every field's own default written as --set writes values (the valid input)."""
    hints = field_types()
    for name, value in TrainConfig().flat().items():
        assert options.parse_value(options.value_text(value), hints[name]) == value, name


def test_one_field_set_from_both_commands_gives_the_same_config():
    argv = ["--robots", "4", "--set", "update_epochs=3", "--set", "max_step=0.004", "--set", "policy_hidden=32,16"]
    alone = train.build_config(train.parse_args(["--scenario", "IF2", *argv]))
    shared = sweep.base_config(sweep.parse_args(["--scenarios", "IF2", "--out", "x", *argv]))
    assert alone.ppo.update_epochs == 3 and alone.env.max_step == 0.004 and alone.ppo.policy_hidden == (32, 16)
    assert shared.with_fields(scenario="IF2") == alone


def test_sweeps_take_train_pys_values():
    """sweeps.run once refused train.py's default --eval-every 4e5 and --max-episode-steps 5000."""
    args = sweep.parse_args(["--out", "x", "--eval-every", "4e5", "--max-episode-steps", "5000", "--batch", "5000"])
    config = sweep.base_config(args)
    assert (config.eval_every, config.env.max_episode_steps) == (400_000, 5000)


def test_order_is_defaults_preset_set_options():
    args = train.parse_args(["--preset", "fast", "--set", "total_steps=1e6"])
    assert train.build_config(args).total_steps == 1_000_000  # --set beats the preset
    args = train.parse_args(["--steps", "3e6", "--set", "update_epochs=2"])
    assert train.build_config(args).total_steps == 3_000_000
    with pytest.raises(ValueError, match="contradicts"):
        train.build_config(train.parse_args(["--steps", "3e6", "--set", "total_steps=2e6"]))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--set", "update_epoch=2"], "did you mean update_epochs"),
        (["--set", "update_epochs"], "not FIELD=VALUE"),
        (["--set", "update_epochs=two"], "expected a whole number"),
        (["--set", "update_epochs=0"], "update_epochs must be in [1, 100,000]"),
        (["--set", "learning_rate=nan"], "expected a finite number"),
        (["--set", "adaptive_kl=yes"], "expected true or false"),
        (["--set", "arm=soft"], "expected one of kinematic, dynamic"),
        (["--set", "robots=5000"], "--robots must be in"),
        (["--set", "workspace_x=0.5"], "expected 2 comma-separated values"),
    ],
)
def test_bad_set_is_one_line_exit_2(capsys, tmp_path, argv, message):
    try:  # argparse's own errors exit; the config's checks return 2
        code = train.main([*argv, "--out", str(tmp_path / "new")])
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "new").exists()


def test_a_sweep_refuses_to_set_what_it_sets_per_run(capsys):
    code, _, err = _sweep(["--set", "seed=3", "--out", "x"])
    assert code == 2 and "sets it per run" in err


def _sweep(argv):
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = sweep.main(argv)
        except SystemExit as e:
            code = int(e.code or 0)
    return code, out.getvalue(), err.getvalue()


@given(st.integers(1, 100_000), st.floats(1e-6, 1.0), st.lists(st.integers(1, 4096), min_size=1, max_size=4))
def test_documented_ranges_are_accepted(epochs, rate, widths):
    args = train.parse_args(["--set", f"update_epochs={epochs}", "--set", f"learning_rate={rate!r}",
                             "--set", "policy_hidden=" + ",".join(map(str, widths))])  # fmt: skip
    ppo = train.build_config(args).ppo
    assert (ppo.update_epochs, ppo.learning_rate, ppo.policy_hidden) == (epochs, rate, tuple(widths))
