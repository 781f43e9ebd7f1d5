"""Issue 14: random argument vectors at every CLI, in-process, and random inputs to the Gymnasium env.

Each case asserts: exit 0 or 2, never a traceback, one line on stderr at exit 2, and the
tiny finished run byte-identical afterwards (none of these commands is meant to write it).
The heavy work behind each command is replaced by a stub (training, evaluation, a rollout's
episodes, the benchmark's measurements, the transfer matrix's evaluations): what is fuzzed is
everything before it (parsing, validation, run-directory and output checks); the faults of
training itself are tests/project/test_reliability.py's, corrupt run files tests/project/test_fuzz_files.py's.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as npst

from kuka_mjx import perturbations as pert
from kuka_mjx import validate
from kuka_mjx.deploy import export, rollout
from kuka_mjx.runs import evaluate, loop, train
from kuka_mjx.study import report, sweep, transfer
from kuka_mjx.tools import bench
from tests.helpers import EXAMPLES, fuzz_settings, run_main, snapshot

OPTIONS = {
    train.main: ["--scenario", "--seed", "--steps", "--robots", "--magnitude", "--max-episode-steps", "--eval-every",
                 "--eval-episodes", "--preset", "--out", "--resume", "--describe"],
    sweep.main: ["--scenarios", "--seeds", "--out", "--steps", "--robots", "--batch", "--eval-every",
                 "--cpus-per-task", "--backend", "--address"],
    evaluate.main: ["--episodes", "--seed", "--json"],  # not --force: it asks to replace a file
    report.main: [],
    rollout.main: ["--episodes", "--video", "--scenario", "--robots", "--magnitude", "--robot", "--grid", "--seed",
                   "--max-steps", "--every", "--size", "--camera"],
    export.main: ["--onnx"],  # not --force, as evaluate's
    bench.main: ["--out", "--quick"],
    transfer.main: ["--out", "--kinds", "--magnitudes", "--episodes", "--seed"],
}  # fmt: skip
VALUES = st.one_of(
    st.sampled_from(["0", "-1", "1", "4", "1e400", "inf", "nan", "3e38", "1e30", "18446744073709551616", "1.5",
                     "IF0", "IF2", "IF5\n", "IF\u0665", "\u0665", "base", "all", "0-2", "", " ", "x", "0x0", "-",
                     "--", "default", "local", "ray", "480x360", "1x1", "4097x2", "\u0665x\u0665", "side", "v.mp4",
                     "p.onnx", "IF,OV", "IF,", "0.005,0.015", "0.01,nan"]),
    st.text(max_size=8),
)  # fmt: skip


class Stubbed(BaseException):
    """Raised by a stub where a command's heavy work would start: its checks all passed."""


def _stub(*args, **kwargs):
    raise Stubbed


def _argv(main, run: Path) -> st.SearchStrategy[list[str]]:
    # run.parent: a results directory holding the run (sweeps.transfer's); /proc/x passes os.access but takes no file
    places = [str(run), str(run / "config.json"), str(run / "metrics.csv" / "x"), "/proc/x", str(run.parent)]
    paths = st.sampled_from(places)
    pair = st.tuples(st.sampled_from(OPTIONS[main] or ["-x"]), st.one_of(VALUES, paths))
    return st.tuples(st.lists(paths, max_size=1), st.lists(pair, max_size=4)).map(
        lambda t: t[0] + [x for p in t[1] for x in p]
    )


@pytest.fixture(scope="module")
def run_copy(tiny_run, tmp_path_factory) -> Path:
    src, _ = tiny_run
    run = tmp_path_factory.mktemp("fuzz") / "IF2-s0"
    shutil.copytree(src, run)
    return run


@pytest.mark.parametrize("main", list(OPTIONS), ids=lambda m: m.__module__)
def test_random_argv_exits_0_or_2_in_one_line_and_leaves_the_run_alone(main, run_copy, tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(loop, "train_runs", lambda *a, **k: calls.append(a) or [_FINAL])
    monkeypatch.setattr(evaluate, "evaluate_runs", lambda *a, **k: calls.append(a) or [])
    for module, name in ((rollout, "run_episode"), (bench, "run"), (transfer, "evaluate_matrix")):
        monkeypatch.setattr(module, name, _stub)
    monkeypatch.chdir(tmp_path)  # where a default runs/ would appear
    before = snapshot(run_copy)

    @fuzz_settings(EXAMPLES)
    @given(_argv(main, run_copy))
    def case(argv: list[str]) -> None:
        try:
            code, _, err = run_main(main, argv)
        except Stubbed:
            code, err = 0, ""
        assert code in (0, 2), (argv, code, err)
        assert "Traceback" not in err, (argv, err)
        if code == 2:
            assert err.count("\n") == 1, (argv, err)
        assert snapshot(run_copy) == before, argv

    case()


_FINAL = {"wall_s": 0.0, "all_success": 0.0, "clean_success": 0.0, "perturbed_success": 0.0, "all_score": 0.0}


# -- the Gymnasium env -----------------------------------------------------------------------

NUMBERS = st.one_of(st.floats(), st.integers(-(2**70), 2**70), st.sampled_from([1e308, -1e308, 1e-320]))
ACTIONS = st.one_of(
    npst.arrays(np.float64, st.sampled_from([(4,), (4,), (2,), (5,), (), (4, 1)]), elements=NUMBERS.filter(
        lambda x: isinstance(x, float))),
    st.lists(st.one_of(NUMBERS, st.text(max_size=2), st.none()), max_size=5),
    st.sampled_from([None, "x", {}, 1.0, [[0.0] * 4]]),
)  # fmt: skip
OPTIONS_ = st.one_of(
    st.none(),
    st.fixed_dictionaries({}, optional={"block_pos": st.one_of(ACTIONS, st.lists(NUMBERS, min_size=3, max_size=3)),
                                        "block_yaw": st.one_of(NUMBERS, st.none(), st.just("x")),
                                        "block": st.just(1)}),
    st.just([]),
)  # fmt: skip
SEEDS = st.one_of(st.none(), st.integers(-5, 2**130), st.just(1.5), st.just(True))


def _one_line(e: BaseException) -> None:
    assert str(e) and "\n" not in str(e), repr(e)


@pytest.mark.parametrize("arm", ["kinematic", "dynamic"])
def test_gym_env_takes_any_action_or_reset_or_says_why_in_one_line(arm, tmp_path, monkeypatch):
    """NaN, inf, huge and misshapen actions and reset options: a one-line ValueError/TypeError, or
    a step whose observation and reward are finite; never MUJOCO_LOG.TXT in the working directory
    (MuJoCo writes one for a NaN command to the dynamic arm)."""
    from kuka_mjx.deploy.gym import KukaReachEnv
    from kuka_mjx.envs.reach import ReachConfig

    monkeypatch.chdir(tmp_path)
    env = KukaReachEnv(scenario="OV5", robot=29, config=ReachConfig(arm=arm))

    @fuzz_settings(EXAMPLES)
    @given(SEEDS, OPTIONS_, st.lists(ACTIONS, min_size=1, max_size=4))
    def case(seed, options, actions) -> None:
        try:
            env.reset(seed=seed, options=options)
        except (ValueError, TypeError) as e:
            _one_line(e)
            env.reset(seed=0)
        for action in actions:
            try:
                obs, reward, *_ = env.step(action)
            except (ValueError, TypeError) as e:
                _one_line(e)
                continue
            assert np.isfinite(obs).all() and math.isfinite(reward), (action, obs, reward)
        assert list(tmp_path.iterdir()) == [], (seed, options, actions)

    case()


def test_gym_env_constructor_checks_its_arguments_in_one_line(tmp_path, monkeypatch):
    from kuka_mjx.deploy.gym import KukaReachEnv

    monkeypatch.chdir(tmp_path)
    names = st.sampled_from(["base", "IV25", "OF5", "IF0", "IF5\n", "IF\u0665", "", "XY3", "OV29", "IF31"])
    ints = st.one_of(st.integers(-2, 40), st.just(10**12), st.just(1.5), st.just(True), st.just("3"))
    kwargs = st.fixed_dictionaries({}, optional={
        "scenario": st.one_of(names, st.none(), st.just(5)), "robot": ints, "robots": ints,
        "magnitude": st.one_of(st.none(), NUMBERS), "render_mode": st.sampled_from([None, "rgb_array", "human", 1]),
        "width": ints, "height": ints, "config": st.sampled_from([None, {}, "x"]),
    })  # fmt: skip

    @fuzz_settings(EXAMPLES)
    @given(kwargs)
    def case(kw) -> None:
        try:
            env = KukaReachEnv(**kw)
        except (ValueError, TypeError) as e:
            _one_line(e)
            return
        obs, _ = env.reset(seed=0)
        assert np.isfinite(obs).all()
        env.close()

    case()
    assert list(tmp_path.iterdir()) == []


# -- valid input must be accepted (issue 23): every option's documented range ---------------------


def _in_range(flag: str, lo: int, hi: int) -> st.SearchStrategy[tuple[int, str]]:
    """(value, how it is typed) for a value in [lo, hi]: the ends, anything between, and for
    env-step options the '4e5' spelling too."""
    values = st.one_of(st.sampled_from([lo, hi]), st.integers(lo, hi))
    typed = values.map(lambda v: (v, str(v)))
    if flag in ("--steps", "--eval-every"):  # env-step counts, documented as e.g. 4e6
        mantissa_exp = st.tuples(st.integers(1, 9), st.integers(0, 10)).filter(lambda t: lo <= t[0] * 10 ** t[1] <= hi)
        typed = st.one_of(typed, mantissa_exp.map(lambda t: (t[0] * 10 ** t[1], f"{t[0]}e{t[1]}")))
    return typed


# option -> (TrainConfig field or None, lowest, highest), as each command documents it
TRAIN_RANGES = {flag: bounds for flag, bounds in validate.CONFIG_BOUNDS.items()}
SWEEP_RANGES = {
    **{flag: bounds for flag, bounds in validate.CONFIG_BOUNDS.items() if flag != "--seed"},  # --seeds instead
    "--batch": (None, 1, sweep.MAX_SEEDS * len(pert.SCENARIO_NAMES)),
}


@pytest.mark.parametrize(("main", "ranges"), [(train.main, TRAIN_RANGES), (sweep.main, SWEEP_RANGES)],
                         ids=["train", "sweeps.run"])  # fmt: skip
def test_every_value_in_every_documented_range_is_accepted(main, ranges, tmp_path, monkeypatch):
    """A wrong rejection (sweeps.run bounded --eval-every, --max-episode-steps and --batch at
    4096) must fail here: exit 0, and the run trained with exactly the values given."""
    trained = []
    monkeypatch.setattr(loop, "train_runs", lambda configs, dirs, **k: trained.append(configs) or [_FINAL] * len(dirs))
    monkeypatch.chdir(tmp_path)
    scenario = "--scenario" if main is train.main else "--scenarios"
    drawn = st.dictionaries(st.sampled_from(sorted(ranges)), st.none(), min_size=1).flatmap(
        lambda d: st.fixed_dictionaries({flag: _in_range(flag, *ranges[flag][1:]) for flag in d})
    )
    outs = iter(range(10**6))

    @fuzz_settings(EXAMPLES)
    @given(drawn)
    def case(options: dict[str, tuple[int, str]]) -> None:
        trained.clear()
        argv = [scenario, "base", "--out", str(tmp_path / f"out{next(outs)}")]
        argv += [x for flag, (_, typed) in options.items() for x in (flag, typed)]
        code, _, err = run_main(main, argv)
        assert code == 0 and len(trained) >= 1, (argv, code, err)
        for flag, (value, _) in options.items():
            field = ranges[flag][0]
            if field is not None:
                assert all(c.get(field) == value for configs in trained for c in configs), (argv, flag)

    case()
