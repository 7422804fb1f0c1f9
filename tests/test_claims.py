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
    rng = np.random.default_rng(7)
    supported = {False: 0, True: 0}
    for i in range(200):
        a, b = rng.negative_binomial(2, 0.3, (2, 10)).tolist()
        for paired in (False, True):
            supported[paired] += cl.compare(a, b, paired=paired, key=str(i), resamples=50)["verdict"] == "supported"
    assert supported[False] <= 20 and supported[True] <= 20, supported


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
