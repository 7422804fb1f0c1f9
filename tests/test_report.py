"""`kamlog report`: one self-contained HTML page: every image decodes, nothing outside it is referenced."""

from __future__ import annotations

import base64
import io
import re
from html.parser import HTMLParser

import pytest
from grasp_like import write_grasp_like
from PIL import Image
from typer.testing import CliRunner

from kamlog.analysis.experiments import reproduce
from kamlog.analysis.report import report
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
    assert len(images) == 2  # Table II beside the paper, feasible over the iterations
    assert "Table II: feasible grasps during grasp learning" in page and "claims" in page
    assert "MCMC Kameleon [1000,np]" in page  # the grid's labels, not the scaled burn-in
    missing = CliRunner().invoke(app, ["report", str(tmp_path / "nothing"), "-o", str(tmp_path / "x.html")])
    assert missing.exit_code == 2 and "not a folder" in missing.stderr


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
