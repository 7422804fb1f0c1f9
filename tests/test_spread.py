"""The seeds' median and 10–90 % range beside each mean, and the paper's count against that range.

A hand-made runs table whose cells tell the quantile methods and the comparisons apart: on the pan
RW cell (paper 3) the linear 10 % quantile of 0, 10, 20, 30, 100 is 4, polars' default ("nearest")
gives 0 and would put the paper in range; on the pitcher RW cell (paper 12) the linear range of
5, 10, 20 is 6–18, "lower" gives 5–10 and would put it outside.
"""

from __future__ import annotations

import html

import polars as pl
import pytest
from grasp_like import write_grasp_like
from PIL import Image
from typer.testing import CliRunner

from kamlog.analysis import paper, spread, stats
from kamlog.analysis.executors import Report
from kamlog.analysis.experiments import Reproduction, summarise_runs, write_tables
from kamlog.analysis.stats import layout
from kamlog.cli import app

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
    assert spread.paper_cell(0, True, None) == "0 inside"


def test_the_wide_table_and_the_markdown_show_them():
    frame = paper.wide(_comparison(), "table2")
    rw = frame.filter(pl.col("configuration") == paper.RW).row(0, named=True)
    assert (rw["pan"], rw["pan median [10–90 %]"], rw["pan paper"]) == ("32.0 ± 39.6", "20 [4–72]", "3 outside, ✗3×")
    assert (rw["pitcher median [10–90 %]"], rw["pitcher paper"]) == ("10 [6–18]", "12 inside, ✓3×")
    assert (rw["plate"], rw["plate median [10–90 %]"], rw["plate paper"]) == ("–", "–", "20")
    b1000 = frame.filter(pl.col("configuration") == "MCMC Kameleon [1000,p]").row(0, named=True)
    assert (b1000["pan median [10–90 %]"], b1000["pan paper"]) == ("90 [82–98]", "34 outside, ✓3×")
    b2000 = frame.filter(pl.col("configuration") == "MCMC Kameleon [2000,p]").row(0, named=True)
    assert (b2000["plate median [10–90 %]"], b2000["plate paper"]) == ("9 [9–9] (one seed)", "81 outside, ✗3×")
    text = paper.document("table2", frame)
    for shown in ("| 20 [4–72] | 3 outside, ✗3× |", "| 10 [6–18] | 12 inside, ✓3× |", "9 [9–9] (one seed)"):
        assert shown in text
    assert spread.NOTE in text and "linear interpolation, numpy's default" in text


def test_the_report_page_shows_them(tmp_path):
    """``kamlog report`` of a reproduction folder: its tables hold the hand-made cells."""
    write_grasp_like(tmp_path / "plate_k.mcap", iterations=60, burn_in=10, seed=1)  # a folder of runs
    (tmp_path / "reproduce.json").write_text("{}")
    runs = _runs().with_columns(pl.format("{}/{}/{}.mcap", "object", "configuration", "seed_index").alias("path"))
    runs.write_csv(tmp_path / "runs.csv")  # what the tables are made of
    result = CliRunner().invoke(app, ["report", str(tmp_path), "-o", str(tmp_path / "r.html")])
    assert result.exit_code == 0, result.output
    page = (tmp_path / "r.html").read_text()
    cells = lambda *texts: "".join(f'<td class="text">{html.escape(t)}</td>' for t in texts)  # noqa: E731
    assert cells(paper.RW, "11.7 ± 7.6", "10 [6–18]", "12 inside, ✓3×", "32.0 ± 39.6", "20 [4–72]") in page
    assert cells("9.0", "9 [9–9] (one seed)", "81 outside, ✗3×") in page
    assert cells("50.0 ± 14.1", "50 [42–58]", "53 inside, ✓3×") in page  # Table III
    assert html.escape(spread.NOTE) in page and "linear interpolation, numpy&#x27;s default" in page


def test_the_figure_draws_the_ranges_and_marks_the_paper(tmp_path):
    fig = paper.draw(_comparison(), "table2")
    pitcher, pan, plate = fig.axes[:3]
    drawn = lambda ax, gid: [a for a in ax.get_children() if a.get_gid() == gid]  # noqa: E731
    ranges = lambda ax: [seg.round(2).tolist() for r in drawn(ax, "range") for seg in r.get_segments()]  # noqa: E731
    assert ranges(pan) == [[[0.32, 4.0], [0.32, 72.0]], [[2.32, 82.0], [2.32, 98.0]]]  # RW, [1000,p]
    assert [m.get_offsets().round(2).tolist() for m in drawn(pan, "median")] == [[[0.32, 20.0]], [[2.32, 90.0]]]
    papers = lambda ax: {tuple(p.get_offsets()[0].round(2)): p.get_label() for p in drawn(ax, "paper")}  # noqa: E731
    assert papers(pan)[(-0.32, 3.0)] == papers(pan)[(1.68, 34.0)] == "paper: one run, outside it"
    assert papers(pan)[(0.68, 10.0)] == "paper: one run (a cell we did not run)"
    assert papers(pitcher)[(-0.32, 12.0)] == "paper: one run, inside our 10–90 %"
    assert ranges(plate) == [[[4.32, 9.0], [4.32, 9.0]]]  # one seed
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend[2:] == [
        "kamlog: 10–90 % of the seeds (tick: median)",
        "paper: one run, inside our 10–90 %",
        "paper: one run, outside it",
        "paper: one run (a cell we did not run)",
    ]
    for table in paper.TABLES:  # and both tables render
        out = paper.figure(_comparison(table), table, tmp_path / f"{table}.png", subtitle="hand-made")
        with Image.open(out) as image:
            assert image.width > 1000 and image.height > 400


def test_the_protocol_s_markdown_and_summary_show_them(tmp_path):
    """What ``kamlog reproduce`` writes (``<table>.md``) and prints at 100 columns."""
    runs = _runs()
    comparisons, tables, figures = write_tables(runs, paper.TABLES, tmp_path, subtitle="hand-made")
    md = (tmp_path / "table2.md").read_text()
    assert f"| {paper.RW} | 11.7 ± 7.6 | 10 [6–18] | 12 inside, ✓3× | 32.0 ± 39.6 | 20 [4–72] | 3 outside, ✗3× |" in md
    assert "| 9.0 | 9 [9–9] (one seed) | 81 outside, ✗3× |" in md and md.endswith(spread.NOTE + ".\n")
    assert "| 50.0 ± 14.1 | 50 [42–58] | 53 inside, ✓3× |" in (tmp_path / "table3.md").read_text()
    summary = Reproduction((), Report((), 0.0, "inline"), runs, comparisons, tables, figures, tmp_path)
    text = summary.text(width=100)
    assert all(len(line) <= 100 for line in text.splitlines())
    # Too wide for 100 columns: folded into one table per object, every column kept.
    assert "│ configuration           ┆ pan         ┆ median [10–90 %] ┆ paper           │" in text
    assert "│ RW MCMC                 ┆ 32.0 ± 39.6 ┆ 20 [4–72]        ┆ 3 outside, ✗3×  │" in text
    assert "│ MCMC Kameleon [1000,p]  ┆ 90.0 ± 10.0 ┆ 90 [82–98]       ┆ 34 outside, ✓3× │" in text
    assert "│ RW MCMC                 ┆ 11.7 ± 7.6 ┆ 10 [6–18]        ┆ 12 inside, ✓3× │" in text
    assert "50.0 ± 14.1 ┆ 50 [42–58]       ┆ 53 inside, ✓3×" in text and "left out" not in text
    assert "linear interpolation, numpy's" in " ".join(text.split())  # the note, wrapped


def _layout_runs() -> pl.DataFrame:
    """The hand-made runs as ``kamlog stats`` reads them (the target, a prior kind and the truncation flag)."""
    kind = pl.col("configuration").str.extract(r",(\w+)\]$").fill_null("rw")  # [1000,p]: p; RW MCMC: rw
    return _runs().with_columns(
        kind.alias("prior_kind"),
        pl.lit(False).alias("truncated"),
        target=pl.lit("grasp"),
        status=pl.lit("completed"),
        feasible_sampling=pl.col("feasible") // 2,  # a count the paper does not give
    )


def test_a_stats_layout_shows_them_beside_the_mean():
    shown = layout(_layout_runs().filter(pl.col("table") == "table2"), "table2")
    rw = shown.filter(pl.col("configuration") == paper.RW).row(0, named=True)
    assert (rw["pan"], rw["pan median [10–90 %]"], rw["pan paper"]) == ("32.0 ± 39.6", "20 [4–72]", "3 outside, ✗3×")
    assert (rw["pitcher median [10–90 %]"], rw["pitcher paper"]) == ("10 [6–18]", "12 inside, ✓3×")


def test_kamlog_stats_layouts_print_them(tmp_path, monkeypatch):
    """``kamlog stats --layout table2|table3`` in a 100-column terminal, on the hand-made runs."""
    monkeypatch.setattr(stats, "stats_table", lambda paths: _layout_runs())
    monkeypatch.setenv("COLUMNS", "100")
    runner = CliRunner()
    result = runner.invoke(app, ["stats", str(tmp_path), "--layout", "table2"])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert all(len(line) <= 100 for line in lines) and "left out" not in result.stdout
    assert "│ configuration          ┆ pan         ┆ median [10–90 %] ┆ paper           │" in lines  # one per object
    assert "│ RW MCMC                ┆ 11.7 ± 7.6 ┆ 10 [6–18]        ┆ 12 inside, ✓3× │" in lines
    assert "│ RW MCMC                ┆ 32.0 ± 39.6 ┆ 20 [4–72]        ┆ 3 outside, ✗3×  │" in lines
    assert "│ MCMC Kameleon [1000,p] ┆ 90.0 ± 10.0 ┆ 90 [82–98]       ┆ 34 outside, ✓3× │" in lines
    assert "│ MCMC Kameleon [2000,p] ┆ 9     ┆ 9 [9–9] (one seed) ┆ 81 outside, ✗3× │" in lines
    assert "linear interpolation, numpy's" in " ".join(result.stdout.split())
    result = runner.invoke(app, ["stats", str(tmp_path), "--layout", "table3"])
    assert result.exit_code == 0, result.output
    assert "│ MCMC Kameleon [1000,c] ┆ 50.0 ± 14.1 ┆ 50 [42–58]                 ┆ 53 inside, ✓3×  │" in result.stdout
    monkeypatch.setenv("COLUMNS", "70")  # one object's table does not fit: it loses its last column, named
    narrow = runner.invoke(app, ["stats", str(tmp_path), "--layout", "table2"]).stdout
    assert all(len(line) <= 70 for line in narrow.splitlines()) and "--columns" not in narrow  # (not a frame column)
    assert "1 column(s) left out to fit 70 characters: paper; show all with --wide" in narrow.splitlines()
    monkeypatch.setenv("COLUMNS", "100")
    other = runner.invoke(app, ["stats", str(tmp_path), "--layout", "table2", "--value", "feasible_sampling"])
    assert other.exit_code == 0, other.output
    pan = "│ RW MCMC                ┆ 16.0 ± 19.8 ┆ 10 [2–36]            ┆ –     ┆"  # 15, 0, 50, 5, 10
    assert pan in other.stdout
    assert "paper" not in other.stdout and " ".join(other.stdout.split()).endswith(spread.RANGE_NOTE)
    wide = runner.invoke(app, ["stats", str(tmp_path), "--layout", "table2", "--format", "csv"])
    row = pl.read_csv(wide.stdout.encode()).filter(pl.col("configuration") == paper.RW).row(0, named=True)
    assert (row["pan median [10–90 %]"], row["pan paper"]) == ("20 [4–72]", "3 outside, ✗3×")
