"""`kamlog report`: one self-contained HTML page: every image decodes, nothing outside it is referenced."""

from __future__ import annotations

import base64
import html
import io
import re
from html.parser import HTMLParser

import pytest
from grasp_like import write_grasp_like
from PIL import Image
from typer.testing import CliRunner

from kamlog.analysis.experiments import reproduce
from kamlog.analysis.report import ESS_NOTE, RUN_COLUMNS, feasible_figure, report
from kamlog.analysis.run_rows import stats_table
from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.errors import KamlogError


class _References(HTMLParser):
    """Every URL-valued attribute and tag of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[tuple[str, str, str]] = []
        self.tags: list[str] = []
        self.tables: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for name, value in attrs:
            if name in ("src", "href", "srcset", "action", "data", "poster", "background") and value is not None:
                self.urls.append((tag, name, value))
            if tag == "table" and name == "class":
                self.tables.append(value or "")


def _check_self_contained(page: str) -> list[Image.Image]:
    parser = _References()
    parser.feed(page)
    images = []
    for tag, name, value in parser.urls:
        if tag == "img" and name == "src":
            assert value.startswith("data:image/png;base64,"), value[:60]
            image = Image.open(io.BytesIO(base64.b64decode(value.split(",", 1)[1], validate=True)))
            image.load()  # decodes the whole PNG
            assert image.width > 100 and image.height > 100
            images.append(image)
        else:
            assert name == "href" and value.startswith("#"), (tag, name, value)  # in-page links only
    assert "link" not in parser.tags and "iframe" not in parser.tags
    # no script or style is loaded from elsewhere, and no CSS reaches out
    assert not re.search(r"<script[^>]*\bsrc=", page)
    assert "url(" not in page and "@import" not in page
    assert "sortable" in parser.tables
    return images


def test_a_folder_of_runs_makes_one_self_contained_page(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    for seed in (1, 2):
        write_grasp_like(runs / f"plate_k{seed}.mcap", iterations=300, burn_in=100, seed=seed)
    write_grasp_like(runs / "plate_rw.mcap", iterations=300, burn_in=0, sampler="rw", seed=3)
    out = report(runs, tmp_path / "report.html")
    page = out.read_text()
    images = _check_self_contained(page)
    assert len(images) == 3  # reasons, rim, feasible over the iterations
    for section in ("Runs", "Why proposals ended as they did", "Feasible proposals over the iterations", "Best grasps"):
        assert f"<h2>{section}</h2>" in page
    assert "plate_k1" in page and "clustered at 1 cm, 10°" in page
    assert out.stat().st_size < 10 * 2**20
    with pytest.raises(KamlogError, match="already exists"):
        report(runs, out)


def test_a_reproduction_gets_its_tables_and_claims(tmp_path):
    grid = tmp_path / "grid"
    reproduce("table2", out=grid, base=RunConfig(target="gaussian", kernel_width=1.0), iterations_scale=0.01,
              executor="inline")  # fmt: skip
    result = CliRunner().invoke(app, ["report", str(grid), "-o", str(tmp_path / "r.html")])
    assert result.exit_code == 0, result.output
    page = (tmp_path / "r.html").read_text()
    images = _check_self_contained(page)
    assert len(images) == 1  # Table II beside the paper; an analytic target has no grasps to plot
    assert "analytic targets: they have no grasps" in page
    assert "Table II: feasible grasps during grasp learning" in page and "claims" in page
    assert "MCMC Kameleon [1000,np]" in page  # the grid's labels, not the scaled burn-in
    missing = CliRunner().invoke(app, ["report", str(tmp_path / "nothing"), "-o", str(tmp_path / "x.html")])
    assert missing.exit_code == 2 and "not a folder" in missing.stderr


def _section(page: str, key: str) -> str:
    """The HTML of one ``<section id=key>`` of a page ('' when it has none)."""
    found = re.search(rf'<section id="{key}">(.*?)</section>', page, re.S)
    return found.group(1) if found else ""


def test_failed_and_skipped_tasks_head_the_page_with_their_errors(tmp_path, monkeypatch):
    from kamlog.analysis import experiments
    from kamlog.analysis.tasks import Task

    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(b"\x89MCAP0\r\n" + bytes(200))  # MCAP magic, then nothing readable
    bad = "table2/plate/rw/seed0"  # the prior of two [.,p] rows: they are skipped
    protocol = experiments.protocol

    def broken(*args, **kwargs):
        return [
            Task(t.name, t.path, t.config.replace(prior=str(corrupt)), deps=t.deps, labels=t.labels)
            if t.name == bad
            else t
            for t in protocol(*args, **kwargs)
        ]

    monkeypatch.setattr(experiments, "protocol", broken)
    grid = tmp_path / "grid"
    done = reproduce("table2", out=grid, base=RunConfig(target="gaussian", kernel_width=1.0), iterations_scale=0.01,
                     executor="inline")  # fmt: skip
    failed, skipped = done.report.failed, done.report.skipped
    assert [o.name for o in failed] == [bad] and len(skipped) == 2
    page = report(grid, tmp_path / "r.html").read_text()
    unfinished = _section(page, "unfinished")
    assert page.index('<section id="unfinished">') < page.index('<section id="runs">')  # at the top
    assert "Failed and skipped tasks" in unfinished and "1 failed, 2 skipped" in unfinished
    assert html.escape(failed[0].error) in unfinished
    for outcome in skipped:
        assert outcome.name in unfinished and html.escape(outcome.error) in unfinished
    assert unfinished.index(bad) < unfinished.index(skipped[0].name)  # the cause before what it stopped

    monkeypatch.undo()
    clean = tmp_path / "clean"
    reproduce("table2", out=clean, base=RunConfig(target="gaussian", kernel_width=1.0), iterations_scale=0.01,
              executor="inline")  # fmt: skip
    assert 'id="unfinished"' not in report(clean, tmp_path / "clean.html").read_text()
    (clean / "reproduce.json").write_text("{not json")
    with pytest.raises(KamlogError, match=r"reproduce\.json: not readable"):
        report(clean, tmp_path / "clean.html", force=True)


def _css_rules(page: str) -> dict[str, str]:
    """The page's CSS as {selector: declarations} (each selector of a rule list on its own)."""
    style = re.search(r"<style>(.*?)</style>", page, re.S)
    assert style is not None
    css = re.sub(r"@media[^{]*\{(.*?\})\s*\}", r"\1", style.group(1), flags=re.S)  # no media rules are expected
    rules: dict[str, str] = {}
    for selectors, body in re.findall(r"([^{}]+)\{([^}]*)\}", css):
        for selector in selectors.split(","):
            rules[selector.strip()] = rules.get(selector.strip(), "") + body
    return rules


def _declaration(rules: dict[str, str], selector: str, name: str) -> str | None:
    """The value of ``name`` for ``selector`` as the cascade leaves it (the last one written)."""
    found = re.findall(rf"(?:^|;)\s*{re.escape(name)}\s*:\s*([^;]+)", rules.get(selector, ""))
    return found[-1].strip() if found else None


class _Images(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.images: list[dict[str, str | None]] = []
        self.inside: list[str] = []

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.images.append({**dict(attrs), "parent": self.inside[-1] if self.inside else None})
        else:
            self.inside.append(tag)

    def handle_endtag(self, tag):
        if self.inside and self.inside[-1] == tag:
            self.inside.pop()


def test_the_layout_uses_wide_windows_keeps_margins_and_readable_figures(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    for seed in (1, 2):
        write_grasp_like(runs / f"plate_k{seed}.mcap", iterations=300, burn_in=100, seed=seed)
    write_grasp_like(runs / "pan_rw.mcap", iterations=300, burn_in=0, sampler="rw", seed=3, object_name="pan")
    page = report(runs, tmp_path / "report.html").read_text()
    rules = _css_rules(page)

    # A wide table may use a wide window: nothing caps the page near 1150 px; it scrolls in its own box.
    width = _declaration(rules, "body", "max-width")
    assert width is None or (width.endswith("px") and float(width[:-2]) >= 1600), width
    assert _declaration(rules, ".scroll", "overflow-x") == "auto"
    assert _declaration(rules, "th", "white-space") == "normal" and "_<wbr>" in page  # headers wrap
    # The text keeps a margin from the window's edge at every width: padding, not an auto margin alone.
    padding = _declaration(rules, "body", "padding")
    assert padding is not None and re.fullmatch(r"0 clamp\(\d.*\)", padding), padding
    assert _declaration(rules, "body", "box-sizing") == "border-box"

    # Every figure has alt text and shrinks to at most 3/4 of its drawn width, then scrolls sideways.
    assert _declaration(rules, "figure", "overflow-x") == "auto"
    assert _declaration(rules, "figure img", "max-width") == "100%"
    parser = _Images()
    parser.feed(page)
    assert len(parser.images) == 3
    for image in parser.images:
        assert image["parent"] == "figure"
        alt = image["alt"] or ""
        assert len(alt) > 30 and not alt.endswith(".png"), alt
        data = base64.b64decode((image["src"] or "").split(",", 1)[1])
        drawn = Image.open(io.BytesIO(data)).width
        assert image["width"] == str(drawn)
        smallest = re.fullmatch(r"min-width: (\d+)px", image["style"] or "")
        assert smallest is not None and int(smallest.group(1)) >= 0.75 * drawn

    # A column blank in every run is left out and named; ess_log_density, when shown, is explained.
    head = re.search(r'<section id="runs">.*?<thead>(.*?)</thead>', page, re.S)
    assert head is not None
    headers = [h.replace("<wbr>", "") for h in re.findall(r"<th[^>]*>(.*?)</th>", head.group(1))]
    table = stats_table([runs])
    for column in RUN_COLUMNS:
        blank = table[column].null_count() == len(table)
        assert (column in headers) != blank, column
    assert ("ess_log_density" in headers) == (html.escape(ESS_NOTE) in page)
    blank = [c for c in RUN_COLUMNS if table[c].null_count() == len(table)]
    assert blank and f"Left out, blank in every run: {', '.join(blank)}." in page


def test_the_feasible_figure_keeps_its_legend_off_the_curves(tmp_path):
    from kamlog.analysis.breakdown import runs_evaluations

    for seed, name in ((1, "plate"), (2, "pan"), (3, "pitcher")):
        write_grasp_like(tmp_path / f"{name}.mcap", iterations=200, burn_in=50, seed=seed, object_name=name)
    runs = stats_table([tmp_path])
    fig = feasible_figure(runs_evaluations(runs, by="object"), runs)
    fig.canvas.draw()  # the layout places the legend
    assert all(ax.get_legend() is None for ax in fig.axes)
    (legend,) = fig.legends
    box = legend.get_window_extent()
    assert [t.get_text() for t in legend.get_texts()] == sorted(set(runs["configuration"]))
    for ax in fig.axes:
        if ax.get_visible():
            assert not box.overlaps(ax.get_window_extent()), ax.get_title()
    assert [ax.get_title() for ax in fig.axes if ax.get_visible()] == ["pitcher", "pan", "plate"]  # the paper's order


def test_the_report_says_what_it_does_once_it_takes_longer_than_a_second(tmp_path):
    from kamlog.analysis.steps import Steps

    runs = tmp_path / "runs"
    runs.mkdir()
    for seed in (1, 2):
        write_grasp_like(runs / f"plate_k{seed}.mcap", iterations=200, burn_in=50, seed=seed)
    said: list[str] = []
    report(runs, tmp_path / "report.html", progress=said.append)
    assert said[0] == "reading the runs (0 of 2 files)" and "reading the runs (2 of 2 files)" in said
    assert said.index("drawing the figures") < said.index("writing the page") == len(said) - 1

    now = [0.0]
    out = io.StringIO()
    steps = Steps("report", stream=out, clock=lambda: now[0])
    for t, what in ((0.2, "reading the runs (1 of 3 files)"), (1.5, "reading the runs (2 of 3 files)"),
                    (1.6, "reading the runs (3 of 3 files)"), (2.0, "drawing the figures")):  # fmt: skip
        now[0] = t
        steps(what)
    steps.close()
    # Nothing in the first second; then one line per kind of step, not one per file.
    assert out.getvalue().splitlines() == [
        "report: reading the runs (2 of 3 files) [1.5 s]",
        "report: drawing the figures [2.0 s]",
    ]
    quick = io.StringIO()
    fast = Steps("report", stream=quick, clock=lambda: 0.5)
    fast("reading the runs (1 of 1 files)")
    fast.close()
    assert quick.getvalue() == ""


def test_a_table_cell_is_escaped_and_formatted():
    """Header and cells are HTML-escaped, numbers right-aligned (no class) and text left-aligned, floats
    to 4 significant digits, null and NaN empty.

    Guards against an unescaped cell or header (a run named ``<script>`` would run in the page) and the
    alignment classes swapped."""
    import polars as pl

    from kamlog.analysis.report import html_table

    frame = pl.DataFrame({"run <a&b>": ['x"<y>', None], "epsilon": [0.123456, float("nan")], "n": [3, None]})
    assert html_table(frame) == (
        '<div class="scroll"><table><thead><tr><th class="text">run &lt;a&amp;b&gt;</th><th>epsilon</th><th>n</th>'
        '</tr></thead><tbody><tr><td class="text">x&quot;&lt;y&gt;</td><td>0.1235</td><td>3</td></tr>'
        '<tr><td class="text"></td><td></td><td></td></tr></tbody></table></div>'
    )


def test_the_best_grasps_are_five_per_object_and_the_warnings_are_listed_once(tmp_path):
    """The Best grasps section has one table per object with its 5 best grasps by ε (of more); a file
    in the folder that is not a recording is one escaped warning at the top of the page, and the page
    is still written.

    Guards against the grasp limit lost or taken over all objects together, warnings not caught (they
    would go to stderr and the page would not say a file was skipped) or listed unescaped."""
    from kamlog.analysis.grasps import grasps

    runs = tmp_path / "runs"
    runs.mkdir()
    for name in ("plate", "pan"):
        write_grasp_like(runs / f"{name}.mcap", iterations=200, burn_in=50, seed=len(name), object_name=name)
    (runs / "<notes>.mcap").write_text("not a recording")
    page = report(runs, tmp_path / "report.html").read_text()
    warnings = re.findall(r'<ul class="note">(.*?)</ul>', page)
    assert len(warnings) == 1 and warnings[0].count("<li>") == 1
    assert "&lt;notes&gt;.mcap: not an MCAP file" in warnings[0] and "skipped" in warnings[0]
    best = page.split("<h2>Best grasps</h2>", 1)[1].split("</section>", 1)[0]
    for name in ("plate", "pan"):
        listed = grasps(runs / f"{name}.mcap")
        assert len(listed) > 5
        table = best.split(f"<h3>{name}</h3>", 1)[1].split("</table>", 1)[0]
        rows = re.findall(r"<tr>(.*?)</tr>", table.split("<tbody>", 1)[1])
        cells = [re.findall(r"<td[^>]*>(.*?)</td>", row) for row in rows]
        assert [row[5] for row in cells] == [f"{e:.4g}" for e in listed["epsilon"].head(5)], name


def test_one_pass_gives_the_same_evaluations_and_grasps_as_reading_each_file_again(tmp_path):
    """The report's single pass (stats_table's each=) against the readers it replaces."""
    from kamlog.analysis import grasps
    from kamlog.analysis.evaluations import EVALUATION_TOPICS, messages_evaluations, run_evaluations
    from kamlog.recording import read

    for seed, name in ((1, "plate"), (2, "pan")):
        write_grasp_like(tmp_path / f"{name}.mcap", iterations=300, burn_in=100, seed=seed, object_name=name)
    seen: dict[str, tuple] = {}

    def keep(row, messages):
        seen[row["path"]] = (row, messages_evaluations(row["path"], row["burn_in"], messages),
                             grasps.messages_grasps(row["path"], messages))  # fmt: skip

    stats_table([tmp_path], each=keep, extra=(*EVALUATION_TOPICS, *grasps.TOPICS))
    assert len(seen) == 2
    for path, (row, evaluations, listed) in seen.items():
        assert evaluations.equals(run_evaluations(path, row["burn_in"]), null_equal=True)
        again = grasps.listing(grasps.recording_grasps(path, read(path, topics=grasps.TOPICS)))
        assert len(again) and grasps.listing(listed).equals(again, null_equal=True)
