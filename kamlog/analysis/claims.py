"""The paper's qualitative claims tested over seeds: effect sizes, bootstrap intervals and rank tests.

:func:`claims` takes a stats table (one row per run, with ``object``, ``configuration`` and optionally
``seed_index``) and returns one row per comparison of the claims (a)–(e) of :data:`STATEMENTS`, per object
and pooled: n per side, means, difference and ratio, Cliff's δ, a 95 % bootstrap interval of the
difference, a one-sided p-value (Wilcoxon signed-rank for rows the protocol pairs, Mann–Whitney U
otherwise) and the verdict ``supported`` (p < :data:`ALPHA`), ``unsupported`` or ``untested``.
:func:`markdown` renders it. Deterministic: each bootstrap is seeded from its comparison's name. Which
rows are paired, and why: docs/reproduce.md ("How the claims are tested").
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import polars as pl

from kamlog.analysis.stats import TABLE2_ROWS
from kamlog.errors import KamlogError

ALPHA = 0.05
RESAMPLES = 10_000
BOOTSTRAP_SEED = 20160
"""The root of every bootstrap's seed (with the comparison's name): fixed so that claims.md is reproducible."""
POOLED = "pooled"

STATEMENTS = {
    "a": "Kameleon beats RW",
    "b": "a longer burn-in finds more",
    "c": "prior information helps",
    "d": "[b,c] transfer works (vs the similar learning object's [b,np])",
    "e": "[0,z] finds fewer than [b,c]",
}
RW = TABLE2_ROWS[0]


@dataclass(frozen=True)
class Pairing:
    """One claimed inequality between two rows: A (claimed larger) on ``objects[i][0]`` vs B on ``objects[i][1]``."""

    claim: str
    a: str
    b: str
    paired: bool
    objects: tuple[tuple[str, str], ...]


def _similar() -> dict[str, str]:
    from kamlog.sim.catalogue import SIMILAR

    return dict(SIMILAR)


def pairings(table: pl.DataFrame) -> list[Pairing]:
    """The comparisons of claims (a)–(e) that ``table``'s objects and rows allow (see docs/reproduce.md)."""
    present = set(zip(table["object"].to_list(), table["configuration"].to_list(), strict=True))
    objects = sorted({o for o, _ in present}, key=table["object"].to_list().index)

    def on(a: str, b: str, same: bool = True) -> tuple[tuple[str, str], ...]:
        similar = _similar()
        pairs = []
        for obj in objects:
            other = obj if same else similar.get(obj)
            if other is not None and ((obj, a) in present or (other, b) in present):
                pairs.append((obj, other))
        return tuple(pairs)

    out: list[Pairing] = []
    for row in TABLE2_ROWS[1:]:
        out.append(Pairing("a", row, RW, row.endswith(",p]"), on(row, RW)))
    for x in ("np", "p"):
        out.append(
            Pairing(
                "b",
                f"MCMC Kameleon [2000,{x}]",
                f"MCMC Kameleon [1000,{x}]",
                x == "p",
                on(f"MCMC Kameleon [2000,{x}]", f"MCMC Kameleon [1000,{x}]"),
            )
        )
    for b in (1000, 2000):
        out.append(
            Pairing(
                "c",
                f"MCMC Kameleon [{b},p]",
                f"MCMC Kameleon [{b},np]",
                False,
                on(f"MCMC Kameleon [{b},p]", f"MCMC Kameleon [{b},np]"),
            )
        )
    for b in (1000, 2000):
        c_row = f"MCMC Kameleon [{b},c]"
        transfer = tuple(p for p in on(c_row, f"MCMC Kameleon [{b},np]", same=False) if (p[0], c_row) in present)
        out.append(Pairing("d", c_row, f"MCMC Kameleon [{b},np]", False, transfer))
    for b in (1000, 2000):
        out.append(
            Pairing(
                "e",
                f"MCMC Kameleon [{b},c]",
                f"MCMC Kameleon [0,z from {b}]",
                True,
                on(f"MCMC Kameleon [{b},c]", f"MCMC Kameleon [0,z from {b}]"),
            )
        )
    return [p for p in out if p.objects]


# --------------------------------------------------------------------------------------------------
# One comparison
# --------------------------------------------------------------------------------------------------


def _rng(key: str) -> np.random.Generator:
    return np.random.default_rng([BOOTSTRAP_SEED, zlib.crc32(key.encode())])


def _boot_means(values: np.ndarray, strata: np.ndarray, rng: np.random.Generator, resamples: int) -> np.ndarray:
    """Bootstrap means of ``values``, resampling within each stratum (each keeps its size, hence its weight)."""
    sums = np.zeros(resamples)
    for stratum in np.unique(strata):
        part = values[strata == stratum]
        sums += part[rng.integers(0, len(part), (resamples, len(part)))].sum(axis=1)
    return sums / len(values)


def mean_ci(
    values: Sequence[float], key: str = "", *, level: float = 0.95, resamples: int = RESAMPLES
) -> tuple[float, float] | None:
    """A percentile bootstrap interval of the mean of ``values`` (seeded by ``key``); None when empty.

    Counts are ≥ 0, so the interval is too (unlike mean ± sd).
    """
    values = np.asarray([v for v in values if v is not None], dtype=float)
    if len(values) == 0:
        return None
    means = _boot_means(values, np.zeros(len(values)), _rng(key), resamples)
    tail = 100 * (1 - level) / 2
    return float(np.percentile(means, tail)), float(np.percentile(means, 100 - tail))


def signed_rank_p(d: Sequence[float]) -> float:
    """One-sided ("greater") exact p-value of the Wilcoxon signed-rank test on differences ``d``.

    Zero differences are dropped (``zero_method="wilcox"``), ties get mid-ranks, and the null
    distribution of T+ is counted exactly over all 2^n sign flips by a dynamic programme on the
    (doubled, hence integer) ranks. This is the value of ``scipy.stats.wilcoxon(d,
    alternative="greater")`` (its ``method="auto"`` reaches it for tied counts by a much slower
    permutation test; the figure is in docs/benchmarks.md). 1.0 when no difference is non-zero.
    """
    from scipy.stats import rankdata

    d = np.asarray(d, dtype=float)
    d = d[d != 0]
    if len(d) == 0:
        return 1.0
    ranks = np.rint(2 * rankdata(np.abs(d))).astype(np.int64)
    observed = int(ranks[d > 0].sum())
    counts = np.zeros(int(ranks.sum()) + 1)
    counts[0] = 1.0
    for r in ranks:
        counts[r:] = counts[r:] + counts[:-r].copy()
    return float(min(1.0, counts[observed:].sum() / counts.sum()))


def cliffs_delta(a: np.ndarray, b: np.ndarray) -> float:
    """P(A > B) − P(A < B) over all pairs of one value from each side."""
    return float(np.sign(a[:, None] - b[None, :]).mean())


def compare(
    a: Sequence[float],
    b: Sequence[float],
    *,
    paired: bool = False,
    key: str = "",
    strata_a: Sequence | None = None,
    strata_b: Sequence | None = None,
    resamples: int = RESAMPLES,
) -> dict:
    """Effect size, bootstrap interval and one-sided test of "A > B" (see docs/reproduce.md).

    Args:
        a, b: the two sides' values (counts); equal lengths and matched by position when ``paired``.
        paired: Wilcoxon signed-rank on a − b instead of Mann–Whitney U.
        key: names the comparison; seeds its bootstrap.
        strata_a, strata_b: a stratum (object) per value; the bootstrap resamples within strata.
        resamples: bootstrap resamples.

    Returns:
        n_a, n_b, mean_a, mean_b, diff, ratio, delta, ci_low, ci_high, test, p, verdict.
    """
    from scipy.stats import mannwhitneyu

    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    out: dict[str, Any] = {
        "n_a": len(a),
        "n_b": len(b),
        "mean_a": None,
        "mean_b": None,
        "diff": None,
        "ratio": None,
        "delta": None,
        "ci_low": None,
        "ci_high": None,
        "test": "wilcoxon" if paired else "mann-whitney",
        "p": None,
        "verdict": "untested",
    }
    if len(a) == 0 or len(b) == 0:
        return out
    if paired and len(a) != len(b):
        raise KamlogError(f"claims: a paired comparison needs equal sides ({len(a)} vs {len(b)})")
    strata_a = np.zeros(len(a)) if strata_a is None else np.asarray(strata_a)
    strata_b = np.zeros(len(b)) if strata_b is None else np.asarray(strata_b)
    mean_a, mean_b = float(a.mean()), float(b.mean())
    rng = _rng(key)
    if paired:
        d = a - b
        boot = _boot_means(d, strata_a, rng, resamples)
        delta = float(np.sign(d).mean())
        p = signed_rank_p(d)
    else:
        boot = _boot_means(a, strata_a, rng, resamples) - _boot_means(b, strata_b, rng, resamples)
        delta = cliffs_delta(a, b)
        p = float(mannwhitneyu(a, b, alternative="greater", method="auto").pvalue)
    low, high = np.percentile(boot, [2.5, 97.5])
    out.update(
        mean_a=mean_a,
        mean_b=mean_b,
        diff=mean_a - mean_b,
        ratio=mean_a / mean_b if mean_b > 0 else None,
        delta=delta,
        ci_low=float(low),
        ci_high=float(high),
        p=p,
        verdict="supported" if p < ALPHA else "unsupported",
    )
    return out


# --------------------------------------------------------------------------------------------------
# All claims on a table of runs
# --------------------------------------------------------------------------------------------------

_SCHEMA = {
    "claim": pl.String,
    "statement": pl.String,
    "object": pl.String,
    "b_object": pl.String,
    "a": pl.String,
    "b": pl.String,
    "value": pl.String,
    "n_a": pl.Int64,
    "n_b": pl.Int64,
    "mean_a": pl.Float64,
    "mean_b": pl.Float64,
    "diff": pl.Float64,
    "ci_low": pl.Float64,
    "ci_high": pl.Float64,
    "ratio": pl.Float64,
    "delta": pl.Float64,
    "test": pl.String,
    "p": pl.Float64,
    "verdict": pl.String,
}


def claims(
    table: pl.DataFrame, value: str = "feasible", *, pair_on: str = "seed_index", resamples: int = RESAMPLES
) -> pl.DataFrame:
    """Test claims (a)–(e) on a table of runs, per object and pooled.

    Args:
        table: one row per run with ``object``, ``configuration`` and ``value`` — a
            :func:`kamlog.analysis.stats.stats_table`, or ``runs.csv`` of ``kamlog reproduce`` (which
            also has ``seed_index``).
        value: the count compared (``feasible``, ``feasible_sampling``, ``feasible_lift_any`` ...).
        pair_on: the column that pairs runs of paired comparisons (absent: every comparison unpaired).
        resamples: bootstrap resamples.

    Returns:
        One row per comparison and object (``object`` = ``pooled`` for the pooled row), with the
        columns of :func:`compare`, the claim letter and statement, the rows ``a`` and ``b``, the
        object of B (``b_object``; differs from ``object`` in claim (d)) and ``value``. Runs whose
        ``value`` is null are left out.

    Raises:
        KamlogError: the table lacks ``object``, ``configuration`` or ``value``.
    """
    missing = [c for c in ("object", "configuration", value) if c not in table.columns]
    if missing:
        raise KamlogError(f"claims: the runs table has no column(s) {', '.join(missing)}")
    use_pairs = pair_on in table.columns
    runs = table.filter(pl.col(value).is_not_null())
    rows: list[dict] = []
    for pairing in pairings(table):
        paired = pairing.paired and use_pairs
        a_all, b_all, sa_all, sb_all = [], [], [], []
        for obj, b_obj in pairing.objects:
            side_a = runs.filter((pl.col("object") == obj) & (pl.col("configuration") == pairing.a))
            side_b = runs.filter((pl.col("object") == b_obj) & (pl.col("configuration") == pairing.b))
            if paired:
                matched = (
                    side_a.select(pair_on, pl.col(value).alias("_a"))
                    .join(side_b.select(pair_on, pl.col(value).alias("_b")), on=pair_on, how="inner")
                    .sort(pair_on)
                )
                a, b = matched["_a"].to_list(), matched["_b"].to_list()
            else:
                a, b = side_a[value].to_list(), side_b[value].to_list()
            key = f"{pairing.claim}|{pairing.a}|{pairing.b}|{obj}|{b_obj}|{value}"
            result = compare(a, b, paired=paired, key=key, resamples=resamples)
            rows.append(
                {
                    "claim": pairing.claim,
                    "statement": STATEMENTS[pairing.claim],
                    "object": obj,
                    "b_object": b_obj,
                    "a": pairing.a,
                    "b": pairing.b,
                    "value": value,
                    **result,
                }
            )
            a_all += a
            b_all += b
            sa_all += [obj] * len(a)
            sb_all += [b_obj] * len(b)
        if len(pairing.objects) > 1:
            key = f"{pairing.claim}|{pairing.a}|{pairing.b}|{POOLED}|{value}"
            result = compare(
                a_all, b_all, paired=paired, key=key, strata_a=sa_all, strata_b=sb_all, resamples=resamples
            )
            rows.append(
                {
                    "claim": pairing.claim,
                    "statement": STATEMENTS[pairing.claim],
                    "object": POOLED,
                    "b_object": POOLED,
                    "a": pairing.a,
                    "b": pairing.b,
                    "value": value,
                    **result,
                }
            )
    return pl.DataFrame(rows, schema=_SCHEMA, orient="row") if rows else pl.DataFrame(schema=_SCHEMA)


def _number(value: float | None, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:.{digits}f}"


def _p(value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value:.3f}" if value >= 0.001 else f"{value:.1e}"


def markdown(result: pl.DataFrame) -> str:
    """claims.md: one section per claim, one table row per comparison and object."""
    short = lambda label: label.replace("MCMC Kameleon ", "")  # noqa: E731
    value = result["value"][0] if result.height else "feasible"
    lines = [
        f"Claims tested over seeds (count: `{value}`; A is the side claimed larger). diff = mean A − mean B with a "
        f"95 % bootstrap interval ({RESAMPLES} resamples); ratio = mean A / mean B; δ = Cliff's δ; p one-sided "
        f"(Mann–Whitney U, or Wilcoxon signed-rank where the rows are paired by seed index); "
        f"verdict at α = {ALPHA}. See `kamlog.analysis.claims` for the definitions.",
    ]
    for claim in STATEMENTS:
        part = result.filter(pl.col("claim") == claim)
        if part.is_empty():
            continue
        lines += [
            "",
            f"### ({claim}) {STATEMENTS[claim]}",
            "",
            "| A | B | object | n A | n B | mean A | mean B | diff [95 % CI] | ratio | δ | test | p | verdict |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in part.iter_rows(named=True):
            where = r["object"] if r["b_object"] == r["object"] else f"{r['object']} vs {r['b_object']}"
            interval = (
                f"{_number(r['diff'])} [{_number(r['ci_low'])}, {_number(r['ci_high'])}]"
                if r["diff"] is not None
                else "–"
            )
            lines.append(
                f"| {short(r['a'])} | {short(r['b'])} | {where} | {r['n_a']} | {r['n_b']} | {_number(r['mean_a'])} | "
                f"{_number(r['mean_b'])} | {interval} | {_number(r['ratio'], 2)} | {_number(r['delta'], 2)} | "
                f"{r['test']} | {_p(r['p'])} | {r['verdict']} |"
            )
    return "\n".join(lines) + "\n"


__all__ = [
    "ALPHA",
    "RESAMPLES",
    "STATEMENTS",
    "claims",
    "cliffs_delta",
    "compare",
    "markdown",
    "mean_ci",
    "pairings",
    "signed_rank_p",
]
