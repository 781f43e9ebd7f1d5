"""The study report's statistics and claims on synthetic runs with known effects (no training).

Synthetic run directories (config.json, metrics.csv, final.json) of 10 seeds per scenario are
written with planted effects: the claims table must find a large planted effect, must not find
a planted null, must decide nothing at 3 seeds, and its comparison rule must false-alarm near
the nominal 5 % on many synthetic null seed sets.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from kuka_mjx import runs as run_io
from kuka_mjx.study import claims, report, stats
from tests.synthetic import EVALS, PAPER_LIKE, REPS, curve, evaluation, write_run, write_study


def study(root) -> report.Study:
    runs = report.load_runs(root)
    return report.Study.of(report.summarize(runs, report.load_evaluations(root, runs)), reps=REPS)


def verdicts(root) -> dict[str, str]:
    return {c.id: c.verdict for c in report.evaluate_claims(study(root))}


@pytest.fixture(scope="module")
def paper_like(tmp_path_factory):
    root = tmp_path_factory.mktemp("paper_like")
    write_study(root, PAPER_LIKE)
    return root


# -- the statistics -------------------------------------------------------------------------


def null_seeds(rng: np.random.Generator, n: int) -> np.ndarray:
    """Final success rates of n seeds as they come out of the study: most near 1, some far lower."""
    good = rng.random(n) < 0.7
    return np.where(good, rng.uniform(0.9, 1.0, n), rng.uniform(0.2, 0.8, n))


def test_comparison_false_positive_rate_is_near_5_percent():
    """200 synthetic null pairs of 10 seeds each (both scenarios drawn from one distribution):
    the rule "A differs from B when the 95 % interval of A - B excludes 0" fired on 12 of 200
    (6.0 %) one scenario vs one, and on 7 of 200 (3.5 %) for pools of 3 scenarios vs 3
    (numpy 2.4.6, scipy 1.17.1). The plain, unexpanded percentile interval fires on 8-11 % of
    such sets (stats.py)."""
    rng = np.random.default_rng(2026)
    single = [stats.compare([null_seeds(rng, 10)], [null_seeds(rng, 10)], seed=i).sign for i in range(200)]
    pooled = [
        stats.compare([null_seeds(rng, 10) for _ in range(3)], [null_seeds(rng, 10) for _ in range(3)], seed=i).sign
        for i in range(200)
    ]
    rate, pooled_rate = np.mean(np.abs(single)), np.mean(np.abs(pooled))
    # within the binomial range of a 5 % rule on 200 sets (2-8 %), the plain interval's 8-11 % outside it
    assert 0.02 <= rate <= 0.08 and 0.02 <= pooled_rate <= 0.08, (rate, pooled_rate)


def test_comparison_finds_a_large_effect_and_decides_nothing_at_three_seeds():
    """A planted drop of 0.4 in every seed's success: found in 49 of 50 sets of 10 seeds vs 10 (a drop
    of 0.3, a bit more than the seeds' own std of 0.27 here, in 74 %)."""
    rng = np.random.default_rng(7)
    detected = [stats.compare([null_seeds(rng, 10) - 0.4], [null_seeds(rng, 10)], seed=i).sign for i in range(50)]
    assert np.mean(np.array(detected) == -1) >= 0.9
    huge = stats.compare([np.zeros(3)], [np.ones(3)])
    assert huge.value == -1.0 and huge.sign == 0 and not huge.decides  # 3 seeds: no verdict, however large


def test_interval_of_one_mean_is_too_narrow_for_skewed_seeds_so_convergence_counts_seeds(tmp_path):
    """200 synthetic sets of 10 skewed seeds in one rliable call: the mean's 95 % interval lay wholly
    above the true mean on 16 of 200 (8 %; 8.5 % of 2000 sets), not 2.5 %. So "S converges" counts
    converging seeds instead, with a Wilson interval; its chance to say "converges" when only half
    of the seeds converge is computed exactly below: 1.1 % at 10 seeds, 3.1 % at 5."""
    rng = np.random.default_rng(11)
    true_mean = 0.7 * 0.95 + 0.3 * 0.5
    est = stats.estimates({i: null_seeds(rng, 10) for i in range(200)}, reps=2000)
    above = sum(e["mean"].low > true_mean for e in est.values())
    assert 0.05 <= above / 200 <= 0.13
    assert all(e["mean"].n == 10 and e["iqm"].low <= e["iqm"].value <= e["iqm"].high for e in est.values())
    from scipy import stats as sps

    for n, size in ((10, 11 / 1024), (5, 1 / 32)):
        holds = [k for k in range(n + 1) if stats.wilson(k / n, n)[0] > report.CONVERGE_FRACTION]
        assert sps.binom.sf(min(holds) - 1, n, 0.5) == pytest.approx(size)


def test_wilson_interval_is_not_a_point_at_0_or_1():
    low, high = stats.wilson(1.0, 600)
    assert high == pytest.approx(1.0) and 0.99 < low < 1.0  # sqrt(p (1 - p) / n) would give [1, 1]
    z = 1.959963984540054
    p, n = 0.25, 60  # the closed form
    centre, half = (
        (p + z * z / (2 * n)) / (1 + z * z / n),
        z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)),
    )
    assert stats.wilson(p, n) == pytest.approx((centre - half, centre + half))
    assert all(math.isnan(x) for x in stats.wilson(math.nan, 0))


def test_an_interval_estimated_apart_stays_put_when_other_samples_join():
    """One rliable call draws its columns from one stream, so a joining column moves the others'
    intervals; estimated apart, a sample's interval depends on its own values only."""
    rng = np.random.default_rng(3)
    a, b, c = (rng.uniform(0.3, 1.0, 5) for _ in range(3))
    alone = stats.estimates_apart({"a": a}, reps=300)["a"]["mean"]
    joined = stats.estimates_apart({"b": b, "a": a, "c": c}, reps=300)
    assert joined["a"]["mean"] == alone
    assert stats.estimates({"b": b, "a": a, "c": c}, reps=300)["a"]["mean"] != alone  # in one call it moves
    assert joined["b"]["mean"] == stats.estimates({"b": b}, reps=300)["b"]["mean"]
    assert alone.low < a.mean() < alone.high


def test_expanded_level():
    assert stats.expanded_level(10) == pytest.approx(0.9829, abs=1e-4)
    assert 0.95 < stats.expanded_level(1000) < 0.951


# -- the claims -----------------------------------------------------------------------------


def test_claims_reproduced_on_paper_like_results(paper_like):
    assert verdicts(paper_like) == {f"C{i}": report.REPRODUCED for i in range(1, 14)}


def test_planted_null_is_not_detected(tmp_path):
    # every scenario learns alike: same distribution of finals, same stability
    write_study(tmp_path, {s: (0.95, 0.02, 0.0) for s in PAPER_LIKE}, rng_seed=3)
    found = {c.id: c for c in report.evaluate_claims(study(tmp_path))}
    v = {k: c.verdict for k, c in found.items()}
    assert v["C1"] == v["C2"] == v["C4"] == report.REPRODUCED  # they all converge
    assert v["C5"] == report.PARTLY  # IF15-large converges, but so does OF15-large
    assert v["C6"] == report.NOT_REPRODUCED  # the multi scenarios converge
    for claim in ("C7", "C10"):  # "hurts more": no difference detected, in every part (after correction)
        assert {p.corrected for p in found[claim].parts} == {report.UNDECIDED}, claim
    for p in found["C7"].parts[1:]:  # no difference detected; or a 5 % false alarm that the correction undoes
        assert report.NO_DIFFERENCE + " (10 vs 10 seeds)" in p.evidence or p.outcome != p.corrected, p.evidence
    assert report.NO_DIFFERENCE + " (80 vs 80 seeds)" in found["C7"].parts[0].evidence  # the pooled part
    assert v["C3"] in (report.UNDECIDED, report.NOT_REPRODUCED) and v["C8"] != report.REPRODUCED
    for claim in ("C12", "C13"):  # no count is worse than another, no trend
        assert {p.corrected for p in found[claim].parts} == {report.UNDECIDED}, claim


def test_three_seeds_decide_nothing(tmp_path):
    write_study(tmp_path, PAPER_LIKE, seeds=range(3))
    assert set(verdicts(tmp_path).values()) == {report.UNDECIDED}
    assert all("seeds < 5" in p.evidence for c in report.evaluate_claims(study(tmp_path)) for p in c.parts)


def test_a_perturbation_that_fails_where_base_fails_too_is_not_blamed(tmp_path):
    write_study(tmp_path, {"base": (0.5, 0.05, 0.0), "IF5": (0.5, 0.05, 0.0), "IF25-multi": (0.5, 0.05, 0.0)})
    s = study(tmp_path)
    assert claims.part(s, "converges", "base").outcome == report.CONTRADICTED
    part = claims.part(s, "converges", "IF5")
    assert part.outcome == report.UNDECIDED and "neither does base" in part.evidence
    assert claims.part(s, "not_converges", "IF25-multi").outcome == report.UNDECIDED
    assert verdicts(tmp_path)["C1"] == report.NOT_REPRODUCED


def test_missing_scenarios_and_curves_are_not_tested(tmp_path):
    write_study(tmp_path, {"IF15-large": (0.95, 0.02, 0.0), "OF15-large": (0.4, 0.05, 0.0)})
    v = verdicts(tmp_path)
    assert v["C5"] == report.REPRODUCED
    assert v["C7"] == report.PARTLY  # its pooled part and one pair hold; seven pairs were not run
    not_run = ("C1", "C2", "C3", "C4", "C6", "C8", "C9", "C10", "C11", "C12", "C13")
    assert all(v[c] == report.NOT_TESTED for c in not_run)


def test_c11_ranks_seeds_by_their_initial_policy_not_their_firstevaluation(tmp_path):
    """The seeds whose step-0 policy scores least are judged; without initial.json C11 is not tested."""
    write_study(tmp_path, {"base": PAPER_LIKE["base"]})
    initial = []
    for k in range(10):  # seeds 0-4 start worst and never converge; their first evaluations are the best
        write_run(tmp_path, "OF15", k, curve(0.3 if k < 5 else 0.95, start=0.3 if k < 5 else 0.0))
        initial.append(evaluation(f"OF15-s{k}", 0, dict.fromkeys(run_io.GROUPS, 0.0)))
        for g in run_io.GROUPS:
            initial[-1][g]["score"] = -2000.0 + 100 * k
    rows = json.loads((tmp_path / report.INITIAL).read_text())
    (tmp_path / report.INITIAL).write_text(json.dumps(rows + initial))
    (part,) = report.evaluate_claims(study(tmp_path), [c for c in claims.CLAIMS if c.id == "C11"])[0].parts
    assert part.outcome == report.CONTRADICTED and "s0 -2000, s1 -1900" in part.evidence, part.evidence
    (tmp_path / report.INITIAL).unlink()
    (part,) = report.evaluate_claims(study(tmp_path), [c for c in claims.CLAIMS if c.id == "C11"])[0].parts
    assert part.outcome == report.NOT_TESTED and "--initial --json" in part.evidence, part.evidence


def test_summary_numbers_on_a_known_curve(tmp_path):
    unstable = np.array([0.0, 0.5, 0.9, 1.0, 1.0, 1.0, 1.0, 1.0, 0.6, 1.0])
    write_run(tmp_path, "base", 0, unstable)
    s = report.summarize(report.load_runs(tmp_path))["base"]
    assert s.steps_to_90 == [300_000]  # the third evaluation
    assert s.success()[0] == 1.0 and s.source == "training" and s.finals[0].episodes["all"] == 60
    assert claims.instability(s)["raw"][0] == pytest.approx(0.2)  # std of the last 2 of 10 evaluations: [0.6, 1.0]
    assert claims.first_eval(s)[0] == 0.0 and claims.initial_eval(s) is None  # no initial.json here
    assert bool(claims.converged(s, 0.8)[0])


# -- the report -----------------------------------------------------------------------------


def test_report_renders_rule_claims_and_tables(paper_like):
    text = report.render(paper_like, REPS, figures=False)
    order = ["Fixed before the numbers", "| C1 |", "| C13 |", "### Sensitivity", "### Final success",
             "### Against base", "### Learning curves", "## Every run", "## Figures"]  # fmt: skip
    assert [text.index(x) for x in order] == sorted(text.index(x) for x in order)
    assert "Summary (BH): 13 reproduced, 0 partly, 0 not reproduced, 0 undecided, 0 not tested." in text
    assert "Magnitude set: **paper**" in text and "Final success from: training, every scenario" in text
    assert "Seeds per scenario: 10 (0, 1, 2, 3, 4, 5, 6, 7, 8, 9)" in text
    assert "| OF15-large | 10 | training |" in text and "| OF15-large | -0.49" in text  # vs base
    # each run's success with a Wilson interval over its 60 training episodes (2 per robot)
    assert "| base-s0 | training | 60 / 60 / 0 | 0.963 [0.886, 0.991] |" in text


def test_report_cli_writes_the_figures(tmp_path):
    for k in range(2):
        for s, final in (("base", 0.9), ("OF15", 0.7), ("IF15-large", 0.8), ("OF2", 0.6)):
            write_run(tmp_path, s, k, curve(final))
    assert report.main([str(tmp_path), "--reps", str(REPS)]) == 0
    text = (tmp_path / "REPORT.md").read_text()
    pngs = ["fig2_score", "fig2_success", "fig3_score", "fig3_success", "other_score", "other_success"]
    for png in pngs + ["final_success", "profiles"]:
        assert (tmp_path / f"{png}.png").stat().st_size > 1000 and f"({png}.png)" in text


def test_re_evaluations_replace_training_finals_where_every_seed_has_one(tmp_path):
    for k in range(5):
        write_run(tmp_path, "base", k, curve(0.9))
        write_run(tmp_path, "IF15", k, curve(0.3))
    final = EVALS * 100_000
    rows = [evaluation(f"base-s{k}", final, {"all": 1.0, "clean": 1.0, "perturbed": math.nan}) for k in range(5)]
    rows += [evaluation(f"IF15-s{k}", final, {"all": 0.5, "clean": 0.6, "perturbed": 0.4}) for k in range(4)]
    rows += [evaluation("IF15-s4", final - 100_000, {"all": 0.9, "clean": 0.9, "perturbed": 0.9})]  # stale
    (tmp_path / report.EVALUATIONS).write_text(json.dumps(rows))
    s = study(tmp_path)
    assert s.sums["base"].source == "re-evaluated" and list(s.sums["base"].success()) == [1.0] * 5
    assert s.sums["IF15"].source == "training"  # one seed lacks a current re-evaluation: all from training
    text = report.write_report(tmp_path, REPS, figures=False).read_text()
    assert "Final success from: re-evaluated (base); training (IF15). Re-evaluations: 20 episodes per robot." in text
    assert "Not re-evaluated at their final step (training evaluations used): IF15-s4." in text
    assert "| base-s0 | re-evaluated | 600 / 600 / 0 | 1.000 [0.994, 1.000] |" in text  # Wilson, not [1, 1]
    (tmp_path / report.EVALUATIONS).write_text("{not json")
    with pytest.raises(SystemExit) as e:
        report.main([str(tmp_path)])
    assert e.value.code == 2


def test_a_directory_of_evaluations_alone_is_reported_without_curves(tmp_path):
    rows = [evaluation(f"{s}-s{k}", 4_003_200, {"all": p, "clean": p, "perturbed": p}) for s, p in
            (("IF5", 0.95), ("OF15", 0.6)) for k in range(3)]  # fmt: skip
    rows.append(evaluation("not-a-run-name", 1, {"all": 0.1, "clean": 0.1, "perturbed": 0.1}))
    (tmp_path / report.EVALUATIONS).write_text(json.dumps(rows))
    assert report.main([str(tmp_path), "--reps", str(REPS)]) == 0
    text = (tmp_path / "REPORT.md").read_text()
    assert "Read from `evaluations.json` alone" in text and "| IF5 | 3 | re-evaluated |" in text
    assert "3 seeds in some scenario: fewer than the 5 any rule needs" in text
    assert "no learning curves for OF15" in text  # C11 needs OF15's curves
    assert not (tmp_path / "fig2_success.png").exists() and (tmp_path / "profiles.png").is_file()


def test_report_names_the_magnitude_set(tmp_path):
    write_run(tmp_path / "code", "OF5", 0, curve(0.9), magnitudes="code")
    assert "Magnitude set: **code**" in report.write_report(tmp_path / "code", REPS, figures=False).read_text()
    write_run(tmp_path / "mixed", "OF5", 0, curve(0.9), magnitudes="code")
    write_run(tmp_path / "mixed", "OF15", 0, curve(0.9))  # no field: the paper's text
    runs = report.load_runs(tmp_path / "mixed")
    assert sorted(r.magnitudes for r in runs) == ["code", "paper"]


def test_old_metrics_without_loss_columns_are_read_and_broken_ones_are_one_line_errors(tmp_path):
    write_run(tmp_path, "base", 0, curve(0.9))
    path = tmp_path / "base-s0" / "metrics.csv"
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for drop, ok in (("total_loss", True), ("all_success", False)):
        keep = [k for k in rows[0] if k != drop]
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keep, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
        if ok:  # files written before the losses were logged (docs/learning-original-arm)
            assert report.load_runs(tmp_path)[0].complete
        else:
            with pytest.raises(SystemExit) as e:
                report.main([str(tmp_path)])
            assert e.value.code == 2


def test_report_cli_bad_input(tmp_path):
    for argv in ([str(tmp_path / "missing")], [str(tmp_path)], [str(tmp_path), "--reps", "5"]):
        with pytest.raises(SystemExit) as e:
            report.main(argv)
        assert e.value.code == 2, argv


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda run: (run / "config.json").write_text("{not json"), "config.json is corrupt"),
        (lambda run: (run / "config.json").write_text('{"config": {"robots": "x"}}'), "config.json is corrupt"),
        (lambda run: (run / "metrics.csv").write_bytes(b"\xff\xfe\x00bad"), "metrics.csv: unreadable"),
        (lambda run: (run / "metrics.csv").write_text(",".join(run_io.METRIC_FIELDS) + "\n"), "has no rows"),
    ],
)
def test_corrupt_run_files_are_one_line_errors(tmp_path, capsys, damage, message):
    write_run(tmp_path, "base", 0, curve(0.9))
    damage(tmp_path / "base-s0")
    with pytest.raises(SystemExit) as e:
        report.main([str(tmp_path)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and message in err, err


def test_scenarios_alike_in_both_sets_do_not_mix_them(tmp_path):
    """base and OV are the same in both magnitude sets: a code-set study may reuse the text's runs."""
    write_run(tmp_path, "OF5", 0, curve(0.9), magnitudes="code")
    write_run(tmp_path, "base", 0, curve(0.9))
    write_run(tmp_path, "OV5", 0, curve(0.9))
    text = report.write_report(tmp_path, REPS, figures=False).read_text()
    assert "Magnitude set: **code**" in text and "the runs of base, OV5 are the same in both sets" in text
    assert "runs differ in their magnitude set" not in text
    write_run(tmp_path, "OF15", 0, curve(0.9))  # the text's OF: this one does differ
    assert "runs differ in their magnitude set" in report.write_report(tmp_path, REPS, figures=False).read_text()
