"""The paper's claims tested over seeds: known effects are found, no effect is not (a negative control)."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from scipy.stats import mannwhitneyu

from kamlog.analysis import claims as cl
from kamlog.analysis import paper
from kamlog.sim.catalogue import SIMILAR

RESAMPLES = 2000  # fewer than reproduce's 10 000: the tests check the logic, not the third digit


def runs_table(cells: dict[tuple[str, str], list[int]]) -> pl.DataFrame:
    rows = [
        {"object": o, "configuration": c, "seed_index": k, "feasible": v}
        for (o, c), values in cells.items()
        for k, v in enumerate(values)
    ]
    return pl.DataFrame(rows)


def base_counts(n: int, seed: int) -> list[int]:
    """Counts of a cell (negative binomial, like the seed-to-seed spread of real runs)."""
    return np.random.default_rng(seed).negative_binomial(2, 0.3, n).tolist()


def test_a_known_effect_is_supported_and_its_size_measured():
    b = base_counts(12, 1)
    a = [v + 6 for v in base_counts(12, 2)]  # a different draw, shifted by 6
    result = cl.compare(a, b, key="known", resamples=RESAMPLES)
    assert result["verdict"] == "supported" and result["p"] < 0.01
    assert result["diff"] == pytest.approx(np.mean(a) - np.mean(b))
    assert result["ratio"] == pytest.approx(np.mean(a) / np.mean(b))
    assert result["ci_low"] < result["diff"] < result["ci_high"] and result["ci_low"] > 0
    assert result["p"] == pytest.approx(mannwhitneyu(a, b, alternative="greater").pvalue)
    assert result["delta"] == pytest.approx(np.mean([np.sign(x - y) for x in a for y in b]))
    assert cl.compare(a, b, key="known", resamples=RESAMPLES) == result  # seeded: deterministic


def test_no_effect_and_the_opposite_effect_are_not_supported():
    b = base_counts(12, 3)
    same = cl.compare(list(reversed(b)), b, key="null", resamples=RESAMPLES)  # the very same values: no effect
    assert same["verdict"] == "unsupported" and same["p"] > 0.4
    assert same["diff"] == 0 and same["delta"] == 0 and same["ci_low"] <= 0 <= same["ci_high"]
    opposite = cl.compare(b, [v + 6 for v in b], key="opposite", resamples=RESAMPLES)
    assert opposite["verdict"] == "unsupported" and opposite["p"] > 0.95 and opposite["ci_high"] < 0
    zeros = cl.compare([0] * 5, [0] * 5, paired=True, key="zeros", resamples=RESAMPLES)
    assert (zeros["p"], zeros["verdict"], zeros["ratio"]) == (1.0, "unsupported", None)
    assert cl.compare([], [1, 2], key="empty")["verdict"] == "untested"


def test_pairing_removes_the_shared_luck():
    # Each pair shares a large common part (its source run's luck); A is always exactly 1 above B.
    common = [0, 40, 3, 90, 10, 60, 25, 5, 70, 15]
    b = common
    a = [v + 1 for v in common]
    unpaired = cl.compare(a, b, key="u", resamples=RESAMPLES)
    paired = cl.compare(a, b, paired=True, key="p", resamples=RESAMPLES)
    assert unpaired["verdict"] == "unsupported" and paired["verdict"] == "supported"
    assert paired["test"] == "wilcoxon" and paired["delta"] == 1.0 and paired["ci_low"] == paired["ci_high"] == 1.0


def protocol_cells(effect: bool) -> dict[tuple[str, str], list[int]]:
    """All Table II/III cells over 10 seed indices; with ``effect`` every claim holds by construction."""
    cells, seed = {}, 10
    shift = {"RW MCMC": 0, "[1000,np]": 4, "[1000,p]": 8, "[2000,np]": 8, "[2000,p]": 12} if effect else {}
    for obj in paper.COLUMNS["table2"]:
        for row in paper.TABLE2_ROWS:
            seed += 1
            cells[obj, row] = [
                v + shift.get(row.replace("MCMC Kameleon ", ""), 0) for v in base_counts(10, seed if effect else 0)
            ]
    for obj in paper.COLUMNS["table3"]:
        for b in (1000, 2000):
            seed += 1
            c_values = [v + (20 if effect else 0) for v in base_counts(10, seed if effect else 0)]
            cells[obj, f"MCMC Kameleon [{b},c]"] = c_values
            cells[obj, f"MCMC Kameleon [0,z from {b}]"] = (
                [max(0, v - 10) for v in c_values] if effect else base_counts(10, 0)
            )
    return cells


def test_claims_on_a_protocol_table_with_every_effect():
    result = cl.claims(runs_table(protocol_cells(effect=True)), resamples=RESAMPLES)
    assert set(result["claim"]) == set("abcde")
    pooled = result.filter(pl.col("object") == cl.POOLED)
    assert pooled.height == 4 + 2 + 2 + 2 + 2 and (pooled["verdict"] == "supported").all()
    assert (pooled["n_a"] == pooled["n_b"]).all()
    assert pooled.filter(pl.col("claim") == "a")["n_a"].to_list() == [30] * 4  # 3 learning objects × 10 seeds
    # Paired exactly where the protocol links the runs of one seed index.
    tests = {(r["claim"], r["a"]): r["test"] for r in pooled.iter_rows(named=True)}
    assert (
        tests["a", "MCMC Kameleon [1000,p]"] == "wilcoxon" and tests["a", "MCMC Kameleon [1000,np]"] == "mann-whitney"
    )
    assert (
        tests["b", "MCMC Kameleon [2000,p]"] == "wilcoxon" and tests["b", "MCMC Kameleon [2000,np]"] == "mann-whitney"
    )
    assert {tests["c", f"MCMC Kameleon [{b},p]"] for b in (1000, 2000)} == {"mann-whitney"}
    assert {tests["e", f"MCMC Kameleon [{b},c]"] for b in (1000, 2000)} == {"wilcoxon"}
    # (d): each transfer object against its similar learning object's [b,np] row.
    d = result.filter((pl.col("claim") == "d") & (pl.col("object") != cl.POOLED))
    assert {(r["object"], r["b_object"]) for r in d.iter_rows(named=True)} == set(SIMILAR.items())
    text = cl.markdown(result)
    assert "### (e) [0,z] finds fewer than [b,c]" in text and "pan_small vs pan" in text


def test_claims_on_a_protocol_table_without_effects_negative_control():
    result = cl.claims(runs_table(protocol_cells(effect=False)), resamples=RESAMPLES)
    # Every cell holds the same counts (pairs identical too): nothing may be called supported.
    assert result.height > 40 and (result["verdict"] == "unsupported").all()
    assert (result["diff"] == 0).all()


def test_claims_without_seed_index_are_unpaired_and_bad_columns_are_errors():
    table = runs_table(protocol_cells(effect=True)).drop("seed_index")
    assert set(cl.claims(table, resamples=200)["test"]) == {"mann-whitney"}
    from kamlog.errors import KamlogError

    with pytest.raises(KamlogError, match="feasible_lift_any"):
        cl.claims(table, "feasible_lift_any")


def test_false_positive_rate_under_no_effect_stays_near_alpha():
    # 200 comparisons of independent draws from one distribution: a valid one-sided test calls at most
    # ~5 % of them supported (binomial: more than 20 of 200 has probability < 1e-3 at 5 %).
    # The verdict is p < 0.05 (the literal level, not the module's constant), checked on every one, and
    # some p-values fall between 0.05 and 0.10, where α = 0.10 would give another verdict.
    rng = np.random.default_rng(7)
    supported = {False: 0, True: 0}
    between = 0
    for i in range(200):
        a, b = rng.negative_binomial(2, 0.3, (2, 10)).tolist()
        for paired in (False, True):
            result = cl.compare(a, b, paired=paired, key=str(i), resamples=50)
            assert result["verdict"] == ("supported" if result["p"] < 0.05 else "unsupported"), result
            supported[paired] += result["verdict"] == "supported"
            between += 0.05 <= result["p"] < 0.10
    assert supported[False] <= 20 and supported[True] <= 20, supported
    assert between >= 5


def test_exact_signed_rank_p_equals_scipy():
    from scipy.stats import wilcoxon

    rng = np.random.default_rng(11)
    for n in (3, 8, 12):
        a, b = rng.negative_binomial(2, 0.3, (2, n))
        d = a - b
        if not np.any(d):
            continue
        assert cl.signed_rank_p(d) == pytest.approx(wilcoxon(d, alternative="greater").pvalue, rel=1e-9), d
    no_ties = np.array([1.5, -0.2, 3.1, 2.2, -4.0, 0.7])
    assert cl.signed_rank_p(no_ties) == pytest.approx(wilcoxon(no_ties, alternative="greater", method="exact").pvalue)


# --------------------------------------------------------------------------------------------------
# The bootstrap intervals against references: scipy's bootstrap, and intervals computed by hand
# --------------------------------------------------------------------------------------------------


def _scipy_percentile_interval(samples, statistic, level=0.95):
    from scipy.stats import bootstrap

    result = bootstrap(
        samples,
        statistic,
        n_resamples=20_000,
        method="percentile",
        confidence_level=level,
        rng=np.random.default_rng(1),
    )
    return result.confidence_interval.low, result.confidence_interval.high


def _near(interval, reference, where):
    """Equal up to the Monte Carlo error of two 10 000-resample percentiles (~1 % of the width each):
    4 % of the width; a 90 % interval's ends lie 8 % of the width inside the 95 % one's."""
    width = reference[1] - reference[0]
    assert width > 0
    assert abs(interval[0] - reference[0]) < 0.04 * width, (where, interval, reference)
    assert abs(interval[1] - reference[1]) < 0.04 * width, (where, interval, reference)


def test_the_unpaired_interval_is_scipys_95_percent_percentile_interval_of_independent_resamples():
    a = sorted(base_counts(15, 21))
    b = [v - 3 for v in a]  # the same values in the same order: resampling both with one stream would pair them
    result = cl.compare(a, b, key="independent")
    reference = _scipy_percentile_interval((a, b), lambda x, y, axis: x.mean(axis) - y.mean(axis))
    _near((result["ci_low"], result["ci_high"]), reference, "unpaired")
    assert result["diff"] == pytest.approx(3)


def test_the_paired_interval_is_the_percentile_interval_computed_by_hand():
    # d = 4 of 20 differences of 20, the rest 0: a resample's mean is K ~ Binomial(20, 0.2). Its 2.5 %
    # quantile is K = 1 (P(K ≤ 0) = 0.012, P(K ≤ 1) = 0.069), its 97.5 % one K = 8 (P(K ≤ 7) = 0.968,
    # P(K ≤ 8) = 0.990); a 90 % interval would end at K = 7 (P(K ≤ 6) = 0.913).
    b = list(range(20))
    a = [v + (20 if k % 5 == 0 else 0) for k, v in enumerate(b)]
    result = cl.compare(a, b, paired=True, key="hand")
    assert (result["ci_low"], result["ci_high"]) == (1.0, 8.0)
    assert result["diff"] == 4.0


def test_the_bootstrap_resamples_within_strata():
    # Constant within each stratum: a stratified resample always has the same mean, so the interval
    # is the point estimate; pooling the strata would mix 0s and 100s in varying numbers.
    a, strata_a = [0] * 6 + [100] * 4, ["x"] * 6 + ["y"] * 4
    b, strata_b = [0] * 5 + [90] * 5, ["x"] * 5 + ["y"] * 5
    result = cl.compare(a, b, key="strata", strata_a=strata_a, strata_b=strata_b)
    assert result["ci_low"] == result["ci_high"] == pytest.approx(40 - 45)
    # claims() passes the objects as strata to the pooled rows
    table = runs_table(
        {
            ("plate", "RW MCMC"): [0] * 6,
            ("pan", "RW MCMC"): [90] * 4,
            ("plate", "MCMC Kameleon [1000,np]"): [10] * 5,
            ("pan", "MCMC Kameleon [1000,np]"): [100] * 5,
        }
    )
    pooled = cl.claims(table).filter(pl.col("object") == cl.POOLED).row(0, named=True)
    assert pooled["ci_low"] == pooled["ci_high"] == pytest.approx(55 - 36)


def test_mean_ci_is_scipys_percentile_interval_of_the_mean():
    values = base_counts(25, 31)
    _near(cl.mean_ci(values, "figure"), _scipy_percentile_interval((values,), np.mean), "95 %")
    _near(cl.mean_ci(values, "figure", level=0.9), _scipy_percentile_interval((values,), np.mean, 0.9), "90 %")
    assert cl.mean_ci([*values, None], "figure") == cl.mean_ci(values, "figure")  # missing runs left out
    assert cl.mean_ci([0] * 16 + [20] * 4, "hand") == (1.0, 8.0)  # K ~ Binomial(20, 0.2), as above
    assert cl.mean_ci([], "none") is None and cl.mean_ci([None], "none") is None
    assert cl.mean_ci([3, 3, 3]) == (3.0, 3.0)


def test_negative_controls_that_could_be_called_supported():
    # Every claim reversed (A lower than B by as much as the effects above): a test of the wrong side,
    # or a verdict from the size of a difference, calls them supported.
    cells, seed = {}, 50
    shift = {"RW MCMC": 12, "[1000,np]": 8, "[1000,p]": 4, "[2000,np]": 4, "[2000,p]": 0}
    for obj in paper.COLUMNS["table2"]:
        for row in paper.TABLE2_ROWS:
            seed += 1
            cells[obj, row] = [v + shift[row.replace("MCMC Kameleon ", "")] for v in base_counts(10, seed)]
    for obj in paper.COLUMNS["table3"]:
        for b in (1000, 2000):
            seed += 1
            c_values = base_counts(10, seed)
            cells[obj, f"MCMC Kameleon [{b},c]"] = c_values
            cells[obj, f"MCMC Kameleon [0,z from {b}]"] = [v + 10 for v in c_values]
    reversed_ = cl.claims(runs_table(cells), resamples=RESAMPLES)
    assert reversed_.height > 40 and (reversed_["verdict"] == "unsupported").all()
    assert (reversed_.filter(pl.col("object") == cl.POOLED)["ci_high"] < 0).all()
    # No effect, every cell an independent draw of one distribution: at most a few chance findings
    # (α = 5 % of ~50 rows is 2.5 expected; 9 or more has probability ~1e-4).
    seed = 100
    for key in cells:
        seed += 1
        cells[key] = base_counts(10, seed)
    null = cl.claims(runs_table(cells), resamples=RESAMPLES)
    assert null.height > 40 and (null["verdict"] == "supported").sum() <= 8
    assert (null["diff"] != 0).any()  # not the same counts everywhere: a verdict could go either way


def test_edge_cases_one_side_empty_or_of_one_run_and_lists():
    assert cl.compare([1, 2], [], key="empty b")["verdict"] == "untested"
    one = cl.compare([5, 6, 7], [1], key="one b")
    assert one["verdict"] in ("supported", "unsupported") and one["n_b"] == 1 and one["diff"] == pytest.approx(5)
    from scipy.stats import wilcoxon

    d = [3, -1, 4, 1, 5, 9, -2, 6]  # a list, as the claims table gives it
    assert cl.signed_rank_p(d) == pytest.approx(wilcoxon(d, alternative="greater").pvalue, rel=1e-9)


def test_the_markdown_table_shows_the_figures():
    result = cl.claims(runs_table(protocol_cells(effect=True)), resamples=RESAMPLES)
    row = result.filter((pl.col("claim") == "a") & (pl.col("object") == cl.POOLED)).row(0, named=True)
    text = cl.markdown(result)
    expected = (
        f"| {row['n_a']} | {row['n_b']} | {row['mean_a']:.1f} | {row['mean_b']:.1f} | "
        f"{row['diff']:.1f} [{row['ci_low']:.1f}, {row['ci_high']:.1f}] | {row['ratio']:.2f} | {row['delta']:.2f} |"
    )
    assert expected in text


def test_a_comparison_with_runs_on_one_side_only_is_listed_as_untested():
    """An object with RW runs but none of a Kameleon row still gets that comparison (so that the gap
    shows as ``untested``), and one with neither side gets none."""
    rw, kameleon = cl.RW, "MCMC Kameleon [1000,np]"
    table = runs_table({("plate", rw): [1, 2, 3], ("pan", rw): [2, 3, 4], ("pan", kameleon): [5, 6, 7]})
    (a,) = [p for p in cl.pairings(table) if p.claim == "a" and p.a == kameleon]
    assert a.objects == (("plate", "plate"), ("pan", "pan"))
    result = cl.claims(table, resamples=RESAMPLES)
    plate = result.filter((pl.col("claim") == "a") & (pl.col("a") == kameleon) & (pl.col("object") == "plate"))
    assert plate["verdict"].to_list() == ["untested"]


def test_p_values_below_one_in_a_thousand_are_shown_in_scientific_notation():
    assert [cl._p(p) for p in (0.2, 0.0012, 0.001, 0.00099, None)] == ["0.200", "0.001", "0.001", "9.9e-04", "–"]


def test_the_markdown_of_a_single_comparison_row():
    result = cl.claims(runs_table(protocol_cells(effect=True)), resamples=RESAMPLES)
    one = result.filter((pl.col("claim") == "a") & (pl.col("object") == cl.POOLED)).head(1)
    assert f"(count: `{one['value'][0]}`" in cl.markdown(one)
