"""The seeds' median and 10–90 % range beside each mean, and the paper's count against that range.

A hand-made runs table whose cells tell the quantile methods and the comparisons apart: on the pan
RW cell (paper 3) the linear 10 % quantile of 0, 10, 20, 30, 100 is 4, polars' default ("nearest")
gives 0 and would put the paper in range; on the pitcher RW cell (paper 12) the linear range of
5, 10, 20 is 6–18, "lower" gives 5–10 and would put it outside.
"""

from __future__ import annotations

import polars as pl
import pytest
from PIL import Image

from kamlog.analysis import paper, spread
from kamlog.analysis.experiments import summarise_runs
from kamlog.analysis.stats import format_table, layout, terminal_table

RUNS = {  # (table, object, configuration): feasible proposals per seed index
    ("table2", "pan", paper.RW): [30, 0, 100, 10, 20],  # unsorted: the seed order must not matter
    ("table2", "pitcher", paper.RW): [20, 5, 10],
    ("table2", "pan", "MCMC Kameleon [1000,p]"): [100, 80, 90],  # mean 90: within 3× of 34, not 2×
    ("table2", "plate", "MCMC Kameleon [2000,p]"): [9],
    ("table3", "pan_small", "MCMC Kameleon [1000,c]"): [40, 60],
}


def _runs() -> pl.DataFrame:
    rows = [
        {"table": t, "object": o, "configuration": c, "seed_index": i, "feasible": v}
        for (t, o, c), values in RUNS.items()
        for i, v in enumerate(values)
    ]
    return pl.DataFrame(rows)


def _comparison(table: str = "table2") -> pl.DataFrame:
    runs = _runs()
    return paper.compare(summarise_runs(runs.filter(pl.col("table") == table)), table)


def _cell(frame: pl.DataFrame, configuration: str, obj: str) -> dict:
    return frame.filter((pl.col("configuration") == configuration) & (pl.col("object") == obj)).row(0, named=True)


def test_median_linear_quantiles_and_marks_of_a_cell():
    comparison = _comparison()
    pan = _cell(comparison, paper.RW, "pan")
    assert (pan["median"], pan["q10"], pan["q90"]) == pytest.approx((20.0, 4.0, 72.0))
    assert (pan["paper"], pan["in_range"], pan["within_3"]) == (3, False, False)  # 3 < 4; 32 > 3 × 3
    pitcher = _cell(comparison, paper.RW, "pitcher")
    assert (pitcher["median"], pitcher["q10"], pitcher["q90"]) == pytest.approx((10.0, 6.0, 18.0))
    assert (pitcher["paper"], pitcher["in_range"], pitcher["within_3"]) == (12, True, True)
    close = _cell(comparison, "MCMC Kameleon [1000,p]", "pan")  # outside the range, within 3× of the mean
    assert (close["q10"], close["q90"], close["paper"], close["in_range"], close["within_3"]) == (
        82,
        98,
        34,
        False,
        True,
    )
    one = _cell(comparison, "MCMC Kameleon [2000,p]", "plate")  # one seed: the range is its value
    assert (one["n"], one["median"], one["q10"], one["q90"], one["in_range"]) == (1, 9.0, 9.0, 9.0, False)
    assert one["within_3"] is False  # 9 < 81 / 3
    empty = _cell(comparison, paper.RW, "plate")  # nothing ran: no figures, no marks
    assert (empty["n"], empty["median"], empty["in_range"], empty["within_3"]) == (0, None, None, None)


def test_a_paper_count_of_zero_takes_no_factor_mark():
    z = _cell(_comparison("table3"), "MCMC Kameleon [0,z from 1000]", "pan_small")
    assert z["n"] == 0 and z["in_range"] is None
    frame = pl.DataFrame({"values": [[0, 0, 1]], "paper": [0], "mean": [1 / 3]})
    marked = frame.with_columns(spread.columns()).with_columns(spread.marks())
    assert marked.row(0, named=True)["in_range"] is True and marked.row(0, named=True)["within_3"] is None
    assert spread.paper_cell(0, True, None) == "0 in range"


def test_the_wide_table_and_the_markdown_show_them():
    frame = paper.wide(_comparison(), "table2")
    rw = frame.filter(pl.col("configuration") == paper.RW).row(0, named=True)
    assert (rw["pan"], rw["pan median [10–90 %]"], rw["pan paper"]) == ("32.0 ± 39.6", "20 [4–72]", "3 outside, ✗3×")
    assert (rw["pitcher median [10–90 %]"], rw["pitcher paper"]) == ("10 [6–18]", "12 in range, ✓3×")
    assert (rw["plate"], rw["plate median [10–90 %]"], rw["plate paper"]) == ("–", "–", "20")
    b1000 = frame.filter(pl.col("configuration") == "MCMC Kameleon [1000,p]").row(0, named=True)
    assert (b1000["pan median [10–90 %]"], b1000["pan paper"]) == ("90 [82–98]", "34 outside, ✓3×")
    b2000 = frame.filter(pl.col("configuration") == "MCMC Kameleon [2000,p]").row(0, named=True)
    assert (b2000["plate median [10–90 %]"], b2000["plate paper"]) == ("9 [9–9] (one seed)", "81 outside, ✗3×")
    text = paper.document("table2", frame)
    for shown in ("| 20 [4–72] | 3 outside, ✗3× |", "| 10 [6–18] | 12 in range, ✓3× |", "9 [9–9] (one seed)"):
        assert shown in text
    assert spread.NOTE in text and "'linear' interpolation" in text


def test_the_report_section_shows_them(tmp_path):
    from kamlog.analysis.report import _reproduction

    _runs().write_csv(tmp_path / "runs.csv")
    page = _reproduction(tmp_path)
    for shown in ("20 [4–72]", "3 outside, ✗3×", "12 in range, ✓3×", "9 [9–9] (one seed)", "pan_small median"):
        assert shown in page
    assert "'linear' interpolation" in page.replace("&#x27;", "'")


def test_the_figure_renders_with_the_ranges(tmp_path):
    for table in paper.TABLES:
        out = paper.figure(_comparison(table), table, tmp_path / f"{table}.png", subtitle="hand-made")
        with Image.open(out) as image:
            assert image.width > 1000 and image.height > 400


def test_a_stats_layout_shows_them_beside_the_mean():
    runs = _runs().filter(pl.col("table") == "table2")
    runs = runs.with_columns(
        pl.when(pl.col("configuration") == paper.RW).then(pl.lit("rw")).otherwise(pl.lit("p")).alias("prior_kind"),
        pl.lit(False).alias("truncated"),
    )
    shown = layout(runs, "table2")
    rw = shown.filter(pl.col("configuration") == paper.RW).row(0, named=True)
    assert (rw["pan median [10–90 %]"], rw["pan paper"]) == ("20 [4–72]", "3 outside, ✗3×")
    assert (rw["pitcher median [10–90 %]"], rw["pitcher paper"]) == ("10 [6–18]", "12 in range, ✓3×")
    text = format_table(terminal_table(shown), width=400)
    assert text is not None and "12 in range, ✓3×" in text and "'linear' interpolation" in text
