"""Issue 14: random argument vectors at every training/study CLI, in-process.

Each case asserts: exit 0 or 2, never a traceback, one line on stderr at exit 2, and the
tiny finished run byte-identical afterwards (none of these commands is meant to write it).
Training itself is replaced by a stub that records its call: what is fuzzed is everything
before it (parsing, validation, run-directory checks); the faults of training itself are
tests/test_reliability.py's.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kuka_mjx.runs import evaluate, loop, train
from kuka_mjx.study import report, sweep
from tests.test_reliability import run_main, snapshot

# Per command; README "Reliability" quotes the total. The suite's cases are the same every run
# (CI must not pass or fail by draw); KUKA_FUZZ_EXAMPLES=2000 draws that many fresh ones.
DEEP = os.environ.get("KUKA_FUZZ_EXAMPLES")
EXAMPLES = int(DEEP or 60)

OPTIONS = {
    train.main: ["--scenario", "--seed", "--steps", "--robots", "--magnitude", "--max-episode-steps", "--eval-every",
                 "--eval-episodes", "--preset", "--out", "--resume", "--describe"],
    sweep.main: ["--scenarios", "--seeds", "--out", "--steps", "--robots", "--batch", "--eval-every",
                 "--cpus-per-task", "--backend", "--address"],
    evaluate.main: ["--episodes", "--seed", "--json"],  # not --force: it asks to replace a file
    report.main: [],
}  # fmt: skip
VALUES = st.one_of(
    st.sampled_from(["0", "-1", "1", "4", "1e400", "inf", "nan", "3e38", "1e30", "18446744073709551616", "1.5",
                     "IF0", "IF2", "IF5\n", "IF\u0665", "\u0665", "base", "all", "0-2", "", " ", "x", "0x0", "-",
                     "--", "default", "local", "ray"]),
    st.text(max_size=8),
)  # fmt: skip


def _argv(main, run: Path) -> st.SearchStrategy[list[str]]:
    paths = st.sampled_from([str(run), str(run / "config.json"), str(run / "metrics.csv" / "x"), "/proc/x"])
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
    monkeypatch.chdir(tmp_path)  # where a default runs/ would appear
    before = snapshot(run_copy)

    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        database=None,
        derandomize=DEEP is None,
    )
    @given(_argv(main, run_copy))
    def case(argv: list[str]) -> None:
        code, _, err = run_main(main, argv)
        assert code in (0, 2), (argv, code, err)
        assert "Traceback" not in err, (argv, err)
        if code == 2:
            assert err.count("\n") == 1, (argv, err)
        assert snapshot(run_copy) == before, argv

    case()


_FINAL = {"wall_s": 0.0, "all_success": 0.0, "clean_success": 0.0, "perturbed_success": 0.0, "all_score": 0.0}
