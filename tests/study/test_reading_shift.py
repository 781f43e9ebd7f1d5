"""kuka_mjx.study.reading_shift: how far the last reach's reading lies from the check's."""

from __future__ import annotations

import numpy as np
import pytest

from kuka_mjx.study import reading_shift


@pytest.mark.slow  # compiles a scripted episode no other test shares
def test_the_reading_moves_with_pose_under_ef_and_not_under_bf():
    ef, _ = reading_shift.shifts("EF", 0.1, robots=6)
    ef_half, _ = reading_shift.shifts("EF", 0.05, robots=6)  # the same poses (same seed), the same program
    bf, _ = reading_shift.shifts("BF", 0.1, robots=6)
    # a base offset reads the same at every pose; an encoder offset's reading depends on the pose
    assert np.all(bf < 1e-6)
    assert np.all(ef > 0.02) and np.all(ef_half < ef)


def test_bad_input_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        reading_shift.main(["XX", "0.1"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "invalid choice: 'XX'" in err and err.count("\n") == 1
    assert reading_shift.main(["BF", "5"]) == 2  # beyond the base offset's bound: the scenario refuses
    err = capsys.readouterr().err
    assert err.startswith("kuka_mjx.study.reading_shift: ") and err.count("\n") == 1
